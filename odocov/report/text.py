"""Plain text for people: the summaries replay and verify print, and the phrases
every report format shares.

Lengths are shown in millimetres below 1 m and in metres above (:func:`length_text`),
angles in degrees and headings wrapped to (-180 deg, 180 deg] (:func:`heading_text`);
the JSON keeps SI.
"""

from __future__ import annotations

import datetime
import enum
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from odocov.angles import wrap_angle
from odocov.ellipse import chi2_quantile
from odocov.joint import StackedTest
from odocov.params import DEFAULT_EFFECTS, EffectName, RobotParams
from odocov.propagation import Method
from odocov.propagation.sigma import HEADING_SIGMA_LIMIT_RAD, Linearisation
from odocov.replay import StartSource
from odocov.stats import binomial_sf
from odocov.verify import (
    DOF_XY,
    CheckMethod,
    LogCopy,
    RunCheck,
    SameRobot,
    SetStatistics,
    Verdict,
    VerifyResult,
)

__all__ = [
    "LIST_RUNS",
    "RunState",
    "copy_message",
    "count_of",
    "effects_notes",
    "endpoint_message",
    "fixes_inside",
    "format_d2",
    "format_d2_pose",
    "heading_text",
    "info_summary",
    "length_text",
    "linearisation_notes",
    "method_notes",
    "montecarlo_notes",
    "montecarlo_summary",
    "percent",
    "pose_line",
    "printable",
    "replay_summary",
    "run_counts_as_failure",
    "run_state",
    "same_robot_lines",
    "sampling_notes",
    "stacked_line",
    "statistics_lines",
    "verdict_line",
    "verify_summary",
]

#: Runs verify lists one per line at most (beyond, only those outside).
LIST_RUNS = 50


def percent(fraction: float) -> str:
    """0.95 -> '95 %', 0.9545 -> '95.45 %'."""
    return f"{100.0 * fraction:.4g} %"


def count_of(n: int, singular: str, plural: str) -> str:
    """``1 copy``, ``2 copies``."""
    return f"{n} {singular if n == 1 else plural}"


def printable(text: str) -> str:
    """Text that encodes as UTF-8: the bytes of a file name that are not UTF-8 (which
    Python keeps as lone surrogates) become U+FFFD, the replacement character."""
    try:
        raw = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:  # a lone surrogate that stands for no byte
        raw = text.encode("utf-8", "replace")
    return raw.decode("utf-8", "replace")


def format_d2(d2: float) -> str:
    """A d2 value for people (inf when the test covariance is singular)."""
    return "inf" if not math.isfinite(d2) else f"{d2:.3f}"


#: What the reports say where the full-pose test was not made (the fix has no heading).
NOT_TESTED = "not tested"


def format_d2_pose(d2_pose: float | None) -> str:
    """A full-pose d2 for people; ``not tested`` where the fix does not know its heading."""
    return NOT_TESTED if d2_pose is None else format_d2(d2_pose)


def length_text(value_m: float, significant: int | None = None) -> str:
    """A length for people: in millimetres below 1 m, in metres from 1 m on.

    Args:
        value_m: the length [m].
        significant: significant digits (``106 mm``, ``1.23 m``); None: two decimals in
            millimetres (``50.64 mm``), four in metres (``328.7565 m``).
    """

    def number(value: float, decimals: int) -> str:
        return f"{value:.{significant}g}" if significant else f"{value:.{decimals}f}"

    mm = number(1e3 * value_m, 2)
    if math.isfinite(value_m) and abs(float(mm)) < 1000.0:  # 999.996 mm is shown as 1.0000 m
        return f"{mm} mm"
    return f"{number(value_m, 4)} m"


def heading_text(heading_rad: float, decimals: int = 3) -> str:
    """A heading in degrees, wrapped to (-180 deg, 180 deg]: ``-161.599 deg``."""
    return f"{math.degrees(float(wrap_angle(heading_rad))):.{decimals}f} deg"


