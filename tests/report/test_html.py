"""HTML report of verify: self-contained, escaped, figures embedded."""

from __future__ import annotations

import base64
import dataclasses
import os
from html.parser import HTMLParser

import pytest

from odocov.report.html import html_report, report_files
from odocov.verify import VerifyResult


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
    runs = list(failing_result.runs)
    runs[0] = dataclasses.replace(runs[0], source="<script>alert(1)</script>")
    page = html_report(dataclasses.replace(failing_result, runs=tuple(runs)))
    assert "<script>" not in page
    assert "&lt;script&gt;" in page
    assert "FAIL" in page


def test_report_files(single_result: VerifyResult) -> None:
    files, problems = report_files(single_result, {"params": "robot.toml"})
    assert problems == []
    assert list(files) == ["path.png", "endpoints.png", "d2.png", "report.html"]
    for name in ("path.png", "endpoints.png", "d2.png"):
        data = files[name]
        assert isinstance(data, bytes) and data.startswith(b"\x89PNG\r\n\x1a\n")
    page = files["report.html"]
    assert isinstance(page, str) and page.count("data:image/png;base64,") == 3
    assert "robot.toml" in page


def test_report_files_without_runs(single_result: VerifyResult) -> None:
    nothing = dataclasses.replace(single_result, runs=(), statistics=None)
    files, problems = report_files(nothing)
    assert problems == []
    assert list(files) == ["report.html"]
    page = str(files["report.html"])
    assert "NO VERDICT" in page and "FAIL" not in page and "PASS" not in page


def test_a_figure_that_cannot_be_drawn_costs_only_itself(
    single_result: VerifyResult, monkeypatch: pytest.MonkeyPatch
) -> None:
    from odocov.report import plots

    def broken(*args: object, **kwargs: object) -> bytes:
        raise ValueError("Axis limits cannot be NaN or Inf")

    monkeypatch.setattr(plots, "endpoints_png", broken)
    files, problems = report_files(single_result)
    assert list(files) == ["path.png", "d2.png", "report.html"]
    assert problems == [
        "endpoints.png: the figure could not be drawn (ValueError: Axis limits cannot be NaN or"
        " Inf); rerun with --debug for the traceback and please report it"
    ]
    page = str(files["report.html"])
    assert page.count("data:image/png;base64,") == 2
    assert "Missing:</strong> endpoints.png: the figure could not be drawn" in page


def test_a_log_path_that_is_not_utf8_is_rendered(single_result: VerifyResult) -> None:
    name = os.fsdecode(b"logs/run_\xff")  # a byte that is not UTF-8, as Python keeps it
    run = dataclasses.replace(single_result.runs[0], source=name)
    result = dataclasses.replace(single_result, runs=(run,))
    text = html_report(result)
    text.encode("utf-8")  # raised UnicodeEncodeError before
    assert "logs/run_\ufffd" in text


def test_html_of_fixes_without_heading_and_copies(mixed_result: VerifyResult) -> None:
    files, problems = report_files(mixed_result)
    assert problems == []
    page = str(files["report.html"])
    text = page.split("<h2>Runs (6)</h2>")[1]
    assert text.count(">not tested</td>") == 3 and text.count(">not known</td>") == 3
    assert "over the 7 verified logs; 1 not verified" in page
    assert "Logs counted once" in page and "copies/run_001.mcap" in page
    visible = page.split("<h2>Figures</h2>")[0] + text
    assert "nan" not in visible
    assert "without heading not tested" in page


def test_html_no_verdict_says_so(single_result: VerifyResult) -> None:
    nothing = dataclasses.replace(single_result, runs=(), statistics=None)
    page = html_report(nothing)
    assert '<span class="verdict error">NO VERDICT</span>' in page
    assert "<title>odocov verify: no verdict: no logs</title>" in page


def test_a_failed_full_pose_test_is_marked(failing_result: VerifyResult) -> None:
    """A run outside in the full pose is marked so, whatever its x-y outcome."""
    page = html_report(failing_result)
    rows = [r for r in page.split("<tr") if "logs/run_" in r]
    assert len(rows) == len(failing_result.runs)
    for run, row in zip(failing_result.runs, rows, strict=True):
        assert ("pose-outside" in row) == (run.endpoint.inside_pose is False), row
    assert any(r.endpoint.inside_pose is False for r in failing_result.runs)
    assert any(r.endpoint.inside_pose for r in failing_result.runs)
