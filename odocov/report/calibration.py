"""The reports of ``odocov calibrate``: its JSON summary, the text it prints, its HTML page.

One result object (:class:`odocov.calibrate.Calibration`) is rendered three ways; the
JSON keeps SI units (metres, radians), the text and the page show millimetres and
degrees. The figures are drawn by :mod:`odocov.report.plots`.
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from odocov import __version__
from odocov.calibrate import Calibration, Direction, KinematicsFit, ModelFit
from odocov.params import PARAMETER_KEYS, ModelForm
from odocov.report.document import clean, same_robot_document
from odocov.report.html import draw_figures, figure_section
from odocov.report.text import format_d2, percent, printable, stacked_line
from odocov.umbmark import Umbmark
from odocov.verify import VerifyResult

__all__ = [
    "FIGURE_TITLES",
    "calibration_document",
    "calibration_html",
    "calibration_summary",
    "model_label",
    "report_files",
]

#: The parameters by name, in the order [RR, RL, b].
_NAMES = ("RR", "RL", "b")

#: Axis labels of the model variances, by form and key.
_MODEL_LABELS = {
    (ModelForm.INCREMENT_SQUARED, "xy"): "ξ_xy: x and y variance per |Φ_k|² [m²/m²]",
    (ModelForm.INCREMENT_SQUARED, "heading"): "ξ_δ: heading variance per |Φ_k|² [rad²/m²]",
    (ModelForm.INCREMENT, "xy"): "ξ_xy: x and y variance per |Φ_k| [m²/m]",
    (ModelForm.INCREMENT, "heading"): "ξ_δ: heading variance per |Φ_k| [rad²/m]",
    (ModelForm.WHEEL, "right"): "k_R: right-wheel travel variance per metre [m²/m]",
    (ModelForm.WHEEL, "left"): "k_L: left-wheel travel variance per metre [m²/m]",
}

#: Captions of the figures of ``--report DIR``, by file stem.
FIGURE_TITLES = {
    "d2": "Endpoint d² of each calibration run with the input and with the calibrated params",
    "endpoints_before": "Endpoint innovations with the input params (the paper's Figs. 11, 13)",
    "endpoints_after": "Endpoint innovations with the calibrated params (in-sample)",
    "profile": "Profile likelihood of the model variances, with their intervals",
    "umbmark": "UMBmark: return errors of the squares driven each way (Borenstein & Feng 1996)",
}


def model_label(form: ModelForm, key: str) -> str:
    """The name and unit of a model variance, e.g. ``ξ_xy: x and y variance per |Φ_k| [m²/m]``."""
    return _MODEL_LABELS[(form, key)]


def _by_parameter(values: npt.ArrayLike) -> dict[str, float]:
    return {k: float(v) for k, v in zip(PARAMETER_KEYS, np.asarray(values).reshape(3), strict=True)}


def _direction(d: Direction, nominal: npt.ArrayLike) -> dict[str, Any]:
    rel = d.change / np.asarray(nominal, dtype=np.float64)
    return {
        "description": d.description,
        "change": _by_parameter(d.change),
        "relative_change": _by_parameter(rel / np.linalg.norm(rel)),
        "information": d.information,
        "variance_ratio": d.variance_ratio,
        "identified": d.identified,
    }


def _kinematics(k: KinematicsFit) -> dict[str, Any]:
    return {
        "prior": {
            "nominal": _by_parameter(k.prior_nominal),
            "sigma": _by_parameter(np.sqrt(np.diag(k.prior_cov))),
            "cov": k.prior_cov,
        },
        "nominal": _by_parameter(k.nominal),
        "sigma": _by_parameter(k.sigma),
        "correlation": k.correlation,
        "cov": k.cov,
        "directions": [_direction(d, k.prior_nominal) for d in k.directions],
        "not_identifiable": [d.description for d in k.not_identified],
        "fixed": list(k.fixed),
        "iterations": k.iterations,
        "converged": k.converged,
    }


def _model(m: ModelFit) -> dict[str, Any]:
    return {
        "form": m.form.value,
        "confidence": m.confidence,
        "interval": "profile likelihood",
        "estimates": {
            e.key: {
                "value": e.value,
                "lower": e.lower,
                "upper": e.upper,
                "standard_error": e.standard_error,
                "prior": e.prior,
                "identifiable": e.identifiable,
            }
            for e in m.estimates
        },
        "log_likelihood": m.log_likelihood,
        "log_likelihood_prior": m.log_likelihood_prior,
        "converged": m.converged,
    }


def _umbmark(u: Umbmark, after: Umbmark | None, k: KinematicsFit | None) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "side": u.side_m,
        "clockwise": [{"log": s.source, "error": s.error} for s in u.clockwise],
        "counter_clockwise": [{"log": s.source, "error": s.error} for s in u.counter_clockwise],
        "centre_cw": u.centre_cw,
        "centre_ccw": u.centre_ccw,
        "e_max_syst": u.e_max_syst_m,
        "alpha": u.alpha_rad,
        "beta": u.beta_rad,
        "alpha_from_y": u.alpha_y_rad,
        "beta_from_y": u.beta_y_rad,
        "e_d": u.e_d,
        "e_b": u.e_b,
        "nominal": None if u.nominal is None else _by_parameter(u.nominal),
    }
    if k is not None:
        doc["least_squares"] = _least_squares_factors(k)
    if after is not None:
        doc["after"] = {
            "centre_cw": after.centre_cw,
            "centre_ccw": after.centre_ccw,
            "e_max_syst": after.e_max_syst_m,
        }
    return doc


def _least_squares_factors(k: KinematicsFit) -> dict[str, float]:
    """UMBmark's E_d and E_b of the least-squares fit: its radius ratio and wheelbase relative
    to the input's."""
    p0, p = k.prior_nominal, k.nominal
    return {"e_d": float((p[0] / p[1]) / (p0[0] / p0[1])), "e_b": float(p[2] / p0[2])}