def endpoint_message(run: RunCheck) -> str:
    """One line: the endpoint's d2 against its limit, and the ellipse it was tested against.

    Example: ``inside: d2 = 1.234 <= 5.991 (95 % ellipse of C_odo + C_fix: 4.12 mm x
    1.05 mm, major axis at 12.3 deg; innovation dx = 1.2 mm, dy = -0.4 mm,
    dtheta = 0.0012 deg; full pose d2 = 2.345)``; for a fix without heading the
    innovation ends at dy and the full pose is ``not tested``.
    """
    end = run.endpoint
    limit = chi2_quantile(run.confidence, 2)
    e = end.ellipse
    dx, dy, dth = end.innovation
    relation = "<=" if end.inside else ">"
    heading = (
        f", dtheta = {math.degrees(dth):.3g} deg; full pose d2 = {format_d2_pose(end.d2_pose)}"
        if end.pose_tested
        else f" (the fix has no heading); full pose {NOT_TESTED}"
    )
    return (
        f"{'inside' if end.inside else 'outside'}: d2 = {format_d2(end.d2)} {relation}"
        f" {limit:.3f} ({percent(run.confidence)} ellipse of C_odo + C_fix:"
        f" {length_text(e.semi_major_m, 3)} x {length_text(e.semi_minor_m, 3)}, major axis at"
        f" {math.degrees(e.orientation_rad):.1f} deg; innovation dx = {length_text(dx, 3)},"
        f" dy = {length_text(dy, 3)}{heading})"
    )


def copy_message(copy: LogCopy) -> str:
    """One line: which log a copy repeats, e.g. ``same counts and fixes as logs/run_000``."""
    return f"same counts and fixes as {copy.same_as}: counted once"


def verdict_line(result: VerifyResult) -> str:
    """The verdict and what it is over: ``PASS``, ``FAIL over the 2 verified logs; 1 not
    verified`` (when some logs could not be verified: the exit code is then 2 whatever
    the verdict), or ``no verdict: none of the 3 logs could be verified``."""
    if result.verdict is Verdict.NONE:
        logs = len(result.failures)
        if logs <= 1:
            return "no verdict: " + ("no logs" if logs == 0 else "the log could not be verified")
        return f"no verdict: none of the {logs} logs could be verified"
    text = str(result.verdict.value).upper()
    if result.failures:
        verified = result.verified
        text += (
            f" over the {verified} verified log{'s' if verified != 1 else ''};"
            f" {len(result.failures)} not verified"
        )
    return text


class RunState(enum.Enum):
    """How a report shows a run's endpoint test."""

    INSIDE = "inside"
    OUTSIDE = "outside"  # and the set fails: a failure
    ALLOWED = "outside, allowed"  # in a set that passes: what a correct ellipse predicts


def run_state(run: RunCheck, result: VerifyResult) -> RunState:
    """Inside, outside (a failure), or outside but allowed by a set that passes."""
    if run.inside:
        return RunState.INSIDE
    return RunState.OUTSIDE if run_counts_as_failure(run, result) else RunState.ALLOWED


def fixes_inside(run: RunCheck) -> int:
    """How many of a run's compared fixes lie inside their x-y ellipse."""
    return int(run.fixes.inside(run.confidence).sum())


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


def stacked_line(test: StackedTest) -> str:
    """A stacked chi-square test in one phrase: ``d2 = 34.9 on 20 dof, p = 0.0208``."""
    d2 = "inf" if not math.isfinite(test.d2) else f"{test.d2:.4g}"
    return f"d2 = {d2} on {test.dof} dof, p = {test.p_value:.3g}"


def same_robot_lines(same: SameRobot) -> list[str]:
    """The stacked tests of one vehicle's runs (``--same-robot``) as a few lines for people."""
    t = same.endpoints
    verdict = "rejected" if t.rejected else "not rejected"
    return [
        f"one vehicle (--same-robot): the {t.runs} endpoints (x–y) stacked with the"
        f" cross-run covariance of their shared parameter error: {stacked_line(t)},"
        f" {verdict} at alpha {t.alpha:g} (one-sided, the verdict); against the two-sided"
        f" {percent(1 - t.alpha)} bounds {t.lower:.4g} to {t.upper:.4g}:"
        f" {same.consistency.value}",
        f"full pose at the endpoints: {stacked_line(same.endpoints_pose)}; every fix:"
        f" {stacked_line(same.every_fix)}",
        "the verdict is the stacked test's; the binomial test and ANEES assume independent"
        " runs (a fleet)",
    ]


