"""Steps no wheel can make: the limit by hand, each cause named, and no alarm on real logs."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from odocov.errors import LogFormatError
from odocov.io import ReadOptions, TimeSource, find_logs, read_log
from odocov.log import (
    EncoderSamples,
    OdometryTrack,
    PositionKind,
    Positions,
    SampleBlock,
    SampleOrigin,
    WheelUnit,
    sample_blocks,
)
from odocov.params import RobotParams
from odocov.plausibility import TravelCheck, check_wheel_travel
from odocov.wheels import encoder_counts
from tests.io.bags import held
from tests.io.test_realdata import HUSKY
from tests.vehicles import REPO, SEED_VEHICLE

N0 = SEED_VEHICLE.counts_per_revolution
#: Metres of wheel travel per count of the paper's vehicle (both radii are equal).
M_PER_COUNT = 2 * math.pi * SEED_VEHICLE.right_wheel_radius_m / N0
LINES = Positions(PositionKind.LINE, first=2)

IntArray = npt.NDArray[np.int64]


def times(n: int, dt: float = 0.02) -> npt.NDArray[np.float64]:
    return np.arange(n, dtype=np.float64) * dt


def origin(**fields: object) -> SampleOrigin:
    return SampleOrigin("encoders.csv", LINES, **fields)  # type: ignore[arg-type]


def samples(
    left: npt.ArrayLike, right: npt.ArrayLike | None = None, dt: float = 0.02, **fields: object
) -> EncoderSamples:
    left = np.asarray(left)
    right = left if right is None else np.asarray(right)
    t = times(left.shape[0], dt)
    return EncoderSamples(t, left, right, origin=origin(**fields))


def error(data: EncoderSamples | OdometryTrack, params: RobotParams = SEED_VEHICLE) -> str:
    with pytest.raises(LogFormatError) as info:
        encoder_counts(data, params)
    message = str(info.value)
    assert "\n" not in message
    return message


def drive(steps: int, per_step: int, start: int = 0) -> IntArray:
    """Cumulative counts of a wheel turning ``per_step`` counts a sample from ``start``."""
    return start + per_step * np.arange(steps + 1)


# --- the limit -----------------------------------------------------------------------------


def test_limit_by_hand_one_count_of_quantisation() -> None:
    """At 50 Hz and 10 m/s a step may be 0.2 m / (2 pi R / n0) + 1 counts, not one more."""
    allowed = 10.0 * 0.02 / M_PER_COUNT + 1.0  # 1418.86 counts
    fits = math.floor(allowed)
    encoder_counts(samples([0, fits, 2 * fits]), SEED_VEHICLE)
    message = error(samples([0, fits, 2 * fits + 1]))
    assert message.startswith(
        "encoders.csv, line 4: the left wheel moves +1419 counts (0.2 m) in 0.02 s (10.01 m/s)"
    )
    assert "(--max-wheel-speed 10 m/s)" in message


def test_the_limit_is_the_users() -> None:
    fast = samples(drive(10, 2000))  # 14 m/s at 50 Hz
    assert "14.11 m/s" in error(fast)
    quick = samples(drive(10, 2000), max_wheel_speed_mps=15.0)
    assert encoder_counts(quick, SEED_VEHICLE) is quick


def test_a_step_of_bunched_time_stamps_gets_the_median_interval() -> None:
    """A recorder that stamps two samples 1 us apart does not make the wheel fast."""
    t = times(11)
    t[5] = t[4] + 1e-6
    counts = drive(10, 40)
    data = EncoderSamples(t, counts, counts, origin=origin())
    assert encoder_counts(data, SEED_VEHICLE) is data


def test_without_an_origin_samples_are_numbered() -> None:
    counts = drive(10, 40)
    counts[6:] += 10**6
    data = EncoderSamples(times(11), counts, counts)
    assert error(data).startswith("sample 6: the left wheel moves +1000040 counts")


# --- what an impossible step looks like -------------------------------------------------


def test_glitch_comes_back() -> None:
    """issue 9: one row with both counters +1e9 (a 700 m endpoint error) names the glitch."""
    left, right = drive(50, 42), drive(50, 43, start=-7)
    left[20] += 10**9
    right[20] += 10**9
    message = error(samples(left, right))
    assert message.startswith(
        "encoders.csv, line 22: the left wheel moves +1000000042 counts (1.41e+05 m) in 0.02 s"
    )
    assert "and the right wheel too" in message
    assert message.endswith("a glitch: the count comes back 1 sample later (encoders.csv, line 23)")


def test_glitch_of_three_samples() -> None:
    left = drive(50, 42)
    left[10:13] = 10**18
    message = error(samples(left))
    assert "the count comes back 3 samples later (encoders.csv, line 15)" in message


@pytest.mark.parametrize("bits", [16, 32])
def test_wrap_names_counter_bits(bits: int) -> None:
    true = drive(200, 50, start=2**bits - 3000)
    register = true % 2**bits
    message = error(samples(register))
    assert f"nearly 2^{bits} counts: does the counter wrap at {bits} bits?" in message
    assert message.endswith(f"read it with --counter-bits {bits}")
    wrapped = int(np.flatnonzero(np.diff(register) < 0)[0]) + 1
    assert message.startswith(f"encoders.csv, line {wrapped + 2}:")


def test_wrap_of_an_8_bit_counter_at_1_khz() -> None:
    """256 counts in 1 ms are 36 m/s: a wrap of an 8-bit register is beyond the limit."""
    register = drive(100, 40) % 256
    assert "--counter-bits 8" in error(samples(register, dt=0.001))


def test_wrap_with_other_counter_bits_given() -> None:
    """A jump of 2^16 in counts unwrapped at 32 bits: the register is 16 bits wide."""
    counts = drive(20, 40)
    counts[10:] -= 2**16
    message = error(samples(counts, counter_bits=32))
    assert message.endswith("read it with --counter-bits 16 instead of 32")


def test_cumulative_read_as_deltas_names_counts_cumulative() -> None:
    """--counts delta on counter readings: the summed values grow quadratically."""
    readings = drive(100, 42, start=1000)
    summed = np.cumsum(readings)
    message = error(samples(summed, deltas_summed=True, counts_given=True))
    assert message.endswith(
        "the values look like counter readings, not ticks per sample: read them with"
        " --counts cumulative"
    )


def test_a_fast_vehicle_is_told_about_the_flag() -> None:
    message = error(samples(drive(10, 3000)))
    assert message.endswith("if the vehicle really is this fast, raise --max-wheel-speed")


def test_odometry_jump_in_metres() -> None:
    """An odometry reset (the pose jumps 50 m) is a step of 50 m at the wheels."""
    x = np.concatenate((np.arange(10) * 0.01, 50 + np.arange(10) * 0.01))
    pose = np.stack((x, np.zeros(20), np.zeros(20)), axis=1)
    track = OdometryTrack(
        times(20),
        pose,
        origin=SampleOrigin("topic /odom", Positions(PositionKind.MESSAGE)),
    )
    message = error(track)
    assert message.startswith("topic /odom, message 10: the left wheel moves 49.9 m in 0.02 s")
    assert "counts" not in message.split(";")[0]


def test_joint_angles_are_checked_in_metres() -> None:
    t = times(5, 0.01)
    angles = np.array([0.0, 0.1, 0.2, 0.3 + 100.0, 0.4 + 100.0])  # a jump of 100 rad
    data = EncoderSamples(t, angles, angles, WheelUnit.RADIANS)
    assert error(data).startswith("sample 3: the left wheel moves 8.99 m in 0.01 s")  # 100.1 R


def test_non_finite_counts() -> None:
    counts = np.array([0.0, 1.0, np.nan, 3.0])
    data = EncoderSamples(np.arange(4.0), counts, counts)
    assert "the left wheel's count is not a finite number" in error(data)


# --- ticks per sample read as counter readings -------------------------------------------


def ticks_of(cumulative: npt.ArrayLike) -> IntArray:
    """Per-sample ticks of cumulative counts (the first sample's ticks: 0)."""
    c = np.asarray(cumulative, dtype=np.int64)
    return np.diff(c, prepend=c[0])


def test_ticks_read_as_readings_name_counts_delta(tmp_path: Path) -> None:
    """issue 10: per-cycle tick columns read as readings give a robot that never moves."""
    log = read_log(REPO / "sample_logs" / "fb_4m")
    counts = log.wheels
    assert isinstance(counts, EncoderSamples)
    ticks = samples(ticks_of(counts.left), ticks_of(counts.right))
    message = error(ticks)
    assert message.startswith("encoders.csv: the left counter readings stay within")
    assert "summed as ticks per sample they travel 4 m" in message
    assert message.endswith(
        "read them with --counts delta (or say --counts cumulative if they are readings)"
    )
    said = samples(ticks_of(counts.left), ticks_of(counts.right), counts_given=True)
    assert encoder_counts(said, SEED_VEHICLE) is said


def husky_counts() -> EncoderSamples:
    """The Husky's wheel counts derived from its published odometry (real data)."""
    options = ReadOptions(odometry_topic="/husky_velocity_controller/odom")
    log = read_log(REPO / "tests" / "data" / "robot_localization_test_bags" / "test1.bag", options)
    return encoder_counts(held(log), SEED_VEHICLE)


def test_real_robot_ticks_are_recognised_and_its_readings_pass() -> None:
    counts = husky_counts()
    left, right = np.rint(counts.left).astype(np.int64), np.rint(counts.right).astype(np.int64)
    readings = EncoderSamples(counts.t_s, left, right, origin=origin())
    assert encoder_counts(readings, SEED_VEHICLE) is readings
    ticks = EncoderSamples(counts.t_s, ticks_of(left), ticks_of(right), origin=origin())
    assert "look like ticks per sample" in error(ticks)


@pytest.mark.parametrize(
    ("bag", "topic"),
    [
        ("test1.bag", "/husky_velocity_controller/odom"),
        ("test2.bag", "/jackal_velocity_controller/odom"),
    ],
)
def test_real_odometry_passes(bag: str, topic: str) -> None:
    """The Husky and the Jackal of tests/data, with the Husky's wheels (real time stamps)."""
    path = REPO / "tests" / "data" / "robot_localization_test_bags" / bag
    for time in TimeSource:
        log = read_log(path, ReadOptions(odometry_topic=topic, time=time))
        encoder_counts(held(log), HUSKY)


def test_every_sample_log_passes() -> None:
    """The sample logs in every format, read as their readers read them."""
    logs = find_logs([REPO / "sample_logs"])
    assert len(logs) >= 11
    for path in logs:
        assert isinstance(path, Path)
        log = read_log(path)
        encoder_counts(held(log), SEED_VEHICLE)


def parked_toggling(n: int, level: int, rng: np.random.Generator) -> IntArray:
    """A counter that stands at ``level`` and toggles to the next count now and then."""
    return level + (rng.random(n) < 0.5).astype(np.int64)


@pytest.mark.parametrize(
    "case", ["parked at 0", "parked at 7", "creeping", "forward and back to 0", "reversing"]
)
def test_real_readings_near_zero_are_not_taken_for_ticks(case: str) -> None:
    """Readings that stay within one step's reach of zero, the guess's hard cases."""
    rng = np.random.default_rng(7)
    n = 30_000  # 10 min at 50 Hz
    if case == "parked at 0":
        left = parked_toggling(n, 0, rng)
    elif case == "parked at 7":
        left = parked_toggling(n, 7, rng)
    elif case == "creeping":  # 1 mm/s for 10 min, counts within 0.2 m of zero
        left = np.floor(np.arange(n) * 0.02 * 0.001 / M_PER_COUNT).astype(np.int64)
    elif case == "forward and back to 0":  # 0.1 m out and back, several times
        leg = np.round(np.linspace(0, 700, 500)).astype(np.int64)
        left = np.tile(np.concatenate((leg, leg[::-1])), 30)
    else:  # back and forth by 0.1 m with standstill toggles between
        leg = np.round(np.linspace(0, 700, 300)).astype(np.int64)
        rest = parked_toggling(200, 700, rng)
        left = np.tile(np.concatenate((leg, rest, leg[::-1], parked_toggling(200, 0, rng))), 30)
    data = samples(left)
    assert encoder_counts(data, SEED_VEHICLE) is data


def test_check_wheel_travel_directly() -> None:
    """The function the decorator calls, for a converted log of another shape."""
    steps = np.array([0.0, 1.0, 2.0])
    counts = EncoderSamples(np.arange(3.0), steps, steps)
    check_wheel_travel(counts, counts, SEED_VEHICLE)
    one = EncoderSamples(np.zeros(1), np.zeros(1), np.zeros(1))
    check_wheel_travel(counts, one, SEED_VEHICLE)


@pytest.mark.parametrize("size", [1, 2, 7, 100, 1 << 16])
def test_the_signs_of_ticks_do_not_depend_on_the_blocks(size: int) -> None:
    """The figures of the signs of ticks wait for a second block (a log of one block is
    spared them unless its readings stay within reach): fed in blocks of any size, the
    same figures and the same error as in one."""
    counts = read_log(REPO / "sample_logs" / "fb_4m").wheels
    assert isinstance(counts, EncoderSamples)
    ticks = samples(ticks_of(counts.left), ticks_of(counts.right))

    def checked(block_size: int) -> tuple[TravelCheck, str]:
        check = TravelCheck(WheelUnit.COUNTS, ticks.origin, SEED_VEHICLE)

        def blocks() -> Iterator[SampleBlock]:
            return sample_blocks(ticks, block_size, ticks.origin)

        for block in blocks():
            check.add(block)
        with pytest.raises(LogFormatError) as info:
            check.finish(blocks)
        return check, str(info.value)

    whole, message = checked(len(ticks))
    check, got = checked(size)
    assert got == message == error(ticks)
    for a, b in zip(check.wheels, whole.wheels, strict=True):
        figures = ("low", "high", "total", "total_low", "total_high", "moving", "reversals")
        assert [getattr(a, f) for f in figures] == [getattr(b, f) for f in figures]
        assert (a.readings.largest, a.readings.nan) == (b.readings.largest, b.readings.nan)
