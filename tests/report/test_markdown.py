"""Markdown summary of verify: the statistics table, the runs outside, every run folded."""

from __future__ import annotations

import dataclasses
import os
import re

from odocov.report.markdown import markdown_summary
from odocov.verify import VerifyResult


def table_rows(text: str, header_start: str) -> list[list[str]]:
    """Cells of the table whose header line starts with ``header_start``."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(header_start))
    rows = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
        rows.append([c.strip() for c in cells])
    return rows


def test_markdown_passing(passing_result: VerifyResult) -> None:
    text = markdown_summary(passing_result, {"params": "robot.toml"})
    assert text.startswith("## odocov verify: ")
    assert "PASS" in text.splitlines()[0]
    assert "`robot.toml`" in text
    stats_rows = dict(table_rows(text, "| | |"))
    assert stats_rows["runs"] == "40"
    assert stats_rows["verdict"] == "**pass**"
    assert "ANEES" in " ".join(stats_rows)
    runs = table_rows(text, "| # | log |")  # first such table: the runs outside
    outside = [r for r in passing_result.runs if not r.inside]
    assert len(runs) == len(outside)
    assert all(row[3] == "outside (allowed)" for row in runs)
    # Every run in the folded table, in input order; the pipe in the bad log's name escaped.
    assert "<details>" in text and "</details>" in text
    assert "could not be verified" in text
    assert r"logs/broken\|run" in text
    folded = text.split("<summary>All runs (40)</summary>")[1]
    all_rows = table_rows(folded, "| # | log |")
    assert [int(r[0]) for r in all_rows] == list(range(1, 41))
    assert all(len(r) == 8 for r in all_rows)


def test_markdown_failing(failing_result: VerifyResult) -> None:
    text = markdown_summary(failing_result)
    assert "FAIL" in text.splitlines()[0]
    assert "**Why it fails**" in text
    assert "**outside**" in text
    assert "overconfident" in text


def test_a_log_path_that_is_not_utf8_is_rendered(single_result: VerifyResult) -> None:
    name = os.fsdecode(b"logs/run_\xff")  # a byte that is not UTF-8, as Python keeps it
    run = dataclasses.replace(single_result.runs[0], source=name)
    result = dataclasses.replace(single_result, runs=(run,))
    text = markdown_summary(result)
    text.encode("utf-8")  # raised UnicodeEncodeError before
    assert "logs/run_\ufffd" in text


def test_markdown_of_fixes_without_heading_and_copies(mixed_result: VerifyResult) -> None:
    text = markdown_summary(mixed_result)
    head = text.splitlines()[0]
    assert head.startswith("## odocov verify: ❌ ")  # exit code 2: a log was not verified
    assert head.endswith("over the 7 verified logs; 1 not verified")
    stats_rows = dict(table_rows(text, "| | |"))
    assert stats_rows["runs"] == "6 (1 copy counted once)"
    (pose,) = [v for k, v in stats_rows.items() if k.startswith("full pose")]
    assert pose.startswith(f"{mixed_result.pose_inside} of 3 inside")
    assert pose.endswith("3 endpoint(s) without heading not tested")
    copies = text.split("### Logs counted once")[1]
    assert table_rows(copies, "| # | log | same as |") == [
        ["7", "`copies/run_001.mcap`", "`logs/run_001`"]
    ]
    folded = text.split("<summary>All runs (6)</summary>")[1]
    rows = table_rows(folded, "| # | log |")
    assert [r[4] for r in rows[:3]] == ["not tested"] * 3
    assert all(r[4] != "not tested" for r in rows[3:])
    assert "nan" not in text
    assert re.search(r"\d mm x \d", text)  # lengths carry their unit


def test_markdown_no_verdict(single_result: VerifyResult) -> None:
    nothing = dataclasses.replace(single_result, runs=(), statistics=None)
    assert markdown_summary(nothing).splitlines()[0] == "## odocov verify: ❌ no verdict: no logs"


def test_a_failed_full_pose_test_is_marked(failing_result: VerifyResult) -> None:
    text = markdown_summary(failing_result)
    by_source = {r.source: r for r in failing_result.runs}
    rows = [line for line in text.splitlines() if "`logs/run_" in line]
    assert {row.split(" | ")[1].strip("`") for row in rows} == set(by_source)
    for row in rows:
        run = by_source[row.split(" | ")[1].strip("`")]
        pose_cell = row.split(" | ")[4]
        assert pose_cell.endswith("**outside**") == (run.endpoint.inside_pose is False), row
    assert any(r.endpoint.inside_pose is False for r in failing_result.runs)