def pose_line(result: VerifyResult) -> str:
    """The full-pose tests of the endpoints (chi2_3), beside the paper's x-y verdict.

    Example: ``full pose: 190 of 200 inside their 95 % ellipsoid (binomial p = 0.56)``, the
    p-value of the same one-sided test as the x-y verdict's, over the endpoints whose fix
    knows its heading (the others are counted as not tested).
    """
    runs, tested, inside = len(result.runs), result.pose_tested, result.pose_inside
    if tested == 0:
        return f"full pose: {NOT_TESTED} (no endpoint fix knows its heading)"
    p_value = binomial_sf(tested - inside, tested, 1.0 - result.confidence)
    text = (
        f"full pose: {inside} of {tested} inside their {percent(result.confidence)} ellipsoid"
        f" (binomial p = {p_value:.3g})"
    )
    if tested < runs:
        text += f"; {runs - tested} endpoint(s) without heading {NOT_TESTED}"
    return text


def method_notes(method: CheckMethod, params: RobotParams) -> list[str]:
    """Remarks a report carries about what the method makes of the params."""
    if method is Method.PAPER and params.has_correlation:
        return [
            "the paper method uses the standard uncertainties only; the parameter"
            " correlation in the params file is used by the exact and sigma methods"
        ]
    return []


def _lengths(values: npt.ArrayLike) -> str:
    return ", ".join(length_text(v, 3) for v in np.asarray(values, dtype=float).tolist())


def _span(shares: Sequence[float]) -> str:
    """'76 %' for one share, '76 % to 81 %' for several."""
    low, high = min(shares), max(shares)
    return percent(low) if len(shares) == 1 else f"{percent(low)} to {percent(high)}"


def linearisation_notes(method: CheckMethod, checks: Sequence[Linearisation]) -> list[str]:
    """What a report says when first order and sigma points disagree, or the heading is
    too uncertain for any ellipse (:func:`odocov.propagation.sigma.check_linearisation`).

    Args:
        method: the method the report shows.
        checks: one comparison per run (at its endpoint).

    Returns:
        At most two lines; none when first order is good enough everywhere.
    """
    n = len(checks)
    where = "at the endpoint" if n == 1 else "at the endpoints"
    notes = []
    off = [c for c in checks if c.disagree]
    if off:
        p = percent(off[0].confidence)
        share = _span([c.first_order_coverage for c in off])
        share_pose = _span([c.first_order_coverage_pose for c in off])
        runs = "" if n == 1 else f" on {len(off)} of {n} runs"
        shift = f" (mean shift x, y = {_lengths(off[0].mean_shift[:2])})" if n == 1 else ""
        if method is Method.SIGMA:
            advice = (
                "the sigma points carry the second-order effect of the parameter errors that"
                " first order drops: trust them rather than --method exact"
            )
        elif not isinstance(method, Method):
            advice = "the Monte Carlo test assumes no ellipse and is not affected"
        else:
            advice = (
                "the parameter errors act non-linearly here, so the first-order ellipse is"
                " misplaced or mis-sized: trust --method sigma"
            )
        notes.append(
            f"first order and sigma points disagree{runs}: the first-order {p} ellipse holds"
            f" {share} of the sigma-point distribution {where} (its full-pose ellipsoid"
            f" {share_pose}){shift}; {advice}"
        )
    wide = [c for c in checks if c.heading_too_uncertain]
    if wide:
        worst = max(math.degrees(c.heading_sigma_rad) for c in wide)
        runs = "" if n == 1 else f" on {len(wide)} of {n} runs"
        notes.append(
            f"heading sigma{runs} up to {worst:.3g} deg, beyond"
            f" {math.degrees(HEADING_SIGMA_LIMIT_RAD):.3g} deg {where}: the pose distribution"
            " is bent along an arc, and no ellipse (first order or sigma points) summarises it"
            " well; take its inside rates as rough"
        )
    return notes


