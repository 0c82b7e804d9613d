"""Self-contained HTML report of ``odocov verify``: one file, figures embedded as PNG data.

No scripts, no external style sheets, fonts or images: the file can be attached
to a CI run, mailed or archived and still shows everything.
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Callable, Mapping, Sequence

from odocov.report.text import (
    RunState,
    endpoint_message,
    fixes_inside,
    format_d2,
    format_d2_pose,
    length_text,
    percent,
    pose_line,
    printable,
    run_state,
    same_robot_lines,
    statistics_lines,
    verdict_line,
)
from odocov.verify import RunCheck, Verdict, VerifyResult

__all__ = ["FIGURE_TITLES", "draw_figures", "figure_section", "html_report", "report_files"]

#: Captions of the figures, by the names the CLI gives them.
FIGURE_TITLES = {
    "path": "Odometric path with confidence ellipses along it (the paper's Fig. 12)",
    "endpoints": "Endpoint innovations of all runs against their ellipses (paper Figs. 11, 13)",
    "d2": "Endpoint d² of all runs against the χ² distribution with 2 degrees of freedom",
}

_STYLE = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 75em; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; margin-top: 1.6em; border-bottom: 1px solid #ddd; }
.verdict { display: inline-block; padding: 0.1em 0.6em; border-radius: 0.3em; color: #fff; }
.pass { background: #2e7d32; } .fail { background: #c62828; } .error { background: #6d4c41; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
tr.outside td { background: #fdecea; } tr.allowed td { background: #fff8e1; }
td.pose-outside { background: #fdecea; color: #b71c1c; font-weight: bold; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 0.9em; color: #555; }
code { font-size: 0.92em; }
.settings { color: #555; }
"""


def _e(text: object) -> str:
    return html.escape(str(text), quote=True)


#: Row class and wording of each run state.
_STATES = {
    RunState.INSIDE: ("", "inside"),
    RunState.OUTSIDE: (' class="outside"', "outside"),
    RunState.ALLOWED: (' class="allowed"', "outside (allowed by the set)"),
}


def figure_section(
    figures: Mapping[str, bytes] | None, missing: Sequence[str], titles: Mapping[str, str]
) -> list[str]:
    """The "Figures" section of a page: each PNG embedded with its caption (``titles`` by
    file stem), and a line for each figure that could not be drawn; empty without either."""
    if not figures and not missing:
        return []
    parts = ["<h2>Figures</h2>"]
    parts += [f"<p><strong>Missing:</strong> {_e(line)}</p>" for line in missing]
    for name, png in (figures or {}).items():
        data = base64.b64encode(png).decode("ascii")
        caption = titles.get(name, name)
        parts.append(
            f'<figure><img alt="{_e(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{_e(caption)}</figcaption></figure>"
        )
    return parts


def draw_figures(
    drawers: Mapping[str, Callable[[], bytes]], *, debug: bool = False
) -> tuple[dict[str, bytes], list[str]]:
    """Draw each figure (PNG bytes, by file stem); one that cannot be drawn is left out
    with a line saying why, rather than costing the report (``debug`` raises instead).

    Returns:
        The figures drawn, in the order given, and one line for each that was not.
    """
    figures: dict[str, bytes] = {}
    problems: list[str] = []
    for name, draw in drawers.items():
        try:
            figures[name] = draw()
        except Exception as err:  # a figure must not cost the report
            if debug:
                raise
            text = " ".join(str(err).split())
            problems.append(
                f"{name}.png: the figure could not be drawn ({type(err).__name__}: {text});"
                " rerun with --debug for the traceback and please report it"
            )
    return figures, problems


def _pose_cell(d2_pose: float | None, inside_pose: bool | None) -> str:
    """The full-pose d2 with its outcome; a failed full-pose test is marked like a failed run."""
    text = _e(format_d2_pose(d2_pose))
    if inside_pose is False:
        return f'<td class="num pose-outside">{text} outside</td>'
    return f'<td class="num">{text}</td>'


