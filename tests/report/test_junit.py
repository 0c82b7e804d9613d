"""JUnit XML: parsed back, counted, and checked against the verdict it must agree with."""

from __future__ import annotations

import dataclasses
import os
import xml.etree.ElementTree as ET

from odocov.report.junit import junit_xml
from odocov.verify import Verdict, VerifyResult


def child(element: ET.Element, tag: str) -> ET.Element:
    """The first ``tag`` child, which must be there."""
    found = element.find(tag)
    assert found is not None, f"no <{tag}> in <{element.tag}>"
    return found


def properties(element: ET.Element) -> dict[str, str]:
    """The ``<properties>`` of a suite or a test case, by name."""
    return {p.get("name", ""): p.get("value", "") for p in child(element, "properties")}


def parse(result: VerifyResult) -> ET.Element:
    text = junit_xml(result, {"params": "robot.toml"})
    assert text.startswith("<?xml")
    root = ET.fromstring(text)
    assert root.tag == "testsuites"
    suites = root.findall("testsuite")
    assert len(suites) == 1
    return suites[0]


def check_counts(suite: ET.Element) -> None:
    cases = suite.findall("testcase")
    assert int(suite.get("tests", "-1")) == len(cases)
    assert int(suite.get("failures", "-1")) == sum(c.find("failure") is not None for c in cases)
    assert int(suite.get("errors", "-1")) == sum(c.find("error") is not None for c in cases)
    for case in cases:
        assert case.get("classname") == "odocov.verify"
        assert case.get("name")


def test_passing_set(passing_result: VerifyResult) -> None:
    suite = parse(passing_result)
    check_counts(suite)
    cases = suite.findall("testcase")
    # 40 runs, the unreadable log at its input position, then the set statistics.
    assert len(cases) == 42
    names = [c.get("name") for c in cases]
    assert names[:40] == [f"logs/run_{i:03d}" for i in range(40)]
    assert names[40] == "logs/broken|run"
    assert "line 3" in child(cases[40], "error").get("message", "")
    assert names[41] == "statistics over 40 runs"
    # The set passes, so runs outside are not failures, but say they were outside.
    assert suite.get("failures") == "0"
    outside = [r for r in passing_result.runs if not r.inside]
    assert outside, "the fixture should have a few runs outside"
    for run in outside:
        out = cases[run.index].find("system-out")
        assert out is not None and "outside" in (out.text or "")
        assert "d2 = " in (out.text or "")
    props = properties(suite)
    assert props["verdict"] == "pass"
    assert props["params"] == "robot.toml"
    assert int(props["runs"]) == 40


def test_failing_set_marks_runs_outside_as_failures(failing_result: VerifyResult) -> None:
    assert failing_result.verdict is Verdict.FAIL
    suite = parse(failing_result)
    check_counts(suite)
    cases = suite.findall("testcase")
    outside = sum(not r.inside for r in failing_result.runs)
    assert int(suite.get("failures", "0")) == outside + 1  # plus the statistics case
    for run, case in zip(failing_result.runs, cases, strict=False):
        assert float(properties(case)["d2"]) == run.d2
        if run.inside:
            assert case.find("failure") is None
        else:
            message = child(case, "failure").get("message", "")
            assert message.startswith("outside: d2 = ")
            assert "ellipse" in message and " mm x " in message
    assert "binomial" in child(cases[-1], "failure").get("message", "")


def test_single_run(single_result: VerifyResult) -> None:
    suite = parse(single_result)
    check_counts(suite)
    cases = suite.findall("testcase")
    assert len(cases) == 1  # no statistics case for one run
    run = single_result.runs[0]
    text = cases[0].find("system-out" if run.inside else "failure")
    assert text is not None


def test_a_log_path_that_is_not_utf8_is_rendered(single_result: VerifyResult) -> None:
    name = os.fsdecode(b"logs/run_\xff")  # a byte that is not UTF-8, as Python keeps it
    run = dataclasses.replace(single_result.runs[0], source=name)
    result = dataclasses.replace(single_result, runs=(run,))
    text = junit_xml(result)
    text.encode("utf-8")  # raised UnicodeEncodeError before
    assert "logs/run_\ufffd" in text
    (case,) = ET.fromstring(text.encode("utf-8")).iter("testcase")
    assert case.get("name") == "logs/run_\ufffd"


def test_fixes_without_heading_and_copies(mixed_result: VerifyResult) -> None:
    suite = parse(mixed_result)
    check_counts(suite)
    cases = suite.findall("testcase")
    assert [c.get("name") for c in cases] == [
        *(f"logs/run_{i:03d}" for i in range(6)),
        "copies/run_001.mcap",
        "logs/broken",
        "statistics over 6 runs",
    ]
    for case, run in zip(cases[:6], mixed_result.runs, strict=True):
        props = properties(case)
        assert props["pose_tested"] == ("false" if run.index < 3 else "true")
        assert ("d2_pose" in props) is (run.index >= 3)
        assert "nan" not in ET.tostring(case, encoding="unicode")
    skipped = child(cases[6], "skipped")
    assert skipped.get("message") == "same counts and fixes as logs/run_001: counted once"
    assert suite.get("skipped") == "1"
    assert properties(suite)["verdict_text"].endswith("over the 7 verified logs; 1 not verified")
    statistics = ET.tostring(cases[-1], encoding="unicode")
    assert "full pose: " in statistics and "without heading not tested" in statistics


def test_no_verdict(single_result: VerifyResult) -> None:
    nothing = dataclasses.replace(single_result, runs=(), statistics=None)
    suite = parse(nothing)
    assert properties(suite)["verdict"] == "none"
    assert properties(suite)["verdict_text"].startswith("no verdict")
