"""The JSON documents of ``odocov replay``, ``odocov verify`` and ``odocov montecarlo``.

replay's fixed keys are ``method``, ``steps`` and ``endpoint`` (``t``, ``pose``,
``cov``); verify's are ``confidence``, ``verdict``, ``inside_rate`` and ``logs``
(each with ``log`` and ``endpoint``: ``odometry``, ``reference``, ``cov``, ``d2``,
``inside``); both name the ``integration`` scheme. Everything else is added beside
them: for the sigma method the endpoint's ``mean_shift`` (sigma-point mean minus the
dead-reckoned pose), and for every method the ``linearisation`` check. Numbers are SI
(metres, radians, seconds). An axis a fix does not know is ``null`` (its heading in
``reference`` and ``innovation``), and so is ``d2_pose`` where the full-pose test was not
made (``pose_tested`` false). JSON has no infinity, so a non-finite number (a d2 against a
singular test covariance) is written as ``null``: :func:`clean` is the one rule
that turns values into JSON for every document odocov writes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from odocov import __version__
from odocov.ellipse import Ellipse, confidence_ellipse
from odocov.joint import StackedTest
from odocov.params import DEFAULT_EFFECTS, PARAMETER_KEYS, EffectName
from odocov.propagation import Method
from odocov.propagation.sigma import Linearisation
from odocov.replay import Replay, Start
from odocov.stats import chi2_quantile
from odocov.verify import (
    DOF_POSE,
    DOF_XY,
    CheckMethod,
    FixCheck,
    LogCopy,
    RunCheck,
    SameRobot,
    VerifyResult,
)

if TYPE_CHECKING:  # the Monte Carlo modules are imported by the command that runs one
    from odocov.montecarlo import (
        CovarianceComparison,
        Envelope,
        MonteCarloRun,
        Normality,
        Point,
        SampledFixes,
    )

__all__ = [
    "clean",
    "json_text",
    "linearisation_document",
    "montecarlo_document",
    "montecarlo_point_document",
    "replay_document",
    "run_document",
    "same_robot_document",
    "sampled_document",
    "stacked_document",
    "verify_document",
]


def clean(value: Any) -> Any:
    """numpy arrays and scalars into plain lists and numbers; non-finite floats into None."""
    kind = type(value)  # the plain types first: a document is mostly floats in lists
    if kind is float:
        return value if math.isfinite(value) else None
    if kind is list or kind is tuple:
        return [clean(v) for v in value]
    if kind is dict:
        return {str(k): clean(v) for k, v in value.items()}
    if kind is str or kind is int or kind is bool or value is None:
        return value
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, np.generic):
        return clean(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    return value


def json_text(document: Mapping[str, Any]) -> str:
    """A document as JSON text: cleaned (:func:`clean`), indented, ending in a newline.

    The text is ``json.dumps(clean(document), indent=2, allow_nan=False)``'s, byte for
    byte, made in one pass (the standard library indents with its pure-Python encoder,
    which hands every piece up through a generator per level: the JSON of a verify of
    1000 logs took 0.11-0.16 s there, and cleaning it first 0.06-0.08 s more).
    """
    return _json(document, "\n") + "\n"


_STRING = json.encoder.encode_basestring_ascii  # the json module's own (C) string encoder
_FLOAT = float.__repr__


def _json(value: Any, newline: str) -> str:
    """``value`` (with :func:`clean`'s rules) as ``json.dumps(..., indent=2)`` writes it
    at the depth whose line break and indentation ``newline`` is."""
    kind = type(value)
    if kind is float:
        return _FLOAT(value) if math.isfinite(value) else "null"
    if kind is str:
        return _STRING(value)
    if kind is list or kind is tuple:
        if not value:
            return "[]"
        inner = newline + "  "
        parts = []
        for item in value:  # floats inline: most items of a document are
            if type(item) is float:
                parts.append(_FLOAT(item) if math.isfinite(item) else "null")
            else:
                parts.append(_json(item, inner))
        return "[" + inner + ("," + inner).join(parts) + newline + "]"
    if kind is dict:
        if not value:
            return "{}"
        inner = newline + "  "
        parts = [_STRING(str(k)) + ": " + _json(v, inner) for k, v in value.items()]
        return "{" + inner + ("," + inner).join(parts) + newline + "}"
    if value is None:
        return "null"
    if value is True:
        return "true"
    if value is False:
        return "false"
    if kind is int:
        return int.__repr__(value)
    cleaned = clean(value)
    if cleaned is not value:  # numpy values, other mappings and sequences
        return _json(cleaned, newline)
    if isinstance(value, str):  # what json.dumps does with the subclasses clean keeps
        return _STRING(value)
    if isinstance(value, int):
        return int.__repr__(value)
    if isinstance(value, float):  # finite: clean turned it into None otherwise
        return _FLOAT(value)
    raise TypeError(f"Object of type {kind.__name__} is not JSON serializable")


def _ellipse(e: Ellipse) -> dict[str, float]:
    return {
        "confidence": e.confidence,
        "semi_major": e.semi_major_m,
        "semi_minor": e.semi_minor_m,
        "orientation": e.orientation_rad,
    }


def _start(start: Start) -> dict[str, Any]:
    return {
        "t": start.t_s,
        "pose": start.pose,
        "cov": start.cov,
        "source": start.source.value,
        "given": start.given_axes,
    }


#: The keys of the ``linearisation`` block: the fields and properties of
#: :class:`~odocov.propagation.sigma.Linearisation`, ``heading_sigma`` in rad.
_LINEARISATION_KEYS = (
    "confidence", "first_order_coverage", "first_order_coverage_pose", "mean_shift",
    "semi_axis_ratio", "heading_sigma", "disagree", "heading_too_uncertain",
)  # fmt: skip


def linearisation_document(check: Linearisation) -> dict[str, Any]:
    """The ``linearisation`` block: first order against sigma points (SI units)."""
    return {
        key: getattr(check, "heading_sigma_rad" if key == "heading_sigma" else key)
        for key in _LINEARISATION_KEYS
    }


def replay_document(
    result: Replay,
    params_path: str | Path,
    notes: Sequence[str] = (),
    *,
    effects: Sequence[EffectName] = DEFAULT_EFFECTS,
) -> dict[str, Any]:
    """The replay JSON: the fixed keys first, then start, sigma, ellipse and notes.

    Args:
        result: the replayed run.
        params_path: the params file it used (written as ``params``).
        notes: remarks on the run (the log's and the method's).
        effects: what C_p was made of (``--effects``), written as ``effects``.

    Returns:
        A document of plain lists, numbers, strings, booleans and None; ``sigma``
        holds the endpoint's standard deviations [m, m, rad], ``ellipse`` its 95 %
        x-y ellipse (semi-axes in m, orientation in rad from x), ``linearisation``
        the comparison of first order and sigma points at the endpoint.
    """
    cov = 0.5 * (result.end.cov[0] + result.end.cov[0].T)  # symmetric to the last bit
    endpoint: dict[str, Any] = {"t": result.end_t_s, "pose": result.end.pose[0], "cov": cov}
    if result.method is Method.SIGMA:
        endpoint["mean_shift"] = result.end.mean[0] - result.end.pose[0]
    return dict(
        clean(
            {
                "method": result.method.value,
                "steps": result.steps,
                "endpoint": endpoint,
                "integration": result.integration.value,
                "effects": [e.value for e in effects],
                "log": result.source,
                "params": str(params_path),
                "start": _start(result.start),
                "sigma": {
                    "x": math.sqrt(max(cov[0, 0], 0.0)),
                    "y": math.sqrt(max(cov[1, 1], 0.0)),
                    "theta": math.sqrt(max(cov[2, 2], 0.0)),
                },
                "ellipse": _ellipse(confidence_ellipse(cov[:2, :2], 0.95)),
                "linearisation": linearisation_document(result.linearisation()),
                "notes": list(notes),
                "odocov_version": __version__,
            }
        )
    )


def _endpoint(fix: FixCheck, method: CheckMethod) -> dict[str, Any]:
    more = (
        {"mean_shift": fix.mean_shift}
        if method is not Method.EXACT and method is not Method.PAPER
        else {}
    )
    return {
        # the fixed keys (README: Outputs of verify)
        "odometry": fix.odometry,
        "reference": fix.reference,
        "cov": fix.cov_odo,
        "d2": fix.d2,
        "inside": fix.inside,
        # more
        "t": fix.t_s,
        "cov_fix": fix.cov_fix,
        "innovation": fix.innovation,
        "d2_pose": fix.d2_pose,
        "inside_pose": fix.inside_pose,
        "pose_tested": fix.pose_tested,
        "ellipse": _ellipse(fix.ellipse),
        **more,
    }


def run_document(run: RunCheck, copy: LogCopy | None = None) -> dict[str, Any]:
    """One entry of ``logs``: the endpoint test, the start and every compared fix.

    Args:
        run: the checked run.
        copy: when the run repeats an earlier log of the set: which (``copy_of``).
    """
    fixes = run.fixes
    inside = fixes.inside(run.confidence)
    inside_pose = fixes.inside_pose(run.confidence)
    doc = {
        "log": run.source,
        "endpoint": _endpoint(run.endpoint, run.method),
        "index": run.index,
        "start": _start(run.start),
        "fixes": {
            "count": len(fixes),
            "inside": int(np.count_nonzero(inside)),
            "inside_pose": int(np.count_nonzero(inside_pose)),
            "pose_tested": int(np.count_nonzero(fixes.pose_tested)),
            "t": fixes.t_s,
            "d2": fixes.d2,
            "d2_pose": fixes.d2_pose,
            "inside_flags": inside,
        },
        "linearisation": linearisation_document(run.linearisation),
        "notes": list(run.notes),
        "copy_of": None,
        **({} if run.sampled is None else {"montecarlo": sampled_document(run.sampled)}),
    }
    if copy is not None:
        doc["copy_of"] = {"log": copy.same_as, "index": copy.same_as_index}
    return doc


def stacked_document(test: StackedTest) -> dict[str, Any]:
    """A stacked chi-square test (:class:`odocov.joint.StackedTest`) as JSON."""
    return {
        "d2": test.d2,
        "dof": test.dof,
        "runs": test.runs,
        "p_value": test.p_value,
        "rejected": test.rejected,
        "lower": test.lower,
        "upper": test.upper,
    }


#: What the ``same_robot`` block of verify's JSON tests, in words.
SAME_ROBOT_TEST = (
    "the runs as one vehicle's: stacked chi-square of every run's endpoint x-y innovation,"
    " with the cross-run covariance A_i C_p A_j^T of their shared parameter error"
)


def same_robot_document(same: SameRobot) -> dict[str, Any]:
    """The ``same_robot`` block: the stacked tests of one vehicle's runs and their verdict."""
    return {
        "test": SAME_ROBOT_TEST,
        "verdict": same.verdict.value,
        "endpoints": stacked_document(same.endpoints),
        "consistency": same.consistency.value,
        "endpoints_pose": stacked_document(same.endpoints_pose),
        "every_fix": stacked_document(same.every_fix),
        "strict": same.strict,
        "reasons": list(same.reasons),
    }


def sampled_document(tests: SampledFixes) -> dict[str, Any]:
    """The ``montecarlo`` block of a run checked with ``--method montecarlo``, per fix.

    ``p_value`` is the share of runs at least as far from their mean as the fix (x-y;
    ``p_value_pose`` the full pose); the run's ``d2`` are the chi-square d2 of these;
    ``d2_sample`` the fix's squared Mahalanobis distance from the runs' mean and
    covariance (plus the fix's own), for comparison.
    """
    return {
        "samples": tests.samples,
        "tested": tests.tested,
        "p_value": tests.p_value,
        "p_value_pose": tests.p_value_pose,
        "d2_sample": tests.d2_sample,
        "d2_sample_pose": tests.d2_sample_pose,
    }


def verify_document(result: VerifyResult, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The verify JSON: the fixed keys first, then statistics, errors and ``extra``.

    ``logs`` holds every verified log in input order, copies of an earlier log too (with
    ``copy_of``); the statistics (``runs``, ``inside``, ...) count each run once.
    ``verdict`` is ``none`` when no log could be verified.

    Args:
        result: the verification.
        extra: more top-level keys (e.g. ``params``, ``odocov_version``).

    Returns:
        A document of plain lists, numbers, strings, booleans and None.
    """
    s = result.statistics
    entries = [(r.index, run_document(r)) for r in result.runs]
    entries += [(c.index, run_document(c.run, c)) for c in result.copies]
    doc: dict[str, Any] = {
        "confidence": result.confidence,
        "verdict": result.verdict.value,
        "inside_rate": None if s is None else s.inside_rate,
        "logs": [entry for _, entry in sorted(entries, key=lambda item: item[0])],
        "method": result.method.value,
        "integration": result.integration.value,
        "errors": [
            {"log": f.source, "index": f.index, "error": f.message} for f in result.failures
        ],
        "verified": result.verified,
        "not_verified": len(result.failures),
        "copies": [
            {
                "log": c.source,
                "index": c.index,
                "same_as": c.same_as,
                "same_as_index": c.same_as_index,
            }
            for c in result.copies
        ],
    }
    if s is not None:
        doc.update(
            {
                "alpha": s.alpha,
                "strict": s.strict,
                "runs": s.runs,
                "inside": s.inside,
                "outside": s.outside,
                "threshold": {
                    "d2": s.threshold,
                    "d2_pose": chi2_quantile(result.confidence, DOF_POSE),
                },
                "binomial": {
                    "null_outside_rate": float(f"{1.0 - s.confidence:.12g}"),
                    "p_value": s.p_value,
                    "rejected": s.p_value < s.alpha,
                    "inside_rate_interval": list(s.inside_rate_interval),
                },
                "anees": {
                    "value": s.anees,
                    "dof": DOF_XY,
                    "lower": s.anees_bounds[0],
                    "upper": s.anees_bounds[1],
                    "consistency": s.consistency.value,
                },
                "pose_inside": result.pose_inside,
                "pose_tested": result.pose_tested,
                "reasons": list(result.reasons),
                "same_robot": (
                    None if result.same_robot is None else same_robot_document(result.same_robot)
                ),
            }
        )
    if extra:
        doc.update({k: v for k, v in extra.items() if k not in doc})
    return dict(clean(doc))


# --- odocov montecarlo ----------------------------------------------------------------


def _normality(test: Normality) -> dict[str, Any]:
    return {
        "dof": test.dof,
        "bins": test.bins,
        "samples": test.samples,
        "statistic": test.statistic,
        "p_value": test.p_value,
        "normal": test.normal,
    }


def _comparison(c: CovarianceComparison) -> dict[str, Any]:
    return {
        "norm2_xy": c.norm2_xy,
        "norm2": c.norm2,
        "frobenius_xy": c.frobenius_xy,
        "frobenius": c.frobenius,
        "axis_angle": c.axis_angle_rad,
        "eigenvalue_ratio": c.eigenvalue_ratio,
        "sigma_ratio": c.sigma_ratio,
        "max_z": c.max_z,
        "z_limit": c.z_limit,
        "within_sampling_error": c.within_sampling_error,
    }


def montecarlo_point_document(point: Point) -> dict[str, Any]:
    """One point of a Monte Carlo comparison: ``mc``, ``propagated`` and ``comparison``.

    ``mc`` holds the runs' ``mean`` and ``cov`` (the fixed keys), the nominal pose, the
    standard errors of ``cov`` and the normality tests; ``propagated`` each method's
    ``mean`` and ``cov``; ``comparison`` each method's measures against ``mc.cov``.
    """
    names = ("x", "y", "theta")
    return {
        "t": point.t_s,
        "step": point.step,
        "travelled": point.travelled_m,
        "mc": {
            "mean": point.mean,
            "cov": 0.5 * (point.cov + point.cov.T),
            "nominal": point.nominal,
            "mean_shift": point.mean - point.nominal,
            "standard_errors": point.standard_errors,
            "spread": point.spread_m,
            "no_spread": point.no_spread,
            "normality": {
                "xy": _normality(point.normality_xy),
                "pose": _normality(point.normality),
                **{n: _normality(t) for n, t in zip(names, point.marginal, strict=True)},
            },
        },
        "propagated": {
            m.value: {"mean": mean, "cov": 0.5 * (cov + cov.T)}
            for m, (mean, cov) in point.propagated.items()
        },
        "comparison": {m.value: _comparison(c) for m, c in point.comparison.items()},
    }


def _envelope(envelope: Envelope) -> dict[str, Any]:
    """Per method and parameter, sqrt(d2)/k at +k and -k: min, median, max (1 on the
    envelope of the k sigma ellipses), and the largest off-axis share."""
    methods: dict[str, Any] = {}
    for method in envelope.ratio:
        summary = envelope.summary(method)
        off = envelope.off_axis[method]
        per: dict[str, Any] = {}
        for j, key in enumerate(PARAMETER_KEYS):
            per[key] = {
                sign: {
                    "min": summary[j, s, 0],
                    "median": summary[j, s, 1],
                    "max": summary[j, s, 2],
                    "off_axis_max": float(np.nanmax(off[j, s]))
                    if np.any(np.isfinite(off[j, s]))
                    else None,
                }
                for s, sign in enumerate(("plus", "minus"))
            }
        methods[method.value] = per
    return {"k": envelope.k, "points": int(envelope.index.shape[0]), "methods": methods}


def montecarlo_document(
    run: MonteCarloRun, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The montecarlo JSON: the fixed keys first (``samples``, ``mc``, ``propagated``),
    then ``comparison``, the settings, the other points, the envelope and ``extra``.

    Args:
        run: the Monte Carlo verification.
        extra: more top-level keys (e.g. ``seed``, ``params``, ``notes``).

    Returns:
        A document of plain lists, numbers, strings, booleans and None (SI units).
    """
    end = montecarlo_point_document(run.endpoint)
    doc: dict[str, Any] = {
        "samples": run.samples,
        "mc": end["mc"],
        "propagated": end["propagated"],
        "comparison": end["comparison"],
        "t": end["t"],
        "travelled": end["travelled"],
        "method": run.method.value,
        "integration": run.integration.value,
        "effects": [e.value for e in run.effects],
        "model_noise": run.model_noise,
        "log": run.source,
        "steps": run.steps,
        "start": _start(run.start),
        "parameter_cov": run.params.cov_params,
        "at": [montecarlo_point_document(p) for p in run.points[1:]],
    }
    if run.declared is not None:
        doc["declared"] = {"cov": run.declared.cov[0]}
    if run.envelope is not None:
        doc["envelope"] = _envelope(run.envelope)
    if extra:
        doc.update({k: v for k, v in extra.items() if k not in doc})
    doc.setdefault("odocov_version", __version__)
    return dict(clean(doc))