def _run_row(run: RunCheck, result: VerifyResult) -> str:
    end = run.endpoint
    e = end.ellipse
    css, state = _STATES[run_state(run, result)]
    heading = f"{math.degrees(end.innovation[2]):.3g}" if end.pose_tested else "not known"
    cells = [
        f'<td class="num">{run.index + 1}</td>',
        f"<td><code>{_e(run.source)}</code></td>",
        f'<td class="num">{_e(format_d2(end.d2))}</td>',
        f"<td>{state}</td>",
        _pose_cell(end.d2_pose, end.inside_pose),
        f'<td class="num">{length_text(e.semi_major_m, 3)} × {length_text(e.semi_minor_m, 3)}'
        f" at {math.degrees(e.orientation_rad):.0f}°</td>",
        f'<td class="num">{length_text(end.innovation[0], 3)},'
        f" {length_text(end.innovation[1], 3)}</td>",
        f'<td class="num">{heading}</td>',
        f'<td class="num">{fixes_inside(run)} / {len(run.fixes)}</td>',
        f"<td>{_e('; '.join(run.notes))}</td>",
    ]
    return f'<tr{css} title="{_e(endpoint_message(run))}">{"".join(cells)}</tr>'


def _log_table(title: str, about: str, rows: Sequence[tuple[int, str, str]]) -> list[str]:
    """A section listing logs: (input index, source, a cell of HTML about it) per row."""
    return [
        f"<h2>{_e(title)}</h2><table>",
        f"<tr><th>#</th><th>log</th><th>{_e(about)}</th></tr>",
        *(
            f'<tr><td class="num">{i + 1}</td><td><code>{_e(source)}</code></td>'
            f"<td>{cell}</td></tr>"
            for i, source, cell in rows
        ),
        "</table>",
    ]


