"""Markdown summary, HTML report and JSON document of verify."""

from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser

from odocov.report.document import verify_document
from odocov.report.html import html_report
from odocov.report.markdown import markdown_summary
from odocov.verify import VerifyResult

# --- markdown --------------------------------------------------------------------------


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


# --- HTML ------------------------------------------------------------------------------


class Collector(HTMLParser):
    """Collects tags and image sources; fails on external resources."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.images: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        values = dict(attrs)
        if tag == "img":
            self.images.append(values.get("src") or "")
        for key in ("href", "src"):
            value = values.get(key) or ""
            assert not value.startswith(("http:", "https:", "//")), value
        assert tag not in ("script", "link", "iframe")

    def handle_data(self, data: str) -> None:
        self.text.append(data)


PNG = b"\x89PNG\r\n\x1a\n" + b"0" * 64


def test_html_is_self_contained(passing_result: VerifyResult) -> None:
    page = html_report(
        passing_result, {"path": PNG, "endpoints": PNG, "d2": PNG}, {"params": "robot.toml"}
    )
    parser = Collector()
    parser.feed(page)
    assert parser.tags.count("tr") >= 40
    assert len(parser.images) == 3
    for src in parser.images:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) == PNG
    text = " ".join(parser.text)
    assert "PASS" in text
    assert "logs/broken|run" in text  # escaped properly, shown as text
    assert "could not be verified" in text


def test_html_escapes_names(failing_result: VerifyResult) -> None:
    import dataclasses

    runs = list(failing_result.runs)
    runs[0] = dataclasses.replace(runs[0], source="<script>alert(1)</script>")
    page = html_report(dataclasses.replace(failing_result, runs=tuple(runs)))
    assert "<script>" not in page
    assert "&lt;script&gt;" in page
    assert "FAIL" in page


# --- JSON ------------------------------------------------------------------------------


def test_document_has_the_fixed_keys(passing_result: VerifyResult) -> None:
    doc = verify_document(passing_result, {"params": "robot.toml"})
    json.dumps(doc, allow_nan=False)  # plain JSON
    assert doc["confidence"] == 0.95
    assert doc["verdict"] == "pass"
    assert doc["inside_rate"] == passing_result.statistics.inside_rate
    assert [entry["log"] for entry in doc["logs"]] == [r.source for r in passing_result.runs]
    for entry, run in zip(doc["logs"], passing_result.runs, strict=True):
        end = entry["endpoint"]
        assert set(end) >= {"odometry", "reference", "cov", "d2", "inside"}
        assert len(end["odometry"]) == 3 and len(end["reference"]) == 3
        assert len(end["cov"]) == 3 and all(len(row) == 3 for row in end["cov"])
        assert end["d2"] == run.d2
        assert end["inside"] == run.inside
        assert end["cov"] == run.endpoint.cov_odo.tolist()
        assert entry["fixes"]["count"] == len(run.fixes)
    assert doc["errors"] == [
        {
            "log": "logs/broken|run",
            "index": 40,
            "error": "logs/broken|run: encoders.csv: line 3 bad",
        }
    ]
    assert doc["anees"]["dof"] == 2
    assert doc["binomial"]["p_value"] == passing_result.statistics.p_value
    assert doc["params"] == "robot.toml"


def test_document_writes_infinity_as_null(single_result: VerifyResult) -> None:
    import dataclasses

    import numpy as np

    run = single_result.runs[0]
    fixes = dataclasses.replace(run.fixes, d2=np.array([np.inf]))
    result = dataclasses.replace(single_result, runs=(dataclasses.replace(run, fixes=fixes),))
    doc = verify_document(result)
    json.dumps(doc, allow_nan=False)
    assert doc["logs"][0]["endpoint"]["d2"] is None
    assert doc["logs"][0]["endpoint"]["inside"] is False