def _verification(result: VerifyResult) -> dict[str, Any]:
    s = result.statistics
    if s is None:
        return {}
    return {
        "runs": s.runs,
        "inside": s.inside,
        "inside_rate": s.inside_rate,
        "inside_rate_interval": list(s.inside_rate_interval),
        "anees": s.anees,
        "anees_bounds": list(s.anees_bounds),
        "pose_inside": result.pose_inside,
        "pose_tested": result.pose_tested,
        "same_robot": None if result.same_robot is None else same_robot_document(result.same_robot),
        "verdict": result.verdict.value,
    }


def calibration_document(
    cal: Calibration, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The JSON summary of ``odocov calibrate --json``.

    Args:
        cal: the calibration.
        extra: more top-level keys (``params``, ``out``, ``notes``...).

    Returns:
        A document of plain lists, numbers, strings, booleans and None (SI units).
    """
    logs = []
    for run_in, run_out in zip(cal.before.runs, cal.after.runs, strict=True):
        logs.append(
            {
                "log": run_in.source,
                "fixes": len(run_in.fixes),
                **{
                    stage: {
                        "d2": run.d2,
                        "d2_pose": run.endpoint.d2_pose,
                        "inside": run.inside,
                        "innovation": run.endpoint.innovation,
                    }
                    for stage, run in (("before", run_in), ("after", run_out))
                },
            }
        )
    doc: dict[str, Any] = {
        "method": cal.method.value,
        "integration": cal.integration.value,
        "fit": cal.fit.value,
        "confidence": cal.confidence,
        "runs": cal.runs,
        "observations": cal.observations,
        "model": None if cal.model is None else _model(cal.model),
        "kinematics": None if cal.kinematics is None else _kinematics(cal.kinematics),
        "umbmark": (
            None
            if cal.umbmark is None
            else _umbmark(cal.umbmark, cal.umbmark_after, cal.kinematics)
        ),
        "before": _verification(cal.before),
        "after": _verification(cal.after),
        "logs": logs,
        "notes": list(cal.notes),
        "odocov_version": __version__,
    }
    if extra:
        doc.update({k: v for k, v in extra.items() if k not in doc or k == "notes"})
    return dict(clean(doc))


# --- text ----------------------------------------------------------------------------


def _mm(value_m: float) -> str:
    return f"{1e3 * value_m:.6g}"


def _model_lines(m: ModelFit) -> list[str]:
    lines = [
        f"model     form {m.form.value}: maximum likelihood, {percent(m.confidence)}"
        " profile-likelihood intervals"
    ]
    width = max(len(e.key) for e in m.estimates)
    for e in m.estimates:
        if not e.identifiable:
            lines.append(
                f"          {e.key:<{width}} = {e.value:.3g}  not identifiable (no run depends on"
                " it): kept from the input"
            )
            continue
        upper = f"{e.upper:.3g}" if math.isfinite(e.upper) else "inf"
        lines.append(
            f"          {e.key:<{width}} = {e.value:.3g}  ({e.lower:.3g} to {upper};"
            f" input {e.prior:.3g})"
        )
    return lines


def _kinematics_lines(k: KinematicsFit) -> list[str]:
    sigma0 = np.sqrt(np.diag(k.prior_cov))
    lines = [f"kinematics    {'fitted ± sigma [mm]':<26} input ± sigma [mm]"]
    for i, name in enumerate(_NAMES):
        fitted = f"{_mm(k.nominal[i])} ± {1e3 * k.sigma[i]:.3g}"
        lines.append(
            f"          {name:<3} {fitted:<26} {_mm(k.prior_nominal[i])} ± {1e3 * sigma0[i]:.3g}"
        )
    c = k.correlation
    lines.append(
        f"          correlation RR-RL {c[0, 1]:.3f}, RR-b {c[0, 2]:.3f}, RL-b {c[1, 2]:.3f}"
    )
    for d in k.not_identified:
        lines.append(
            f"          not identifiable: {d.description} (the runs reduce its prior variance by"
            f" {percent(1.0 - 1.0 / (1.0 + d.information))}); it keeps its prior"
        )
    if k.fixed:
        lines.append(
            f"          {', '.join(k.fixed)}: zero uncertainty in the input, so not fitted"
        )
    return lines


def _umbmark_lines(u: Umbmark, after: Umbmark | None, k: KinematicsFit | None) -> list[str]:
    def centre(c: npt.NDArray[np.float64] | None) -> str:
        return "-" if c is None else f"({1e3 * c[0]:.3g}, {1e3 * c[1]:.3g}) mm"

    lines = [
        f"umbmark   {len(u.clockwise)} clockwise and {len(u.counter_clockwise)} counter-clockwise"
        f" squares of {u.side_m:.3g} m: centres of gravity cw {centre(u.centre_cw)},"
        f" ccw {centre(u.centre_ccw)}; E_max,syst {1e3 * u.e_max_syst_m:.3g} mm"
    ]
    if u.e_d is not None and u.e_b is not None and u.alpha_rad is not None:
        text = (
            f"          alpha {math.degrees(u.alpha_rad):.3g} deg, beta"
            f" {math.degrees(u.beta_rad or 0.0):.3g} deg: E_d = {u.e_d:.6f}, E_b = {u.e_b:.6f}"
        )
        if k is not None:
            ls = _least_squares_factors(k)
            text += f" (least squares: E_d = {ls['e_d']:.6f}, E_b = {ls['e_b']:.6f})"
        lines.append(text)
    else:
        lines.append("          corrections need squares driven both ways")
    if after is not None:
        lines.append(
            f"          with the calibrated params: E_max,syst {1e3 * after.e_max_syst_m:.3g} mm"
        )
    return lines


def _verification_line(label: str, result: VerifyResult) -> str:
    s = result.statistics
    if s is None:
        return f"{label:<9} no run could be checked"
    text = (
        f"{label:<9} {s.inside} of {s.runs} endpoints inside their {percent(s.confidence)}"
        f" ellipse ({percent(s.inside_rate)}), ANEES {s.anees:.3g}"
    )
    if result.same_robot is not None:
        text += f"; one vehicle: {stacked_line(result.same_robot.endpoints)}"
    return text


def calibration_summary(cal: Calibration, out: str | None = None) -> str:
    """The text ``odocov calibrate`` prints.

    Args:
        cal: the calibration.
        out: the params file written, for the last line.
    """
    lines = [
        f"calibrate {cal.runs} log(s), {cal.observations} innovations at their fixes, fit"
        f" {cal.fit.value}, {cal.method.value} method, {cal.integration.value} integration"
    ]
    if cal.model is not None:
        lines += _model_lines(cal.model)
    if cal.kinematics is not None:
        lines += _kinematics_lines(cal.kinematics)
    if cal.umbmark is not None:
        lines += _umbmark_lines(cal.umbmark, cal.umbmark_after, cal.kinematics)
    lines.append(_verification_line("before", cal.before))
    lines.append(
        _verification_line("after", cal.after) + " (the runs it was fitted on: verify other runs)"
    )
    lines += [f"note      {n}" for n in cal.notes]
    if out is not None:
        lines.append(f"wrote     {out}")
    return printable("\n".join(lines))


# --- HTML ----------------------------------------------------------------------------

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 75em; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.outside td { background: #fdecea; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #555; }
.settings { color: #555; }
"""


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["<table>", "<tr>" + "".join(f"<th>{_e(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return out


def calibration_html(
    cal: Calibration,
    figures: Mapping[str, bytes] | None = None,
    settings: Mapping[str, str] | None = None,
    missing: Sequence[str] = (),
) -> str:
    """The self-contained HTML page of ``odocov calibrate --report DIR``.

    Args:
        cal: the calibration.
        figures: PNG bytes by name (see :data:`FIGURE_TITLES`), embedded in this order.
        settings: shown under the heading (input and output params, odocov version).
        missing: one line for each figure that could not be drawn.
    """
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>odocov calibrate: {cal.runs} runs</title>",
        f"<style>{_STYLE}</style></head><body>",
        f"<h1>odocov calibrate: {cal.runs} runs, fit {_e(cal.fit.value)}</h1>",
    ]
    info = {
        "method": cal.method.value,
        "integration": cal.integration.value,
        "innovations": str(cal.observations),
    }
    info.update(settings or {})
    parts.append(
        '<p class="settings">'
        + " · ".join(f"{_e(k)}: <code>{_e(v)}</code>" for k, v in info.items())
        + "</p>"
    )
    parts.append(
        "<p>The runs are taken as one vehicle's: they share one parameter error. Every"
        " compared fix of every run enters one stacked Gaussian model of the innovations"
        " (the parameter error, the model noise carried from fix to fix, the fixes' own"
        " error); the model variances maximise its likelihood, and the wheel radii and the"
        " wheelbase are fitted by least squares with the input's values and uncertainty as"
        " the prior.</p>"
    )
    if cal.model is not None:
        m = cal.model
        parts.append(f"<h2>Model uncertainty (form {_e(m.form.value)})</h2>")
        rows = []
        for e in m.estimates:
            upper = f"{e.upper:.4g}" if math.isfinite(e.upper) else "∞"
            interval = f"{e.lower:.4g} to {upper}" if e.identifiable else "not identifiable"
            rows.append(
                [model_label(m.form, e.key), f"{e.value:.4g}", interval,
                 f"{e.standard_error:.3g}", f"{e.prior:.4g}"]
            )  # fmt: skip
        parts += _table(
            ["variance", "estimate", f"{percent(m.confidence)} interval (profile likelihood)",
             "standard error (Fisher)", "input"],
            rows,
        )  # fmt: skip
    if cal.kinematics is not None:
        k = cal.kinematics
        sigma0 = np.sqrt(np.diag(k.prior_cov))
        parts.append("<h2>Kinematic parameters</h2>")
        parts += _table(
            ["parameter", "fitted [mm]", "σ [mm]", "input [mm]", "input σ [mm]"],
            [
                [name, _mm(k.nominal[i]), f"{1e3 * k.sigma[i]:.3g}", _mm(k.prior_nominal[i]),
                 f"{1e3 * sigma0[i]:.3g}"]
                for i, name in enumerate(_NAMES)
            ],
        )  # fmt: skip
        c = k.correlation
        parts.append(
            f"<p>Correlation of the fitted parameters: RR–RL {c[0, 1]:.3f}, RR–b {c[0, 2]:.3f},"
            f" RL–b {c[1, 2]:.3f}.</p>"
        )
        parts += _table(
            ["direction of the parameters", "information (units of the prior's)",
             "variance left", "identifiable"],
            [
                [d.description, f"{d.information:.3g}", percent(d.variance_ratio),
                 "yes" if d.identified else "no: keeps its prior"]
                for d in k.directions
            ],
        )  # fmt: skip
    if cal.umbmark is not None:
        parts.append("<h2>UMBmark (Borenstein &amp; Feng 1996)</h2>")
        parts += [
            f"<p>{_e(line.strip())}</p>"
            for line in _umbmark_lines(cal.umbmark, cal.umbmark_after, cal.kinematics)
        ]
    parts.append("<h2>Before and after</h2>")
    parts += [
        f"<p>{_e(_verification_line(label, r).split(maxsplit=1)[1])} ({label})</p>"
        for label, r in (("input params", cal.before), ("calibrated params", cal.after))
    ]
    parts.append(
        "<p>The calibrated params are tested on the runs they were fitted to, which flatters"
        " them: verify them on other runs of the vehicle (<code>odocov verify OTHER_RUNS"
        " --params OUT.toml --same-robot</code>).</p>"
    )
    parts += figure_section(figures, missing, FIGURE_TITLES)
    parts.append(f"<h2>Runs ({cal.runs})</h2><table>")
    parts.append(
        "<tr><th>#</th><th>log</th><th>fixes</th><th>d² before</th><th>d² after</th>"
        "<th>e x, y after [mm]</th></tr>"
    )
    for i, (b, a) in enumerate(zip(cal.before.runs, cal.after.runs, strict=True)):
        css = "" if a.inside else ' class="outside"'
        dx, dy = a.endpoint.innovation[:2]
        parts.append(
            f'<tr{css}><td class="num">{i + 1}</td><td><code>{_e(b.source)}</code></td>'
            f'<td class="num">{len(b.fixes)}</td><td class="num">{format_d2(b.d2)}</td>'
            f'<td class="num">{format_d2(a.d2)}</td>'
            f'<td class="num">{1e3 * dx:.3g}, {1e3 * dy:.3g}</td></tr>'
        )
    parts.append("</table>")
    if cal.notes:
        parts.append("<h2>Notes</h2><ul>")
        parts += [f"<li>{_e(n)}</li>" for n in cal.notes]
        parts.append("</ul>")
    parts.append("</body></html>")
    return printable("\n".join(parts) + "\n")


def report_files(
    cal: Calibration, settings: Mapping[str, str] | None = None, *, alpha: float = 0.05
) -> tuple[dict[str, bytes | str], list[str]]:
    """The figures and the HTML page of ``--report DIR``, by file name, in writing order.

    A figure that cannot be drawn is left out (the page says so) rather than costing the
    report.

    Returns:
        The files, and one line for each figure that could not be drawn.
    """
    from odocov.report import plots  # matplotlib only when a report is wanted

    drawers: dict[str, Callable[[], bytes]] = {
        "d2": lambda: plots.d2_change_png(cal.before.runs, cal.after.runs, alpha=alpha),
        "endpoints_before": lambda: plots.endpoints_png(
            cal.before.runs, heading="With the input params"
        ),
        "endpoints_after": lambda: plots.endpoints_png(
            cal.after.runs, heading="With the calibrated params (the runs they were fitted on)"
        ),
    }
    model = cal.model
    if model is not None and any(e.identifiable for e in model.estimates):
        curves = [
            (model_label(model.form, e.key), e.profile, e.value, e.lower, e.upper, e.prior)
            for e in model.estimates
            if e.identifiable
        ]
        drawers["profile"] = lambda: plots.profile_png(curves, confidence=model.confidence)
    before = cal.umbmark
    if before is not None:
        drawers["umbmark"] = lambda: plots.umbmark_png(before, cal.umbmark_after)
    figures, problems = draw_figures(drawers)
    files: dict[str, bytes | str] = {f"{name}.png": png for name, png in figures.items()}
    files["report.html"] = calibration_html(cal, figures, settings, missing=problems)
    return files, problems
