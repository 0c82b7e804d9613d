"""The JSON document of ``odocov verify`` (DESIGN §8).

The fixed keys are ``confidence``, ``verdict``, ``inside_rate`` and ``logs`` (each
with ``log`` and ``endpoint``: ``odometry``, ``reference``, ``cov``, ``d2``,
``inside``); everything else is added beside them. Numbers are SI (metres,
radians, seconds). JSON has no infinity, so a non-finite number (a d2 against a
singular test covariance) is written as ``null``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from odocov.ellipse import chi2_quantile
from odocov.verify import DOF_POSE, DOF_XY, FixCheck, RunCheck, VerifyResult

__all__ = ["clean", "run_document", "verify_document"]


def clean(value: Any) -> Any:
    """numpy arrays and scalars into plain lists and numbers; non-finite floats into None."""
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


def _ellipse(fix: FixCheck) -> dict[str, float]:
    e = fix.ellipse
    return {
        "confidence": e.confidence,
        "semi_major": e.semi_major_m,
        "semi_minor": e.semi_minor_m,
        "orientation": e.orientation_rad,
    }


def _endpoint(fix: FixCheck) -> dict[str, Any]:
    return {
        # DESIGN §8 fixed keys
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
        "ellipse": _ellipse(fix),
    }


def run_document(run: RunCheck) -> dict[str, Any]:
    """One entry of ``logs``: the endpoint test, the start and every compared fix."""
    fixes = run.fixes
    inside = fixes.inside(run.confidence)
    inside_pose = fixes.inside_pose(run.confidence)
    return {
        "log": run.source,
        "endpoint": _endpoint(run.endpoint),
        "index": run.index,
        "start": {
            "t": run.start.t_s,
            "pose": run.start.pose,
            "cov": run.start.cov,
            "source": run.start.source.value,
        },
        "fixes": {
            "count": len(fixes),
            "inside": int(np.count_nonzero(inside)),
            "inside_pose": int(np.count_nonzero(inside_pose)),
            "t": fixes.t_s,
            "d2": fixes.d2,
            "d2_pose": fixes.d2_pose,
            "inside_flags": inside,
        },
        "notes": list(run.notes),
    }


def verify_document(result: VerifyResult, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The verify JSON: the DESIGN §8 keys first, then statistics, errors and ``extra``.

    Args:
        result: the verification.
        extra: more top-level keys (e.g. ``params``, ``odocov_version``).

    Returns:
        A document of plain lists, numbers, strings, booleans and None.
    """
    s = result.statistics
    doc: dict[str, Any] = {
        "confidence": result.confidence,
        "verdict": result.verdict.value,
        "inside_rate": None if s is None else s.inside_rate,
        "logs": [run_document(r) for r in result.runs],
        "method": result.method.value,
        "errors": [
            {"log": f.source, "index": f.index, "error": f.message} for f in result.failures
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
                "pose_inside": sum(r.endpoint.inside_pose for r in result.runs),
                "reasons": list(s.reasons),
            }
        )
    if extra:
        doc.update({k: v for k, v in extra.items() if k not in doc})
    return dict(clean(doc))
