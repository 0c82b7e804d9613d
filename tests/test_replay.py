"""odocov.replay: where a run starts, from its first fix or a given pose, and what it says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from odocov.errors import LogFormatError, StartError
from odocov.log import EncoderSamples, Fixes, Log
from odocov.replay import Start, StartFrom, StartSource, StartSpec, replay, run_start
from tests.vehicles import SEED_VEHICLE

C_FIX = np.array([[1e-6, 2e-7, 3e-8], [2e-7, 4e-6, 5e-8], [3e-8, 5e-8, 1e-8]])


def _log(known: list[bool] | None = None) -> Log:
    """Two fixes 1 s apart; the first knows the axes in ``known`` (default: all)."""
    encoders = EncoderSamples(np.array([0.0, 1.0]), np.array([0.0, 10.0]), np.array([0.0, 10.0]))
    fixes = Fixes(
        np.array([0.0, 1.0]),
        np.array([[1.0, 2.0, 0.5], [1.1, 2.0, 0.5]]),
        np.stack([C_FIX, C_FIX]),
        np.ones(2, dtype=bool),
        known=np.array([known or [True, True, True], [True, True, True]]),
    )
    return Log("run", encoders, fixes)


def _bare() -> Log:
    """The same encoder samples without fixes, starting at 5 s."""
    t = np.array([5.0, 6.0])
    return Log("bare", EncoderSamples(t, np.array([0.0, 10.0]), np.array([0.0, 10.0])))


# --- the first fix ----------------------------------------------------------------------


def test_run_starts_at_the_first_fix() -> None:
    start = run_start(_log())
    assert start.source is StartSource.FIRST_FIX
    assert start.t_s == 0.0
    np.testing.assert_array_equal(start.pose, [1.0, 2.0, 0.5])
    np.testing.assert_array_equal(start.cov, C_FIX)
    assert start.given == (False, False, False) and start.notes == ()


def test_a_first_fix_without_heading_needs_the_heading() -> None:
    with pytest.raises(
        StartError, match=r"^run: the first reference fix .* its heading; .*--start-heading"
    ):
        run_start(_log([True, True, False]))


def test_the_given_heading_completes_the_fix_and_keeps_its_xy_covariance() -> None:
    log = _log([True, True, False])
    start = run_start(log, start=StartSpec(heading=math.radians(30.0)))
    assert start.source is StartSource.FIRST_FIX
    np.testing.assert_allclose(start.pose, [1.0, 2.0, math.radians(30.0)], rtol=0, atol=1e-15)
    # The x-y block is the fix's own; the unknown heading has no covariance with it.
    np.testing.assert_array_equal(start.cov[:2, :2], C_FIX[:2, :2])
    np.testing.assert_array_equal(start.cov[2], 0.0)
    assert start.given == (False, False, True) and start.given_axes == ["theta"]
    (note,) = start.notes
    assert "start heading 30 deg from --start-heading" in note and "--start-cov" in note


def test_the_given_heading_variance_is_used_and_nothing_else() -> None:
    log = _log([True, True, False])
    start = run_start(log, start=StartSpec(heading=0.2, variances=(9.0, 9.0, 0.01)))
    expected = np.zeros((3, 3))
    expected[:2, :2] = C_FIX[:2, :2]  # the fix's x and y, not the given 9 m²
    expected[2, 2] = 0.01
    np.testing.assert_array_equal(start.cov, expected)
    assert start.notes == ()


def test_a_first_fix_without_x_or_y_cannot_start_the_run() -> None:
    with pytest.raises(StartError, match=r"does not know its x and y, so the run cannot start"):
        run_start(_log([False, False, True]), start=StartSpec(heading=0.0))
    with pytest.raises(StartError, match=r"does not know its y,"):
        run_start(_log([True, False, True]))


def test_flags_a_fix_does_not_need_are_noted() -> None:
    start = run_start(_log(), start=StartSpec(heading=1.0, variances=(1.0, 1.0, 1.0)))
    np.testing.assert_array_equal(start.pose, [1.0, 2.0, 0.5])  # the fix's own heading
    np.testing.assert_array_equal(start.cov, C_FIX)
    assert start.notes == (
        "--start-heading not used: the first reference fix knows its heading",
        "--start-cov not used: the first reference fix knows every axis",
    )


def test_first_fix_outside_the_encoder_log() -> None:
    log = _log()
    late = Log("late", log.wheels, Fixes(np.array([3.0]), np.zeros((1, 3)), np.zeros((1, 3, 3)),
                                         np.zeros(1, dtype=bool)))  # fmt: skip
    with pytest.raises(LogFormatError, match=r"late: the first reference fix at 3.000000 s lies"):
        run_start(late)


# --- a given pose ---------------------------------------------------------------------


def test_a_given_pose_beside_fixes_needs_start_from() -> None:
    with pytest.raises(StartError, match=r"^run: a start pose is given .*--start-from given or"):
        run_start(_log(), (5.0, 6.0, 1.0))
    given = run_start(_log(), start=StartSpec(pose=(5.0, 6.0, 1.0), start_from=StartFrom.GIVEN))
    assert given.source is StartSource.GIVEN and given.t_s == 0.0
    np.testing.assert_array_equal(given.pose, [5.0, 6.0, 1.0])
    fix = run_start(_log(), start=StartSpec(pose=(5.0, 6.0, 1.0), start_from=StartFrom.FIX))
    assert fix.source is StartSource.FIRST_FIX
    np.testing.assert_array_equal(fix.pose, [1.0, 2.0, 0.5])
    assert any(n.startswith("--start not used") for n in fix.notes)


def test_a_given_pose_is_exact_unless_variances_are_given() -> None:
    start = run_start(_bare(), (1.0, 2.0, 3.0))
    assert start.source is StartSource.GIVEN and start.t_s == 5.0
    assert start.given == (True, True, True)
    np.testing.assert_array_equal(start.cov, np.zeros((3, 3)))
    spec = StartSpec(pose=(1.0, 2.0, 3.0), variances=(1e-6, 4e-6, 1e-4))
    np.testing.assert_array_equal(run_start(_bare(), start=spec).cov, np.diag([1e-6, 4e-6, 1e-4]))


def test_zero_start_without_fixes_or_pose() -> None:
    start = run_start(_bare(), start=StartSpec(heading=1.0))
    assert start.source is StartSource.ZERO and start.given == (False, False, False)
    np.testing.assert_array_equal(start.pose, np.zeros(3))
    assert start.notes == ("--start-heading not used: the run does not start at a reference fix",)


def test_start_from_fix_without_fixes_is_an_error() -> None:
    with pytest.raises(StartError, match="bare: --start-from fix, but the log has no reference"):
        run_start(_bare(), start=StartSpec(start_from=StartFrom.FIX))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"start_from": StartFrom.GIVEN},
        {"pose": (1.0, 2.0)},
        {"pose": (1.0, 2.0, math.nan)},
        {"variances": (1.0, -1.0, 0.0)},
        {"variances": (1.0, math.inf, 0.0)},
        {"heading": math.inf},
    ],
)
def test_a_spec_that_makes_no_sense_is_refused(kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError):
        StartSpec(**kwargs)  # type: ignore[arg-type]


def test_start_pose_and_spec_together_are_refused() -> None:
    with pytest.raises(ValueError, match="not both"):
        run_start(_bare(), (0.0, 0.0, 0.0), start=StartSpec())


# --- replay uses the start -----------------------------------------------------------------


def test_replay_from_a_decided_start_is_the_replay_from_its_spec() -> None:
    log = _log([True, True, False])
    spec = StartSpec(heading=0.3, variances=(0.0, 0.0, 1e-4))
    by_spec = replay(log, SEED_VEHICLE, start=spec)
    decided = run_start(log, start=spec)
    assert isinstance(decided, Start)
    by_start = replay(log, SEED_VEHICLE, start=decided)
    np.testing.assert_array_equal(by_spec.end.pose, by_start.end.pose)
    np.testing.assert_array_equal(by_spec.end.cov, by_start.end.cov)
    # The run turns with the given heading: 10 counts on each wheel move along 0.3 rad.
    dx, dy = by_spec.end.pose[0, :2] - [1.0, 2.0]
    assert math.atan2(dy, dx) == pytest.approx(0.3, abs=1e-12)
    assert by_spec.end.cov[0, 2, 2] >= 1e-4
