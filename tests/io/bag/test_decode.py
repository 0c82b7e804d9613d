"""Every encoder and reference message shape decoded into a Log, and time handling."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from odocov.errors import LogFormatError
from odocov.io import ReadOptions, read_log
from odocov.io.bag.decode import read_bag, yaw_from_quaternion
from odocov.io.bag.selection import EncoderKind
from odocov.io.options import TimeSource
from odocov.log import OdometryTrack, WheelUnit
from tests.io.bags import (
    FORMATS,
    INT32,
    JOINT_STATE,
    Kit,
    Stream,
    cov36,
    error_line,
    held,
    joint_stream,
    samples,
    tick_streams,
    times,
)

FloatArray = npt.NDArray[np.float64]

# -- JointState ------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_joint_state_extra_joints_and_order(kit: Kit, fmt: str) -> None:
    ros = kit.ros(fmt == "ros1")
    names = ("caster", "right_wheel_joint", "arm", "left_wheel_joint")
    path = kit.write("js", fmt, [joint_stream(ros, 40, names)], ros)
    enc = samples(read_log(path))
    i = np.arange(40)
    assert enc.unit is WheelUnit.RADIANS  # positions as recorded; counts come with the params
    np.testing.assert_allclose(enc.left, 0.01 * i * 4, rtol=1e-15)
    np.testing.assert_allclose(enc.right, 0.01 * i * 2, rtol=1e-15)
    np.testing.assert_allclose(enc.t_s, (100.0 + i * 0.01), rtol=0, atol=1e-9)


def test_joint_state_messages_of_another_joint_group_are_left_out(kit: Kit) -> None:
    ros = kit.ros(False)
    msgs = []
    for i, t in enumerate(times(30)):
        if i % 3 == 2:
            msgs.append((t, ros.joint_state(t, ["arm_1", "arm_2", "arm_3"], [1.0, 2.0, 3.0])))
        else:
            msgs.append((t, ros.joint_state(t, ["left_wheel", "right_wheel"], [0.1 * i, 0.2 * i])))
    path = kit.write("groups", "sqlite3", [("/joint_states", JOINT_STATE, msgs)], ros)
    log = read_log(path)
    assert len(log.wheels) == 20
    np.testing.assert_allclose(samples(log).right, [0.2 * i for i in range(30) if i % 3 != 2])
    assert any("10 of 30 messages on /joint_states" in n for n in log.notes)


# -- integer ticks -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("msgtype", "bits"),
    [("std_msgs/msg/Int16", 16), ("std_msgs/msg/UInt16", 16), ("std_msgs/msg/UInt32", 32),
     ("std_msgs/msg/Int64", 64), ("std_msgs/msg/UInt64", 64)],
)  # fmt: skip
@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_ticks_wrap_at_type_width(kit: Kit, fmt: str, msgtype: str, bits: int) -> None:
    ros = kit.ros(fmt == "ros1")
    true_left = np.arange(60) * 1500 - 20000
    true_right = -np.arange(60) * 1100 + 5000
    signed = msgtype.split("/")[-1].startswith("Int")

    def register(values: npt.NDArray[np.int64]) -> list[int]:
        raw = [int(v) % (1 << bits) for v in values]
        return [r - (1 << bits) if signed and r >= 1 << (bits - 1) else r for r in raw]

    streams = tick_streams(ros, register(true_left), register(true_right), msgtype)
    enc = samples(read_log(kit.write("ticks", fmt, streams, ros)))
    assert enc.unit is WheelUnit.COUNTS
    np.testing.assert_array_equal(np.diff(enc.left), np.diff(true_left))
    np.testing.assert_array_equal(np.diff(enc.right), np.diff(true_right))


def test_ticks_counter_bits_narrower_than_type(kit: Kit) -> None:
    ros = kit.ros(False)
    true = np.arange(100) * 1000
    streams = tick_streams(ros, list(true % 4096), list(true % 4096))
    enc = samples(read_log(kit.write("t12", "mcap", streams, ros), ReadOptions(counter_bits=12)))
    np.testing.assert_array_equal(np.diff(enc.left), np.diff(true) - 4096 * (true[1] // 4096))
    with pytest.raises(LogFormatError, match="wider"):
        read_log(kit.tmp_path / "t12.mcap", ReadOptions(counter_bits=40))


def test_ticks_at_different_times_are_interpolated(kit: Kit) -> None:
    ros = kit.ros(False)
    left = list(range(0, 200, 10))
    right = list(range(0, 400, 20))
    streams = tick_streams(ros, left, right, shift_ns=5_000_000)  # right 5 ms later
    log = read_log(kit.write("shift", "mcap", streams, ros))
    assert len(log.wheels) == 2 * 19  # union of both inside the overlap
    np.testing.assert_allclose(np.diff(samples(log).left).sum(), 185.0)  # 19 steps less half
    assert any("interpolated" in n for n in log.notes)


def test_tick_topics_that_do_not_overlap(kit: Kit) -> None:
    ros = kit.ros(False)
    t = times(10)
    streams: list[Stream] = [
        ("/left_ticks", INT32, [(ti, ros.integer(INT32, i)) for i, ti in enumerate(t)]),
        ("/right_ticks", INT32, [(ti + 10**12, ros.integer(INT32, i)) for i, ti in enumerate(t)]),
    ]
    path = kit.write("apart", "mcap", streams, ros)
    with pytest.raises(LogFormatError, match="do not overlap"):
        read_log(path)


# -- custom message -------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_custom_sensor_state(kit: Kit, fmt: str) -> None:
    ros = kit.ros(fmt == "ros1")
    t = times(30)
    left = [2**31 - 100 + 37 * i for i in range(30)]  # wraps at int32
    left = [v - 2**32 if v >= 2**31 else v for v in left]
    msgs = [(ti, ros.sensor_state(ti, left[i], -3 * i)) for i, ti in enumerate(t)]
    path = kit.write("tb3", fmt, [("/sensor_state", kit.sensor_state_type, msgs)], ros)
    # Detected: the only message with one left and one right integer field.
    report = read_bag(path)
    assert report.selection.encoder is not None
    assert report.selection.encoder.kind is EncoderKind.CUSTOM
    assert report.selection.encoder.flags == (
        "--encoder-topic /sensor_state --left-field left_encoder --right-field right_encoder"
    )
    enc = samples(report.log)
    assert enc.unit is WheelUnit.COUNTS
    np.testing.assert_array_equal(np.diff(enc.left), np.full(29, 37.0))
    np.testing.assert_array_equal(enc.right, -3.0 * np.arange(30))
    assert all(s.slow == 0 for s in report.stats.values())
    named = read_log(
        path, ReadOptions(encoder_topic="/sensor_state", left_field="right_encoder",
                          right_field="left_encoder", time=TimeSource.HEADER),
    )  # fmt: skip
    np.testing.assert_array_equal(samples(named).left, -3.0 * np.arange(30))


def test_custom_field_paths_with_nesting_and_index(kit: Kit) -> None:
    from rosbags.typesys import get_types_from_msg

    ros = kit.ros(False)
    ros.store.register(get_types_from_msg("int16 left\nint16 right\n", "acme_msgs/msg/Pair"))
    ros.store.register(
        get_types_from_msg(
            "std_msgs/Header header\nstring note\nacme_msgs/Pair raw\nint32[2] ticks\n",
            "acme_msgs/msg/Wheels",
        )
    )
    wheels = ros.types["acme_msgs/msg/Wheels"]
    pair = ros.types["acme_msgs/msg/Pair"]
    msgs = []
    for i, ti in enumerate(times(40)):
        raw = pair(left=(i * 3000) % 65536 - 32768, right=0)  # an int16 register
        ticks = np.array([i, -i], dtype=np.int32)
        msgs.append((ti, wheels(header=ros.header(ti), note="x" * (i % 3), raw=raw, ticks=ticks)))
    path = kit.write("acme", "sqlite3", [("/wheels", "acme_msgs/msg/Wheels", msgs)], ros)
    log = read_log(path, ReadOptions(encoder_topic="/wheels", left_field="raw.left",
                                     right_field="ticks[1]"))  # fmt: skip
    np.testing.assert_array_equal(np.diff(samples(log).left), np.full(39, 3000.0))  # int16 wraps
    np.testing.assert_array_equal(samples(log).right, -np.arange(40.0))


# -- odometry as encoder input ------------------------------------------------------------


def arc_track(n: int = 200) -> tuple[FloatArray, FloatArray, FloatArray]:
    s = np.linspace(0.0, 3.0, n)
    yaw = 0.3 + 0.8 * s  # a circle of radius 1.25 m
    x = 1.0 + (np.sin(yaw) - np.sin(0.3)) / 0.8
    y = -2.0 - (np.cos(yaw) - np.cos(0.3)) / 0.8
    return x, y, yaw


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_odometry_topic_is_read_as_a_track(kit: Kit, fmt: str) -> None:
    ros = kit.ros(fmt == "ros1")
    x, y, yaw = arc_track()
    t = times(len(x), dt=0.1)
    odom = [(ti, ros.odometry(ti, x[i], y[i], yaw[i])) for i, ti in enumerate(t)]
    path = kit.write("odom", fmt, [("/diff_drive/odom", "nav_msgs/msg/Odometry", odom)], ros)
    log = read_log(path, ReadOptions(odometry_topic="/diff_drive/odom"))
    assert isinstance(log.wheels, OdometryTrack)
    np.testing.assert_allclose(log.wheels.t_s, np.array(t) / 1e9, rtol=0, atol=1e-9)
    np.testing.assert_allclose(log.wheels.pose[:, 0], x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log.wheels.pose[:, 1], y, rtol=0, atol=1e-12)
    wrapped = np.angle(np.exp(1j * yaw))  # a quaternion gives the yaw in (-pi, pi]
    np.testing.assert_allclose(log.wheels.pose[:, 2], wrapped, rtol=0, atol=1e-12)
    assert "encoder counts derived from nav_msgs/Odometry on /diff_drive/odom, not raw counts" in (
        log.notes
    )
    assert len(log.fixes) == 0  # the odometry topic is not used as reference for itself


def test_yaw_from_quaternion() -> None:
    q = np.array([0.0]), np.array([0.0]), np.array([math.sin(1.0)]), np.array([math.cos(1.0)])
    assert float(yaw_from_quaternion(*q)[0]) == pytest.approx(2.0)
    half = math.radians(170.0)  # a yaw of 340 deg comes out as -20 deg
    q = np.array([0.0]), np.array([0.0]), np.array([math.sin(half)]), np.array([math.cos(half)])
    assert float(yaw_from_quaternion(*q)[0]) == pytest.approx(math.radians(-20.0))


# -- references --------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", FORMATS)
def test_reference_shapes(kit: Kit, fmt: str) -> None:
    ros = kit.ros(fmt == "ros1")
    js = joint_stream(ros, 100)
    t = times(100)
    pwc = [
        (t[10], ros.pose_cov_stamped(t[10], 1.0, 2.0, 0.5, cov36(1e-4, 2e-4, 1e-5, 3e-5))),
        (t[20], ros.pose_cov_stamped(t[20], 1.5, 2.5, -0.5, np.zeros(36))),
        (t[25], ros.pose_cov_stamped(t[25], 1.6, 2.6, 0.0, cov36(4e-4, 5e-4, 1e6, 1e-4))),
        (t[30], ros.pose_cov_stamped(t[30], 1.7, 2.7, 3.0, cov36(1e6, 1e6, 1e6))),
    ]
    poses = [(t[k], ros.pose_stamped(t[k], 0.1 * k, 0.0, 0.01 * k)) for k in (5, 50)]
    streams = [js, ("/pose_cov", "geometry_msgs/msg/PoseWithCovarianceStamped", pwc),
               ("/pose", "geometry_msgs/msg/PoseStamped", poses)]  # fmt: skip
    path = kit.write("ref", fmt, streams, ros)
    report = read_bag(path)
    assert report.selection.reference is None  # two candidates: none used
    assert len(report.log.fixes) == 0
    assert any("several reference topics" in n for n in report.log.notes)

    log = read_log(path, ReadOptions(reference_topic="/pose_cov"))
    fixes = log.fixes
    assert len(fixes) == 3  # the fix that knows no axis is left out
    np.testing.assert_allclose(fixes.pose[0], [1.0, 2.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(fixes.cov[0], [[1e-4, 3e-5, 0], [3e-5, 2e-4, 0], [0, 0, 1e-5]])
    np.testing.assert_array_equal(fixes.has_cov, [True, False, True])
    assert np.all(fixes.cov[1] == 0.0)
    # A placeholder yaw variance: heading unknown, x-y keep their covariance.
    np.testing.assert_array_equal(fixes.known, [[True] * 3, [True] * 3, [True, True, False]])
    np.testing.assert_allclose(fixes.pose[2, :2], [1.6, 2.6], atol=1e-12)
    assert math.isnan(fixes.pose[2, 2])
    np.testing.assert_allclose(
        fixes.cov[2], [[4e-4, 1e-4, 0.0], [1e-4, 5e-4, 0.0], [0.0, 0.0, 0.0]]
    )
    assert any("no covariance given in 2 of 4 fixes (1 with an all-zero covariance" in n
               for n in log.notes)  # fmt: skip
    assert any("1 of 4 fixes mark axes unknown" in n and "heading 1" in n for n in log.notes)
    assert any("1 of 4 fixes know none of x, y and heading" in n for n in log.notes)
    log = read_log(path, ReadOptions(reference_topic="/pose", time=TimeSource.HEADER))
    np.testing.assert_allclose(log.fixes.pose[:, 0], [0.5, 5.0])
    assert not log.fixes.has_cov.any()
    assert any("PoseStamped: no covariance given" in n for n in log.notes)


def test_odometry_reference_and_fixes_outside_the_encoder_data(kit: Kit) -> None:
    ros = kit.ros(False)
    js = joint_stream(ros, 50)
    t = times(80)
    odom = [(t[k], ros.odometry(t[k], float(k), 0.0, 0.0, cov36(0.01, 0.01, 0.03))) for k in
            (10, 20, 70)]  # fmt: skip
    path = kit.write("oref", "mcap", [js, ("/odom", "nav_msgs/msg/Odometry", odom)], ros)
    log = read_log(path)  # the single reference candidate is used
    assert len(log.fixes) == 2
    assert log.fixes.has_cov.all()
    assert any("1 of 3 fixes lie outside the encoder data" in n for n in log.notes)


# -- time ------------------------------------------------------------------------------------


def test_header_time_going_backwards_names_topic_and_index(kit: Kit) -> None:
    ros = kit.ros(False)
    t = times(10)
    stamps = list(t)
    stamps[6] = stamps[3]
    msgs = [(t[i], ros.joint_state(stamps[i], ["left", "right"], [0.0, 0.0])) for i in range(10)]
    path = kit.write("back", "mcap", [("/joint_states", JOINT_STATE, msgs)], ros)
    read_log(path)  # log time is fine
    with pytest.raises(LogFormatError) as excinfo:
        read_log(path, ReadOptions(time=TimeSource.HEADER))
    line = error_line(excinfo)
    assert "/joint_states" in line and "goes backwards at message 6" in line


def test_header_time_on_a_topic_without_header(kit: Kit) -> None:
    ros = kit.ros(False)
    path = kit.write("t", "mcap", tick_streams(ros, [1, 2], [1, 2]), ros)
    with pytest.raises(LogFormatError, match="has no header stamp; use --time log"):
        read_log(path, ReadOptions(time=TimeSource.HEADER))


def test_header_and_log_time_differ(kit: Kit) -> None:
    ros = kit.ros(True)
    msgs = [
        (ti, ros.joint_state(ti - 50_000_000, ["l_left", "r_right"], [0.0, 0.0]))
        for ti in times(10)
    ]
    path = kit.write("lag", "ros1", [("/joint_states", JOINT_STATE, msgs)], ros)
    log_t = held(read_log(path)).t_s
    head_t = held(read_log(path, ReadOptions(time=TimeSource.HEADER))).t_s
    np.testing.assert_allclose(log_t - head_t, 0.05, atol=1e-9)