#: The axes of ``start.given`` in the replay document, as the summary names them.
_AXIS_NAMES = {"x": "x", "y": "y", "theta": "heading"}


def replay_summary(doc: Mapping[str, Any]) -> str:
    """The summary ``odocov replay`` prints, read from its JSON document.

    Read from the document (see :func:`odocov.report.document.replay_document`) so
    that the numbers printed are the numbers written.
    """
    end = doc["endpoint"]
    x, y, th = end["pose"]
    s = doc["sigma"]
    e = doc["ellipse"]
    start = doc["start"]
    given = start.get("given") or []
    source = start["source"]
    if given and start["source"] == StartSource.FIRST_FIX.value:
        source += f" ({' and '.join(_AXIS_NAMES[a] for a in given)} given)"
    lines = [
        f"log      {doc['log']}",
        f"method   {doc['method']}, {doc['integration']} integration, {doc['steps']} steps,"
        f" start from {source}",
        f"endpoint t = {end['t']:.3f} s   x = {x:.4f} m   y = {y:.4f} m"
        f"   theta = {heading_text(th)}",
        f"sigma    x = {length_text(s['x'])}   y = {length_text(s['y'])}"
        f"   theta = {math.degrees(s['theta']):.4f} deg",
        f"{percent(e['confidence'])} ellipse  semi-axes {length_text(e['semi_major'])}"
        f" x {length_text(e['semi_minor'])},"
        f" major axis at {math.degrees(e['orientation']):.1f} deg from x",
    ]
    if "mean_shift" in end:
        dx, dy, dth = end["mean_shift"]
        lines.append(
            f"mean     sigma points: {length_text(dx, 3)}, {length_text(dy, 3)},"
            f" {math.degrees(dth):.3g} deg from the dead-reckoned pose"
        )
    lines += [f"note     {n}" for n in doc["notes"]]
    return printable("\n".join(lines))


