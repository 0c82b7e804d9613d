"""Short plain-text descriptions of verify results, shared by every report format.

Lengths are shown in millimetres and angles in degrees for people; the JSON keeps SI.
"""

from __future__ import annotations

import math

from odocov.ellipse import chi2_quantile
from odocov.verify import RunCheck, SetStatistics, Verdict, VerifyResult

__all__ = [
    "endpoint_message",
    "format_d2",
    "percent",
    "run_counts_as_failure",
    "statistics_lines",
]


def percent(fraction: float) -> str:
    """0.95 -> '95 %', 0.9545 -> '95.45 %'."""
    return f"{100.0 * fraction:.4g} %"


def format_d2(d2: float) -> str:
    """A d2 value for people (inf when the test covariance is singular)."""
    return "inf" if not math.isfinite(d2) else f"{d2:.3f}"


def endpoint_message(run: RunCheck) -> str:
    """One line: the endpoint's d2 against its limit, and the ellipse it was tested against.

    Example: ``inside: d2 = 1.234 <= 5.991 (95 % ellipse of C_odo + C_fix: 4.12 mm x
    1.05 mm, major axis at 12.3 deg; innovation dx = 1.20 mm, dy = -0.40 mm,
    dtheta = 0.0012 deg; full pose d2 = 2.345)``.
    """
    end = run.endpoint
    limit = chi2_quantile(run.confidence, 2)
    e = end.ellipse
    dx, dy, dth = end.innovation
    relation = "<=" if end.inside else ">"
    return (
        f"{'inside' if end.inside else 'outside'}: d2 = {format_d2(end.d2)} {relation}"
        f" {limit:.3f} ({percent(run.confidence)} ellipse of C_odo + C_fix:"
        f" {1e3 * e.semi_major_m:.3g} mm x {1e3 * e.semi_minor_m:.3g} mm, major axis at"
        f" {math.degrees(e.orientation_rad):.1f} deg; innovation dx = {1e3 * dx:.3g} mm,"
        f" dy = {1e3 * dy:.3g} mm, dtheta = {math.degrees(dth):.3g} deg;"
        f" full pose d2 = {format_d2(end.d2_pose)})"
    )


def run_counts_as_failure(run: RunCheck, result: VerifyResult) -> bool:
    """Whether a run is reported as failed: outside, and the set's verdict is FAIL.

    In a set that passes, a few endpoints outside are what a correct 95 % ellipse
    predicts; they are reported, but not as failures, so that failures in a JUnit
    report agree with the exit code.
    """
    return (not run.inside) and result.verdict is Verdict.FAIL


def statistics_lines(s: SetStatistics) -> list[str]:
    """The set statistics as a few lines for people."""
    lo, hi = s.inside_rate_interval
    a_lo, a_hi = s.anees_bounds
    lines = [
        f"{s.inside} of {s.runs} endpoints inside their {percent(s.confidence)} ellipse"
        f" ({percent(s.inside_rate)}; {percent(1 - s.alpha)} interval"
        f" {percent(lo)} to {percent(hi)})",
    ]
    if s.runs > 1:
        lines.append(
            f"binomial test of at most {percent(1 - s.confidence)} outside:"
            f" p = {s.p_value:.3g} (alpha {s.alpha:g})"
            + (", rejected" if s.p_value < s.alpha else ", not rejected")
        )
    anees = "inf" if not math.isfinite(s.anees) else f"{s.anees:.3g}"
    lines.append(
        f"ANEES {anees} (expected {s.anees_dof}; {percent(1 - s.alpha)} bounds"
        f" {a_lo:.3g} to {a_hi:.3g}): {s.consistency.value}"
    )
    return lines
