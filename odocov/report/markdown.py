"""Markdown summary of ``odocov verify``, fit for a CI job summary (GitHub-flavoured).

A heading with the verdict (and, when some logs could not be verified, what it is
over), a table of the set statistics, then the runs that need a look (outside their
ellipse, or unreadable), the logs counted once as copies of another and, folded in a
``<details>`` block, every run in input order. Lengths in millimetres below 1 m and in
metres above; a full-pose d² that was not made (the fix has no heading) is ``not tested``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from odocov.report.text import (
    RunState,
    count_of,
    fixes_inside,
    format_d2,
    format_d2_pose,
    length_text,
    percent,
    pose_line,
    printable,
    run_state,
    statistics_lines,
    verdict_line,
)
from odocov.verify import Consistency, RunCheck, Verdict, VerifyResult

__all__ = ["markdown_summary"]

#: Runs listed in the folded table at most; beyond, the JSON holds them all.
MAX_ROWS = 2000


def _cell(text: str) -> str:
    """Text safe inside a table cell: pipes escaped, line breaks removed."""
    return text.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _code(text: str) -> str:
    quoted = _cell(text).replace("`", "'")
    return f"`{quoted}`"


#: Wording of each run state.
_STATES = {
    RunState.INSIDE: "inside",
    RunState.OUTSIDE: "**outside**",
    RunState.ALLOWED: "outside (allowed)",
}


def _pose_cell(d2_pose: float | None, inside_pose: bool | None) -> str:
    """The full-pose d2, marked **outside** where the full-pose test failed."""
    text = format_d2_pose(d2_pose)
    return f"{text} **outside**" if inside_pose is False else text


def _run_row(run: RunCheck, result: VerifyResult) -> str:
    end = run.endpoint
    e = end.ellipse
    state = _STATES[run_state(run, result)]
    return (
        f"| {run.index + 1} | {_code(run.source)} | {format_d2(end.d2)} | {state}"
        f" | {_pose_cell(end.d2_pose, end.inside_pose)} | {length_text(e.semi_major_m, 3)} x"
        f" {length_text(e.semi_minor_m, 3)} at {math.degrees(e.orientation_rad):.0f}°"
        f" | {length_text(end.innovation[0], 3)}, {length_text(end.innovation[1], 3)}"
        f" | {fixes_inside(run)}/{len(run.fixes)} |"
    )


_RUN_HEADER = (
    "| # | log | d² | endpoint | d² pose | ellipse | e x, y | fixes inside |\n"
    "|---:|---|---:|---|---:|---|---|---:|"
)


def markdown_summary(
    result: VerifyResult,
    settings: Mapping[str, str] | None = None,
    title: str = "odocov verify",
) -> str:
    """The Markdown text.

    Args:
        result: the verification.
        settings: shown as a line under the heading (e.g. params file, method).
        title: the heading's text before the verdict.
    """
    s = result.statistics
    verdict = result.verdict
    mark = "✅" if verdict is Verdict.PASS and not result.failures else "❌"
    out = [f"## {title}: {mark} {_cell(verdict_line(result))}", ""]
    info = {"method": result.method.value, "confidence": percent(result.confidence)}
    info.update(settings or {})
    out += [" · ".join(f"{k}: {_code(v)}" for k, v in info.items()), ""]
    if result.failures:
        out += [
            f"**{len(result.failures)} log(s) could not be verified** (exit code 2); see below.",
            "",
        ]
    if s is not None:
        lo, hi = s.inside_rate_interval
        a_lo, a_hi = s.anees_bounds
        anees = "inf" if not math.isfinite(s.anees) else f"{s.anees:.3g}"
        rows = [
            ("verdict", f"**{verdict.value}**"),
            (
                "runs",
                str(s.runs)
                + (
                    f" ({count_of(len(result.copies), 'copy', 'copies')} counted once)"
                    if result.copies
                    else ""
                ),
            ),
            (
                f"endpoints inside {percent(s.confidence)} ellipse",
                f"{s.inside} ({percent(s.inside_rate)};"
                f" {percent(1 - s.alpha)} interval {percent(lo)} – {percent(hi)})",
            ),
            (
                f"binomial test: at most {percent(1 - s.confidence)} outside",
                f"p = {s.p_value:.3g} (α = {s.alpha:g}): "
                + ("rejected" if s.p_value < s.alpha else "not rejected")
                + (" — single run: passes iff inside" if s.runs == 1 else ""),
            ),
            (
                "ANEES (x–y, expected 2)",
                f"{anees} in [{a_lo:.3g}, {a_hi:.3g}]: **{s.consistency.value}**",
            ),
            (
                f"full pose (χ²₃, {percent(s.confidence)})",
                _cell(pose_line(result).split(": ", 1)[1]),
            ),
        ]
        if s.strict:
            rows.append(("strict", "any endpoint outside fails"))
        out += ["| | |", "|---|---|"]
        out += [f"| {_cell(k)} | {v} |" for k, v in rows]
        out.append("")
        if s.reasons:
            out += ["**Why it fails**", ""] + [f"- {_cell(r)}" for r in s.reasons] + [""]
        elif s.consistency is not Consistency.CONSISTENT:
            out += [f"Note: {statistics_lines(s)[-1]}.", ""]

    outside = [r for r in result.runs if not r.inside]
    if outside:
        out += [f"### Endpoints outside their ellipse ({len(outside)})", "", _RUN_HEADER]
        out += [_run_row(r, result) for r in outside[:MAX_ROWS]]
        out.append("")
    if result.copies:
        out += [
            f"### Logs counted once ({len(result.copies)}: the same counts and fixes as another)",
            "",
            "| # | log | same as |",
            "|---:|---|---|",
        ]
        out += [
            f"| {c.index + 1} | {_code(c.source)} | {_code(c.same_as)} |"
            for c in result.copies[:MAX_ROWS]
        ]
        out.append("")
    if result.failures:
        out += ["### Logs that could not be verified", "", "| # | log | error |", "|---:|---|---|"]
        out += [
            f"| {f.index + 1} | {_code(f.source)} | {_cell(f.message)} |" for f in result.failures
        ]
        out.append("")
    if result.runs:
        out += [
            "<details>",
            f"<summary>All runs ({len(result.runs)})</summary>",
            "",
            _RUN_HEADER,
        ]
        out += [_run_row(r, result) for r in result.runs[:MAX_ROWS]]
        if len(result.runs) > MAX_ROWS:
            out.append(
                f"| … | {len(result.runs) - MAX_ROWS} more runs in the JSON report | | | | | | |"
            )
        out += ["", "</details>", ""]
    return printable("\n".join(out))