def verify_summary(
    result: VerifyResult, notes: Sequence[str] = (), list_runs: int = LIST_RUNS
) -> str:
    """The summary ``odocov verify`` prints: one line per run (or those outside), the set.

    Args:
        result: the verification.
        notes: remarks printed at the end (e.g. :func:`method_notes`).
        list_runs: list every run and copy up to this many; beyond, only runs outside,
            and at most half as many.
    """
    threshold = chi2_quantile(result.confidence, DOF_XY)
    lines = [
        f"verify   {result.logs} log(s), {result.method.value}"
        f" method, {result.integration.value} integration, {percent(result.confidence)}"
        f" ellipses (d2 limit {threshold:.3f})"
    ]
    small = len(result.runs) + len(result.copies) <= list_runs
    if small:
        listed = list(result.runs)
    else:  # a large set: only the runs outside, and not too many of those
        listed = [r for r in result.runs if not r.inside][: list_runs // 2]
    entries: list[tuple[int, list[str]]] = []
    for run in listed:
        end = run.endpoint
        state = "inside " if end.inside else "OUTSIDE"
        entries.append(
            (
                run.index,
                [
                    f"  {state}  d2 = {format_d2(end.d2):>9}"
                    f"  d2 pose = {format_d2_pose(end.d2_pose):>10}  {run.source}",
                    *(f"           note: {note}" for note in run.notes),
                ],
            )
        )
    if small:
        entries += [
            (c.index, [f"  copy     {c.source}  (same counts and fixes as {c.same_as})"])
            for c in result.copies
        ]
    for _, entry in sorted(entries, key=lambda item: item[0]):
        lines += entry
    if len(listed) < len(result.runs) or (not small and result.copies):
        unlisted_out = sum(not r.inside for r in result.runs) - sum(not r.inside for r in listed)
        unlisted_in = len(result.runs) - len(listed) - unlisted_out
        more = [f"{unlisted_in} runs inside"]
        if unlisted_out:
            more.append(f"{unlisted_out} more outside")
        if not small and result.copies:
            more.append(count_of(len(result.copies), "copy", "copies"))
        listing = " and ".join([", ".join(more[:-1]), more[-1]] if len(more) > 1 else more)
        lines.append(f"  ({listing} not listed; see --json, --markdown or --out)")
    for bad in result.failures:
        lines.append(f"  ERROR    {bad.source} (see stderr)")
    if result.statistics is not None:
        stats_lines = statistics_lines(result.statistics)
        lines.append(f"set      {stats_lines[0]}")
        lines += [f"         {line}" for line in stats_lines[1:]]
        lines.append(f"         {pose_line(result)}")
        if result.same_robot is not None:
            same = same_robot_lines(result.same_robot)
            lines.append(f"same     {same[0]}")
            lines += [f"         {line}" for line in same[1:]]
        lines += [f"fails    {reason}" for reason in result.reasons]
    if result.copies:
        repeat = "repeats" if len(result.copies) == 1 else "repeat"
        lines.append(
            f"copies   {len(result.copies)} of the {result.verified} verified logs {repeat} the"
            f" counts and fixes of another: counted once,"
            f" {count_of(len(result.runs), 'independent run', 'independent runs')}"
        )
    exit_note = " (exit code 2)" if result.failures else ""
    lines.append(f"verdict  {verdict_line(result)}{exit_note}")
    lines += [f"note     {note}" for note in notes]
    return printable("\n".join(lines))


# --- odocov info ---------------------------------------------------------------------


#: Times above this [s] are taken for Unix epoch times and also shown as a UTC date.
EPOCH_LIKE_S = 1e8


def _when(t_s: float) -> str:
    text = f"{t_s:.3f} s"
    if t_s > EPOCH_LIKE_S:
        utc = datetime.datetime.fromtimestamp(t_s, tz=datetime.UTC)
        text += f" ({utc:%Y-%m-%d %H:%M:%S} UTC)"
    return text


def _rate(rate_hz: float | None) -> str:
    if rate_hz is None:
        return "-"
    return f"{rate_hz:.1f} Hz" if rate_hz >= 0.95 else f"{rate_hz:.3g} Hz"


def _bag_info(doc: Mapping[str, Any]) -> str:
    files = doc["files"]
    lines = [
        f"log        {doc['log']}",
        f"storage    {doc['storage']}, {len(files)} file{'s' if len(files) != 1 else ''}",
    ]
    if doc["start"] is None and doc["messages"]:
        n = doc["messages"]
        lines.append(f"time       unknown: {n} message{'s' if n != 1 else ''} without time stamps")
    elif doc["start"] is None:
        lines.append("time       no messages")
    else:
        lines.append(
            f"time       {_when(doc['start'])} to {doc['end']:.3f} s:"
            f" {doc['duration']:.3f} s, {doc['messages']} messages"
        )
    topics = doc["topics"]
    if topics:
        name_w = max(5, *(len(t["name"]) for t in topics))
        type_w = max(4, *(len(t["type"] or "?") for t in topics))
        lines.append(f"{'topic':<{name_w}}  {'type':<{type_w}}  {'count':>8}  {'rate':>10}  role")
        for t in topics:
            lines.append(
                f"{t['name']:<{name_w}}  {(t['type'] or '?'):<{type_w}}  {t['count']:>8}"
                f"  {_rate(t['rate_hz']):>10}  {t['role']}".rstrip()
            )
    enc = doc["encoder"]
    if enc is not None:
        lines.append(f"encoder    {_describe_encoder(enc)}")
        lines.append(f"           flags: {enc['flags']}")
        if enc["kind"] == "jointstate":
            lines.append("           joint angles [rad] become counts with n0 / 2 pi (params)")
    else:
        lines.append(f"encoder    none: {doc['encoder_problem']}")
    ref = doc["reference"]
    if ref is not None:
        lines.append(f"reference  {_describe_reference(ref)}")
        lines.append(f"           flags: {ref['flags']}")
        if ref["type"].endswith("/NavSatFix"):
            lines.append("           latitude/longitude become east/north [m] at the first fix;"
                         " heading unknown")  # fmt: skip
    elif doc["reference_candidates"]:
        listed = ", ".join(c["topic"] for c in doc["reference_candidates"])
        lines.append(f"reference  none chosen, candidates: {listed} (--reference-topic)")
    else:
        lines.append(
            "reference  none (no PoseWithCovarianceStamped, PoseStamped, Odometry or NavSatFix)"
        )
    links = doc.get("tf_links") or []
    if links:
        shown = ", ".join(
            f"{k['parent']} -> {k['child']}" + (" (static)" if k["static"] else "")
            for k in links[:8]
        )
        more = f" and {len(links) - 8} more" if len(links) > 8 else ""
        lines.append(f"tf         {shown}{more}")
        hint = doc.get("tf_suggestion") or "--reference-frame PARENT:CHILD"
        lines.append(f"           flags: {hint} (a TF reference is never chosen without it)")
    lines += [f"note       {n}" for n in doc["notes"]]
    return "\n".join(lines)


def _describe_encoder(enc: Mapping[str, Any]) -> str:
    kind, topics = enc["kind"], enc["topics"]
    short = enc["type"].replace("/msg/", "/")
    if kind == "jointstate":
        return f"{topics[0]} ({short}, joints {enc['left']} / {enc['right']})"
    if kind == "ticks":
        if (enc["left"], enc["right"]) == ("data", "data"):
            return f"{topics[0]} + {topics[1]} ({short} ticks)"
        return f"{topics[0]}.{enc['left']} + {topics[1]}.{enc['right']} ({short} ticks)"
    if kind == "custom":
        return f"{topics[0]} ({short}, fields {enc['left']} / {enc['right']})"
    return f"{topics[0]} ({short}: counts derived from odometry, not raw)"


def _describe_reference(ref: Mapping[str, Any]) -> str:
    if ref.get("frames"):
        parent, child = ref["frames"]
        return f"TF {parent} -> {child} ({', '.join(ref['tf_topics'])}, no covariance)"
    return f"{ref['topic']} ({ref['type'].replace('/msg/', '/')})"


def _csv_info(doc: Mapping[str, Any]) -> str:
    return "\n".join(
        [
            f"log        {doc['log']}",
            "storage    csv (encoders.csv, fixes.csv)",
            f"time       {_when(doc['start'])} to {doc['end']:.3f} s: {doc['duration']:.3f} s",
            f"encoders   {doc['encoder_samples']} samples (encoders.csv)",
            f"reference  {doc['fixes']} fixes, {doc['fixes_with_covariance']} with covariance",
        ]
    )


def info_summary(doc: Mapping[str, Any]) -> str:
    """The summary ``odocov info`` prints, read from its JSON document.

    Args:
        doc: :func:`odocov.io.csvdir.csv_info` of a CSV log, or the ``as_dict()`` of
            :func:`odocov.io.bag.summary.inspect_log` for a ROS log.
    """
    return printable(_csv_info(doc) if doc["storage"] == "csv" else _bag_info(doc))


# --- odocov montecarlo ----------------------------------------------------------------

#: The comparison lines of :func:`montecarlo_summary`: label, comparison key, format.
_MC_ROWS = (
    ("2-norm x-y (paper eq. 7)", "norm2_xy", "signed"),
    ("2-norm 3x3", "norm2", "signed"),
    ("Frobenius x-y", "frobenius_xy", "percent"),
    ("Frobenius 3x3", "frobenius", "percent"),
)


def _signed_percent(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:+.2f} %"


def _plain_percent(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:.2f} %"


def _p_text(p: float | None) -> str:
    """A p-value for people: 0.19, 3.2e-05, < 1e-15."""
    if p is None:
        return "-"
    if p < 1e-15:
        return "< 1e-15"
    return f"{p:.2g}" if p < 0.01 else f"{p:.2f}"


def _normality_line(tests: Mapping[str, Any]) -> list[str]:
    def one(name: str, t: Mapping[str, Any], what: str) -> str:
        verdict = "normal" if t["normal"] else "NOT normal"
        return f"{name} p = {_p_text(t['p_value'])} ({what}): {verdict}"

    xy, pose = tests["xy"], tests["pose"]
    marginals = ", ".join(
        f"{n} {_p_text(tests[n]['p_value'])}" + ("" if tests[n]["normal"] else " (NOT normal)")
        for n in ("x", "y", "theta")
    )
    return [
        one("x-y", xy, f"d2 against chi2 with {xy['dof']} dof, {xy['bins']} classes")
        + "; "
        + one("pose", pose, f"{pose['dof']} dof"),
        f"one at a time: {marginals}",
    ]


def montecarlo_point_lines(point: Mapping[str, Any], methods: Sequence[str]) -> list[str]:
    """The comparison at one point: the runs' mean and sigma, then one column per method."""
    mc = point["mc"]
    x, y, th = mc["mean"]
    cov = np.asarray(mc["cov"], dtype=float)
    sx, sy, sth = np.sqrt(np.maximum(np.diag(cov), 0.0))
    dx, dy, dth = mc["mean_shift"]
    width = 26
    lines = [
        f"MC mean      x = {x:.4f} m   y = {y:.4f} m   theta = {math.degrees(th):.3f} deg"
        f"   (minus nominal: {1e3 * dx:.3g} mm, {1e3 * dy:.3g} mm, {math.degrees(dth):.3g} deg)",
        f"MC sigma     x = {1e3 * sx:.3f} mm   y = {1e3 * sy:.3f} mm"
        f"   theta = {math.degrees(sth):.4f} deg",
    ]
    if mc["no_spread"]:
        return lines + _no_spread_lines(point, methods)
    lines.append(f"{'propagated against MC':<{width}}" + "".join(f"{m:>14}" for m in methods))
    comparison = point["comparison"]
    for label, key, style in _MC_ROWS:
        show = _signed_percent if style == "signed" else _plain_percent
        lines.append(
            f"  {label:<{width - 2}}" + "".join(f"{show(comparison[m][key]):>14}" for m in methods)
        )

    def angle(m: str) -> str:
        value = comparison[m]["axis_angle"]
        return "-" if value is None else f"{math.degrees(value):+.3f} deg"

    def ratios(m: str, key: str) -> str:
        values = comparison[m][key]
        return "/".join("-" if v is None else f"{v:.3f}" for v in values)

    def z(m: str) -> str:
        c = comparison[m]
        value = "-" if c["max_z"] is None else f"{c['max_z']:.3g}"
        return f"{value} {'ok' if c['within_sampling_error'] else 'NO'}"

    limit = next(iter(comparison.values()))["z_limit"]
    lines += [
        f"  {'major axis x-y':<{width - 2}}" + "".join(f"{angle(m):>14}" for m in methods),
        f"  {'eigenvalues x-y, ratio':<{width - 2}}"
        + "".join(f"{ratios(m, 'eigenvalue_ratio'):>14}" for m in methods),
        f"  {'sigma x/y/theta, ratio':<{width - 2}}"
        + "".join(f"{ratios(m, 'sigma_ratio'):>21}" for m in methods),
        f"  {f'max |z| (limit {limit:.2f})':<{width - 2}}"
        + "".join(f"{z(m):>14}" for m in methods),
    ]
    norm = _normality_line(mc["normality"])
    lines += [f"normality    {norm[0]}", f"             {norm[1]}"]
    return lines


def _no_spread_lines(point: Mapping[str, Any], methods: Sequence[str]) -> list[str]:
    """A point where every run ends at one pose: the propagated sigmas instead of ratios."""

    def sigmas(cov: Any) -> str:
        c = np.asarray(cov, dtype=float)
        sx, sy, sth = np.sqrt(np.maximum(np.diag(c), 0.0))
        return f"x {sx:.3g} m, y {sy:.3g} m, theta {sth:.3g} rad"

    lines = [
        f"no spread    every run ends at one pose (x-y spread {point['mc']['spread']:.3g} m,"
        f" below 1e-9 of the {point['travelled']:.3g} m travelled): relative measures mean"
        " nothing here; the propagated sigmas:"
    ]
    lines += [f"  {m:<11}{sigmas(point['propagated'][m]['cov'])}" for m in methods]
    return lines


def _envelope_lines(envelope: Mapping[str, Any]) -> list[str]:
    k = envelope["k"]
    lines = [
        f"envelope     path with one parameter at +-{k:g} sigma against the {k:g} sigma ellipses"
        " of the nominal path (sqrt(d2)/k, 1 on the envelope; median, min-max over"
        f" {envelope['points']} points)"
    ]
    names = {"right_wheel_radius": "RR", "left_wheel_radius": "RL", "wheelbase": "b"}
    for method, per in envelope["methods"].items():
        cells = []
        for key, short in names.items():
            for sign, mark in (("plus", "+"), ("minus", "-")):
                v = per[key][sign]
                if v["median"] is None:
                    cells.append(f"{short}{mark} -")
                else:
                    cells.append(f"{short}{mark} {v['median']:.3f} ({v['min']:.3f}-{v['max']:.3f})")
        lines.append(f"  {method:<8} " + "  ".join(cells))
    return lines


def montecarlo_summary(doc: Mapping[str, Any]) -> str:
    """The summary ``odocov montecarlo`` prints, read from its JSON document
    (:func:`odocov.report.document.montecarlo_document`)."""
    methods = list(doc["comparison"])
    seed = f" (seed {doc['seed']})" if "seed" in doc else ""
    drawn = "parameters, start pose and model noise" if doc["model_noise"] else "parameters"
    lines = [
        f"log          {doc['log']}",
        f"monte carlo  {doc['samples']} runs{seed}, {drawn} drawn ({', '.join(doc['effects'])}),"
        f" {doc['integration']} integration like every propagation below, {doc['steps']} steps,"
        f" start from {doc['start']['source']}",
        f"endpoint     t = {doc['t']:.3f} s",
    ]
    lines += montecarlo_point_lines(doc, methods)
    for point in doc["at"]:
        lines.append(f"at           t = {point['t']:.3f} s")
        lines += montecarlo_point_lines(point, methods)
    if "envelope" in doc:
        lines += _envelope_lines(doc["envelope"])
    lines += [f"note         {n}" for n in doc.get("notes", [])]
    return printable("\n".join(lines))


def montecarlo_notes(
    effects: Sequence[str], model_noise: bool, declared: bool = False
) -> list[str]:
    """What a Monte Carlo report says about what it compares."""
    notes = []
    if not model_noise:
        notes.append(
            "the runs draw the parameters only, as the paper's Monte Carlo: the model"
            " uncertainty (C_xi) and the start covariance are left out of the runs and of the"
            " propagations (--model-noise draws them)"
        )
    if declared:
        notes.append(
            f"effects {', '.join(effects)}: the propagations take the effects' covariance as a"
            " correlated C_p (the paper method only its standard uncertainties); the declared"
            " C_p alone is under 'declared' in the JSON (the paper's propagation-only ellipse)"
        )
    return notes


def effects_notes(effects: Sequence[EffectName]) -> list[str]:
    """What a replay or verify report says about ``--effects`` beyond the declared C_p."""
    if tuple(effects) == DEFAULT_EFFECTS:
        return []
    return [
        f"effects {', '.join(e.value for e in effects)}: C_p is the sum of their covariances"
        " (a uniform thermal or load change moves the parameters together: rank one,"
        " variation^2 / 3), correlated; the paper method uses its standard uncertainties only"
    ]


def sampling_notes(samples: int, seed: int) -> list[str]:
    """What a ``verify --method montecarlo`` report says about its d2."""
    return [
        f"montecarlo: {samples} runs per log (seed {seed}) draw the parameters, the start pose"
        " and the model noise; each fix is tested by the share p of runs farther from their"
        " mean than the fix (no ellipse assumed), and d2 is the chi-square d2 of that p"
        " (-2 ln p for x-y): inside at 95 % means p >= 0.05"
    ]
