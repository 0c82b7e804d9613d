"""JUnit XML of ``odocov verify`` for CI test reporters.

One ``testcase`` per log, in input order, named by the log's path. A run whose
endpoint is outside its ellipse is a ``failure`` when the set's verdict is FAIL
(always so for a single run or with ``--strict``); in a set that passes, the
few runs outside that a correct ellipse predicts are passing test cases whose
``system-out`` says they were outside. So the report's failures agree with the
exit code. Every test case carries the endpoint d2 and ellipse (in the failure
message, else in ``system-out``) and as properties (``d2_pose`` only where the
endpoint fix knows its heading: the full-pose test is not made there). A log that
could not be read is an ``error``; a log that repeats the counts and fixes of an
earlier one is ``skipped`` (counted once). With several runs, one more test case
holds the set statistics and fails when the set does.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping

from odocov.report.text import (
    copy_message,
    endpoint_message,
    fixes_inside,
    format_d2,
    percent,
    pose_line,
    printable,
    run_counts_as_failure,
    statistics_lines,
    verdict_line,
)
from odocov.verify import Verdict, VerifyResult

__all__ = ["SUITE_NAME", "junit_xml"]

SUITE_NAME = "odocov verify"
CLASS_NAME = "odocov.verify"


def _number(value: float) -> str:
    return repr(float(value)) if math.isfinite(value) else "inf"


def _properties(parent: ET.Element, values: Mapping[str, str]) -> None:
    props = ET.SubElement(parent, "properties")
    for name, value in values.items():
        ET.SubElement(props, "property", name=name, value=value)


def junit_xml(result: VerifyResult, properties: Mapping[str, str] | None = None) -> str:
    """The JUnit XML document (one testsuite inside testsuites) as a string.

    Args:
        result: the verification.
        properties: more suite properties (e.g. the params file and odocov version).
    """
    s = result.statistics
    set_case = s is not None and s.runs > 1
    cases = result.logs + int(set_case)
    failures = sum(run_counts_as_failure(r, result) for r in result.runs)
    failures += int(set_case and result.verdict is Verdict.FAIL)
    suites = ET.Element(
        "testsuites",
        name=SUITE_NAME,
        tests=str(cases),
        failures=str(failures),
        errors=str(len(result.failures)),
    )
    suite = ET.SubElement(
        suites,
        "testsuite",
        name=SUITE_NAME,
        tests=str(cases),
        failures=str(failures),
        errors=str(len(result.failures)),
        skipped=str(len(result.copies)),
    )
    suite_props = {
        "method": result.method.value,
        "confidence": repr(result.confidence),
        "verdict": result.verdict.value,
        "verdict_text": verdict_line(result),
    }
    if s is not None:
        suite_props.update(
            {
                "alpha": repr(s.alpha),
                "runs": str(s.runs),
                "inside": str(s.inside),
                "inside_rate": repr(s.inside_rate),
                "binomial_p_value": _number(s.p_value),
                "anees": _number(s.anees),
                "anees_lower": _number(s.anees_bounds[0]),
                "anees_upper": _number(s.anees_bounds[1]),
                "anees_consistency": s.consistency.value,
            }
        )
    suite_props.update(properties or {})
    _properties(suite, suite_props)

    # Runs and unreadable logs together, in input order.
    entries: list[tuple[int, ET.Element]] = []
    for run in result.runs:
        case = ET.Element("testcase", classname=CLASS_NAME, name=run.source)
        end = run.endpoint
        props = {"d2": _number(end.d2), "inside": str(end.inside).lower()}
        if end.d2_pose is not None:
            props.update(
                {"d2_pose": _number(end.d2_pose), "inside_pose": str(end.inside_pose).lower()}
            )
        props.update(
            {
                "pose_tested": str(end.pose_tested).lower(),
                "semi_major_m": _number(end.ellipse.semi_major_m),
                "semi_minor_m": _number(end.ellipse.semi_minor_m),
                "orientation_rad": _number(end.ellipse.orientation_rad),
            }
        )
        _properties(case, props)
        message = endpoint_message(run)
        detail = [
            f"{run.source}: endpoint at t = {end.t_s:.3f} s {message}",
            f"{fixes_inside(run)} of {len(run.fixes)} compared fixes inside their"
            f" {percent(run.confidence)} ellipse",
            *run.notes,
        ]
        if run_counts_as_failure(run, result):
            failure = ET.SubElement(case, "failure", message=message, type="outside")
            failure.text = "\n".join(detail)
        else:
            if not run.inside:
                detail.append(
                    "outside, but the set passes: about"
                    f" {percent(1 - run.confidence)} of runs are expected outside"
                )
            ET.SubElement(case, "system-out").text = "\n".join(detail)
        entries.append((run.index, case))
    for copy in result.copies:
        case = ET.Element("testcase", classname=CLASS_NAME, name=copy.source)
        ET.SubElement(case, "skipped", message=copy_message(copy))
        entries.append((copy.index, case))
    for bad in result.failures:
        case = ET.Element("testcase", classname=CLASS_NAME, name=bad.source)
        error = ET.SubElement(case, "error", message=bad.message, type="unreadable log")
        error.text = bad.message
        entries.append((bad.index, case))
    for _, case in sorted(entries, key=lambda item: item[0]):
        suite.append(case)

    if set_case and s is not None:
        case = ET.SubElement(
            suite, "testcase", classname=CLASS_NAME, name=f"statistics over {s.runs} runs"
        )
        _properties(
            case,
            {
                "p_value": _number(s.p_value),
                "anees": _number(s.anees),
                "d2_max": format_d2(max(r.d2 for r in result.runs)),
            },
        )
        lines = [*statistics_lines(s), pose_line(result), f"verdict {verdict_line(result)}"]
        if result.verdict is Verdict.FAIL:
            failure = ET.SubElement(case, "failure", message="; ".join(s.reasons), type="set")
            failure.text = "\n".join([*s.reasons, *lines])
        else:
            ET.SubElement(case, "system-out").text = "\n".join(lines)

    ET.indent(suites)
    return printable(ET.tostring(suites, encoding="unicode", xml_declaration=True) + "\n")
