"""Plain text for people: the summaries of replay, verify and info, and shared phrases."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from odocov.log import EncoderSamples, Fixes, Log
from odocov.propagation import Method
from odocov.propagation.sigma import Linearisation
from odocov.replay import replay
from odocov.report.document import replay_document
from odocov.report.text import (
    LIST_RUNS,
    RunState,
    endpoint_message,
    fixes_inside,
    format_d2,
    heading_text,
    info_summary,
    length_text,
    linearisation_notes,
    method_notes,
    percent,
    replay_summary,
    run_state,
    verdict_line,
    verify_summary,
)
from odocov.verify import LogFailure, Verdict, VerifyResult, summarize
from tests.vehicles import SEED_VEHICLE


def test_numbers_for_people() -> None:
    assert percent(0.95) == "95 %"
    assert percent(0.9545) == "95.45 %"
    assert format_d2(1.23456) == "1.235"
    assert format_d2(math.inf) == "inf"


def test_replay_summary_by_hand() -> None:
    doc = {
        "log": "logs/run",
        "method": "exact",
        "integration": "arc",
        "steps": 12,
        "start": {"source": "first reference fix"},
        "endpoint": {"t": 1.5, "pose": [1.0, -2.0, math.pi / 2]},
        "sigma": {"x": 0.001, "y": 0.0025, "theta": math.radians(0.5)},
        "ellipse": {
            "confidence": 0.95,
            "semi_major": 0.01,
            "semi_minor": 0.005,
            "orientation": math.radians(30.0),
        },
        "notes": ["a note"],
    }
    assert replay_summary(doc).splitlines() == [
        "log      logs/run",
        "method   exact, arc integration, 12 steps, start from first reference fix",
        "endpoint t = 1.500 s   x = 1.0000 m   y = -2.0000 m   theta = 90.000 deg",
        "sigma    x = 1.00 mm   y = 2.50 mm   theta = 0.5000 deg",
        "95 % ellipse  semi-axes 10.00 mm x 5.00 mm, major axis at 30.0 deg from x",
        "note     a note",
    ]


def test_replay_summary_prints_the_numbers_of_the_document() -> None:
    t = np.linspace(0.0, 1.0, 11)  # 100 counts per 0.1 s on both wheels: a straight
    counts = np.linspace(0.0, 1000.0, 11)
    fixes = Fixes(t[[0]], np.array([[0.5, 0.0, 0.0]]), np.zeros((1, 3, 3)), np.array([False]))
    result = replay(Log("straight", EncoderSamples(t, counts, counts), fixes), SEED_VEHICLE)
    doc = replay_document(result, "robot.toml")
    text = replay_summary(doc)
    x = doc["endpoint"]["pose"][0]
    assert x == result.end.pose[0, 0]
    assert f"x = {x:.4f} m" in text
    assert f"x = {1e3 * math.sqrt(result.end.cov[0, 0, 0]):.2f} mm" in text
    assert "note" not in text


def test_verify_summary_lists_every_run_of_a_small_set(passing_result: VerifyResult) -> None:
    lines = verify_summary(passing_result, ["first note"]).splitlines()
    assert lines[0] == (
        "verify   41 log(s), sigma method, arc integration, 95 % ellipses (d2 limit 5.991)"
    )
    runs = [line for line in lines if line.startswith(("  inside ", "  OUTSIDE"))]
    assert [line.rsplit(" ", 1)[1] for line in runs] == [r.source for r in passing_result.runs]
    assert "  ERROR    logs/broken|run (see stderr)" in lines
    inside_pose = passing_result.pose_inside
    (pose,) = [line for line in lines if line.startswith("         full pose: ")]
    assert pose.startswith(f"         full pose: {inside_pose} of 40 inside their 95 % ellipsoid")
    assert lines[-2] == "verdict  PASS over the 40 verified logs; 1 not verified (exit code 2)"
    assert lines[-1] == "note     first note"


def test_verify_summary_of_a_large_set_lists_only_runs_outside(
    large_result: VerifyResult,
) -> None:
    lines = verify_summary(large_result).splitlines()
    listed = [line for line in lines if line.startswith(("  inside ", "  OUTSIDE"))]
    outside = sum(not r.inside for r in large_result.runs)
    assert len(listed) == min(outside, LIST_RUNS // 2)
    assert all(line.startswith("  OUTSIDE") for line in listed)
    more = f"  ({len(large_result.runs) - outside} runs inside"
    if outside > len(listed):
        more += f" and {outside - len(listed)} more outside"
    assert f"{more} not listed; see --json, --markdown or --out)" in lines


def test_method_notes() -> None:
    correlated = SEED_VEHICLE.with_uncertainty(
        correlation=[[1.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]]
    )
    assert method_notes(Method.EXACT, correlated) == []
    assert method_notes(Method.PAPER, SEED_VEHICLE) == []
    (note,) = method_notes(Method.PAPER, correlated)
    assert "correlation" in note and "exact and sigma methods" in note


def test_run_states(passing_result: VerifyResult, failing_result: VerifyResult) -> None:
    for result, outside_state in (
        (passing_result, RunState.ALLOWED),
        (failing_result, RunState.OUTSIDE),
    ):
        states = [run_state(r, result) for r in result.runs]
        assert states == [RunState.INSIDE if r.inside else outside_state for r in result.runs]
    assert RunState.ALLOWED in {run_state(r, passing_result) for r in passing_result.runs}


def test_fixes_inside_counts_the_compared_fixes(passing_result: VerifyResult) -> None:
    for run in passing_result.runs:
        d2 = run.fixes.d2
        assert fixes_inside(run) == int(np.count_nonzero(d2 <= 5.991464547107979))
    assert max(len(r.fixes) for r in passing_result.runs) > 1  # fixes every 2 s


def test_info_summary_of_a_csv_log() -> None:
    doc = {
        "log": "logs/run",
        "storage": "csv",
        "start": 0.0,
        "end": 2.5,
        "duration": 2.5,
        "encoder_samples": 26,
        "fixes": 2,
        "fixes_with_covariance": 1,
    }
    assert info_summary(doc).splitlines() == [
        "log        logs/run",
        "storage    csv (encoders.csv, fixes.csv)",
        "time       0.000 s to 2.500 s: 2.500 s",
        "encoders   26 samples (encoders.csv)",
        "reference  2 fixes, 1 with covariance",
    ]


def _check(coverage: float, heading_sigma_deg: float = 1.0) -> Linearisation:
    return Linearisation(
        confidence=0.95,
        mean_shift=np.array([0.9e-3, -0.2e-3, 0.0]),
        first_order_coverage=coverage,
        first_order_coverage_pose=coverage + 0.01,
        semi_axis_ratio=np.array([1.0, 1.0]),
        heading_sigma_rad=math.radians(heading_sigma_deg),
    )


def test_linearisation_notes() -> None:
    # Nothing to say when first order holds p +- 1 % of the sigma-point distribution.
    assert linearisation_notes(Method.EXACT, [_check(0.942), _check(0.947)]) == []
    (note,) = linearisation_notes(Method.EXACT, [_check(0.76)])
    assert note.startswith("first order and sigma points disagree: the first-order 95 %")
    assert "holds 76 % of the sigma-point distribution at the endpoint" in note
    assert "(its full-pose ellipsoid 77 %)" in note
    assert "(mean shift x, y = 0.9 mm, -0.2 mm)" in note and note.endswith("trust --method sigma")
    (note,) = linearisation_notes(Method.SIGMA, [_check(0.945), _check(0.81), _check(0.78)])
    assert "disagree on 2 of 3 runs" in note and "holds 78 % to 81 %" in note
    assert "ellipsoid 79 % to 82 %" in note
    assert "trust them rather than --method exact" in note
    notes = linearisation_notes(Method.EXACT, [_check(0.945, 46.0), _check(0.945, 3.0)])
    assert notes == [
        "heading sigma on 1 of 2 runs up to 46 deg, beyond 10 deg at the endpoints: the pose"
        " distribution is bent along an arc, and no ellipse (first order or sigma points)"
        " summarises it well; take its inside rates as rough"
    ]


def test_replay_summary_of_the_sigma_method_shows_the_mean_shift() -> None:
    t = np.linspace(0.0, 1.0, 11)
    right, left = np.linspace(0.0, 1200.0, 11), np.linspace(0.0, 1000.0, 11)  # a left curve
    fixes = Fixes(t[[0]], np.array([[0.5, 0.0, 0.0]]), np.zeros((1, 3, 3)), np.array([False]))
    log = Log("curve", EncoderSamples(t, left, right), fixes)
    doc = replay_document(replay(log, SEED_VEHICLE, Method.SIGMA), "robot.toml")
    dx, dy, dth = doc["endpoint"]["mean_shift"]
    (line,) = [x for x in replay_summary(doc).splitlines() if x.startswith("mean ")]
    assert line == (
        f"mean     sigma points: {1e3 * dx:.3g} mm, {1e3 * dy:.3g} mm, {math.degrees(dth):.3g} deg"
        " from the dead-reckoned pose"
    )
    assert doc["integration"] == "arc"
    first_order = replay(log, SEED_VEHICLE, Method.EXACT)
    assert "mean_shift" not in replay_document(first_order, "r.toml")["endpoint"]


# --- units for people, per-axis tests, copies and verdicts ----------------------------------


def test_lengths_in_mm_below_a_metre_and_in_m_above() -> None:
    assert length_text(0.05064) == "50.64 mm"
    assert length_text(-0.0004) == "-0.40 mm"
    assert length_text(328.75651) == "328.7565 m"
    assert length_text(0.999996) == "1.0000 m"  # not "1000.00 mm"
    assert length_text(0.106, 3) == "106 mm"
    assert length_text(0.9996, 3) == "1 m"  # not "1e+03 mm"
    assert length_text(-1.2345, 3) == "-1.23 m"
    assert length_text(math.inf) == "inf m"


def test_headings_are_wrapped() -> None:
    assert heading_text(math.radians(-198.401)) == "161.599 deg"
    assert heading_text(math.radians(540.0)) == "180.000 deg"
    assert heading_text(-math.pi) == "180.000 deg"  # (-180, 180]
    assert heading_text(math.radians(-179.5)) == "-179.500 deg"


def test_replay_summary_of_a_long_run_far_from_home() -> None:
    doc = {
        "log": "husky.bag",
        "method": "exact",
        "integration": "arc",
        "steps": 3951,
        "start": {"source": "first reference fix", "given": ["theta"]},
        "endpoint": {"t": 1.5, "pose": [-17.9, -25.1, math.radians(-198.401)]},
        "sigma": {"x": 328.75651, "y": 0.5, "theta": math.radians(200.0)},
        "ellipse": {"confidence": 0.95, "semi_major": 1217.2, "semi_minor": 0.9,
                    "orientation": 0.0},
        "notes": [],
    }  # fmt: skip
    lines = replay_summary(doc).splitlines()
    assert lines[1].endswith("start from first reference fix (heading given)")
    assert lines[2].endswith("theta = 161.599 deg")
    assert lines[3] == "sigma    x = 328.7565 m   y = 500.00 mm   theta = 200.0000 deg"
    assert lines[4].startswith("95 % ellipse  semi-axes 1217.2000 m x 900.00 mm,")


def test_verify_summary_of_fixes_without_heading_and_copies(mixed_result: VerifyResult) -> None:
    lines = verify_summary(mixed_result).splitlines()
    assert lines[0].startswith("verify   8 log(s),")
    runs = [line for line in lines if line.startswith(("  inside ", "  OUTSIDE"))]
    assert len(runs) == 6
    for line, run in zip(runs, mixed_result.runs, strict=True):
        assert ("d2 pose = not tested" in line) is (run.index < 3)
        assert "nan" not in line
    copy = (
        f"  copy     copies/run_001.mcap  (same counts and fixes as {mixed_result.runs[1].source})"
    )
    assert lines.index(copy) == lines.index(runs[-1]) + 1  # in input order, after run 5
    inside = mixed_result.pose_inside
    (pose,) = [line for line in lines if line.startswith("         full pose: ")]
    assert pose.startswith(f"         full pose: {inside} of 3 inside their 95 % ellipsoid")
    assert pose.endswith("; 3 endpoint(s) without heading not tested")
    assert mixed_result.statistics is not None and mixed_result.statistics.runs == 6
    assert (
        "copies   1 of the 7 verified logs repeats the counts and fixes of another: counted"
        " once, 6 independent runs"
    ) in lines
    verdict = mixed_result.verdict.value.upper()
    assert lines[-1] == f"verdict  {verdict} over the 7 verified logs; 1 not verified (exit code 2)"


def test_endpoint_message_of_a_fix_without_heading(mixed_result: VerifyResult) -> None:
    message = endpoint_message(mixed_result.runs[0])
    assert message.endswith("(the fix has no heading); full pose not tested)")
    assert "dtheta" not in message and "nan" not in message
    assert "dtheta" in endpoint_message(mixed_result.runs[3])


def test_no_verdict_when_nothing_was_verified() -> None:
    nothing = summarize([], [LogFailure("a", "a: bad", 0), LogFailure("b", "b: bad", 1)])
    assert nothing.verdict is Verdict.NONE
    assert verdict_line(nothing) == "no verdict: none of the 2 logs could be verified"
    lines = verify_summary(nothing).splitlines()
    assert lines[-1] == "verdict  no verdict: none of the 2 logs could be verified (exit code 2)"
    assert not any(line.startswith(("set ", "verdict  PASS", "verdict  FAIL")) for line in lines)
    one = summarize([], [LogFailure("a", "a: bad", 0)])
    assert verdict_line(one) == "no verdict: the log could not be verified"


def test_the_verdict_line_of_a_set_fully_verified(passing_result: VerifyResult) -> None:
    whole = dataclasses.replace(passing_result, failures=())
    assert verdict_line(whole) == whole.verdict.value.upper()
    assert verify_summary(whole).splitlines()[-1] == f"verdict  {whole.verdict.value.upper()}"