def html_report(
    result: VerifyResult,
    figures: Mapping[str, bytes] | None = None,
    settings: Mapping[str, str] | None = None,
    title: str = "odocov verify",
    missing: Sequence[str] = (),
) -> str:
    """The HTML document.

    Args:
        result: the verification.
        figures: PNG bytes by name (``path``, ``endpoints``, ``d2``; others are shown
            under their own name), embedded as data URIs in this order.
        settings: shown under the heading (e.g. params file, odocov version).
        title: the page title.
        missing: one line for each figure that could not be drawn.
    """
    s = result.statistics
    verdict = result.verdict
    badge = {Verdict.PASS: "pass", Verdict.FAIL: "fail", Verdict.NONE: "error"}[verdict]
    word = "NO VERDICT" if verdict is Verdict.NONE else verdict.value.upper()
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{_e(title)}: {_e(verdict_line(result))}</title>",
        f"<style>{_STYLE}</style></head><body>",
        f'<h1>{_e(title)} <span class="verdict {badge}">{word}</span>'
        + (
            f' <span class="verdict error">{len(result.failures)} unreadable</span>'
            if result.failures
            else ""
        )
        + "</h1>",
        f"<p><strong>{_e(verdict_line(result))}</strong></p>" if result.failures else "",
    ]
    info = {"method": result.method.value, "confidence": percent(result.confidence)}
    info.update(settings or {})
    parts.append(
        '<p class="settings">'
        + " · ".join(f"{_e(k)}: <code>{_e(v)}</code>" for k, v in info.items())
        + "</p>"
    )

    if s is not None:
        parts.append("<h2>Statistics</h2>")
        rows = [
            ("runs", str(s.runs)),
            (f"endpoints inside their {percent(s.confidence)} ellipse", f"{s.inside}"),
            ("outside", f"{s.outside}"),
            ("full pose (χ²₃)", pose_line(result).split(": ", 1)[1]),
        ]
        if result.copies:
            rows.append(("copies counted once", str(len(result.copies))))
        parts.append("<table>")
        parts += [f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in rows]
        lines = statistics_lines(s)
        if result.same_robot is not None:
            lines += same_robot_lines(result.same_robot)
        parts += [f'<tr><td colspan="2">{_e(line)}</td></tr>' for line in lines]
        parts.append("</table>")
        if result.reasons:
            parts.append("<p><strong>Why it fails:</strong></p><ul>")
            parts += [f"<li>{_e(r)}</li>" for r in result.reasons]
            parts.append("</ul>")
        parts.append(
            "<p>A run is inside when its endpoint innovation e = fix − odometry satisfies"
            f" d² = eᵀ (C_odo + C_fix)⁻¹ e ≤ χ²₂({s.confidence:g}) = {s.threshold:.3f}"
            " in x–y (the paper's test). The set fails when a one-sided binomial test rejects"
            f" “at most {percent(1 - s.confidence)} outside” at α = {s.alpha:g}. ANEES is the"
            " mean endpoint d²; below its lower bound the declared uncertainty is too large"
            " (conservative), above its upper bound too small (overconfident).</p>"
        )
        if result.same_robot is not None:
            parts.append(
                "<p>The runs are tested as one vehicle's (<code>--same-robot</code>): they share"
                " one parameter error ε, so their innovations are correlated,"
                " Cov(e<sub>i</sub>, e<sub>j</sub>) = A<sub>i</sub> C<sub>p</sub>"
                " A<sub>j</sub>ᵀ. The stacked statistic eᵀ Σ⁻¹ e of all endpoint innovations"
                " is χ² with 2 degrees of freedom per run when the declared uncertainty is"
                " right, and its one-sided test at α is the verdict; the binomial test and"
                " ANEES above assume independent runs (a fleet).</p>"
            )

    parts += figure_section(figures, missing, FIGURE_TITLES)

    if result.failures:
        parts += _log_table(
            "Logs that could not be verified",
            "error",
            [(f.index, f.source, _e(f.message)) for f in result.failures],
        )
    if result.copies:
        parts += _log_table(
            "Logs counted once (the same counts and fixes as another)",
            "same as",
            [(c.index, c.source, f"<code>{_e(c.same_as)}</code>") for c in result.copies],
        )

    if result.runs:
        parts.append(f"<h2>Runs ({len(result.runs)})</h2><table>")
        parts.append(
            "<tr><th>#</th><th>log</th><th>d² (x–y)</th><th>endpoint</th><th>d² (pose)</th>"
            f"<th>{percent(result.confidence)} ellipse of C_odo + C_fix</th>"
            "<th>e x, y</th><th>e θ [°]</th><th>fixes inside</th><th>notes</th></tr>"
        )
        parts += [_run_row(r, result) for r in result.runs]
        parts.append("</table>")
    parts.append("</body></html>")
    return printable("\n".join(parts) + "\n")


def report_files(
    result: VerifyResult, settings: Mapping[str, str] | None = None, *, alpha: float = 0.05
) -> tuple[dict[str, bytes | str], list[str]]:
    """The figures and the HTML page of a report directory, by file name, in writing order.

    ``path.png``, ``endpoints.png`` and ``d2.png`` (none when no run could be checked)
    and ``report.html``, which embeds them. A figure that cannot be drawn is left out
    (the page says so) rather than costing the report.

    Args:
        result: the verification.
        settings: shown under the page's heading.
        alpha: 1 - the confidence of the d2 figure's DKW band.

    Returns:
        The files, and one line for each figure that could not be drawn.
    """
    figures: dict[str, bytes] = {}
    problems: list[str] = []
    if result.runs:
        from odocov.report import plots  # matplotlib only when a figure is wanted

        drawers: dict[str, Callable[[], bytes]] = {
            "path": lambda: plots.path_png(result.runs),
            "endpoints": lambda: plots.endpoints_png(result.runs),
            "d2": lambda: plots.d2_png(result.runs, alpha=alpha),
        }
        figures, problems = draw_figures(drawers)
    files: dict[str, bytes | str] = {f"{name}.png": png for name, png in figures.items()}
    files["report.html"] = html_report(result, figures, settings, missing=problems)
    return files, problems
