"""Reference fixes from GPS (NavSatFix) and TF, against hand-computed answers and their twins."""

from __future__ import annotations

import math

import numpy as np
import pytest

from odocov.errors import LogFormatError, TopicNotFoundError
from odocov.io import ReadOptions, read_log
from odocov.io.bag.decode import read_bag
from odocov.io.bag.references import planar_covariance
from odocov.io.bag.writer import write_bag
from odocov.io.options import TimeSource
from odocov.log import Fixes, Log
from odocov.params import load_params
from odocov.replay import replay
from tests.io.bags import (
    FORMATS,
    JOINT_STATE,
    NAV_SAT_FIX,
    TF_MESSAGE,
    Kit,
    Stream,
    cov36,
    error_line,
    held,
    joint_stream,
    times,
)

#: WGS84 semi-major axis [m] and first eccentricity squared.
A_WGS84 = 6378137.0
E2_WGS84 = 6.69437999014e-3


def geodetic_offset(lat0: float, lon0: float, east: float, north: float) -> tuple[float, float]:
    """Latitude and longitude [deg] of a point ``east``, ``north`` [m] from (lat0, lon0).

    First order in the offset, with the meridian and prime-vertical radii of curvature:
    M = a (1 - e^2) / (1 - e^2 sin^2 lat)^(3/2), N = a / sqrt(1 - e^2 sin^2 lat).
    """
    s = math.sin(math.radians(lat0)) ** 2
    m = A_WGS84 * (1 - E2_WGS84) / (1 - E2_WGS84 * s) ** 1.5
    n = A_WGS84 / math.sqrt(1 - E2_WGS84 * s)
    return (
        lat0 + math.degrees(north / m),
        lon0 + math.degrees(east / (n * math.cos(math.radians(lat0)))),
    )


LAT0, LON0, ALT0 = 45.4642, 9.19, 122.0


def test_planar_covariance_axis_by_axis() -> None:
    values = np.array(
        [
            [1e-4, 1e-5, 2e-6, 1e-5, 2e-4, 3e-6, 2e-6, 3e-6, 1e6],  # heading unknown
            [1e6, 0, 0, 0, 1e-4, 0, 0, 0, 1e-5],  # x unknown
            [0.0] * 9,
            [1e-4, 0, 0, 0, -1e-4, 0, 0, 0, 1e-5],  # not PSD
        ]
    )
    planar = planar_covariance(values)
    np.testing.assert_array_equal(
        planar.known, [[True, True, False], [False, True, True], [True] * 3, [True] * 3]
    )
    np.testing.assert_array_equal(planar.usable, [True, True, False, False])
    np.testing.assert_allclose(
        planar.cov[0], [[1e-4, 1e-5, 0.0], [1e-5, 2e-4, 0.0], [0.0, 0.0, 0.0]]
    )
    np.testing.assert_allclose(planar.cov[1], np.diag([0.0, 1e-4, 1e-5]))
    assert planar.reasons == [
        "1 with an all-zero covariance",
        "1 with a covariance that is not positive semi-definite",
    ]


# -- NavSatFix ---------------------------------------------------------------------------


def gps_stream(kit: Kit, ros1: bool, east_north: list[tuple[float, float]], k: list[int]) -> Stream:
    ros = kit.ros(ros1)
    t = times(100)
    msgs = []
    for (east, north), i in zip(east_north, k, strict=True):
        lat, lon = geodetic_offset(LAT0, LON0, east, north)
        cov9 = [0.04, 0.01, 0.0, 0.01, 0.09, 0.0, 0.0, 0.0, 0.25]
        msgs.append((t[i], ros.nav_sat_fix(t[i], lat, lon, ALT0, cov9, cov_type=3)))
    return ("/gps/fix", NAV_SAT_FIX, msgs)


@pytest.mark.parametrize("fmt", FORMATS)
def test_nav_sat_fix_becomes_east_north_at_the_first_fix(kit: Kit, fmt: str) -> None:
    ros = kit.ros(fmt == "ros1")
    offsets = [(0.0, 0.0), (30.0, 0.0), (0.0, -40.0), (25.0, 60.0)]
    streams = [joint_stream(ros, 100), gps_stream(kit, fmt == "ros1", offsets, [0, 30, 60, 90])]
    log = read_log(kit.write("gps", fmt, streams, ros))  # the one reference candidate
    fixes = log.fixes
    # The first-order offsets leave out terms of order d^2 / R (earth curvature, meridian
    # convergence): about 2 mm at d = 65 m, against offsets of tens of metres.
    d_max = max(math.hypot(e, n) for e, n in offsets)
    np.testing.assert_allclose(fixes.pose[:, :2], offsets, rtol=0, atol=3 * d_max**2 / A_WGS84)
    assert np.all(np.isnan(fixes.pose[:, 2]))
    np.testing.assert_array_equal(fixes.known, np.tile([True, True, False], (4, 1)))
    assert fixes.has_cov.all()
    np.testing.assert_allclose(
        fixes.cov[0], [[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.0]]
    )
    assert any(
        "/gps/fix is sensor_msgs/NavSatFix: positions as east/north [m] in the local tangent"
        " plane (WGS84) at the first fix (45.4642000 deg, 9.1900000 deg, 122.00 m); heading"
        " unknown" in n
        for n in log.notes
    )


def test_nav_sat_fix_covariance_types_and_no_fix(kit: Kit) -> None:
    ros = kit.ros(False)
    t = times(60)
    cov9 = [0.04, 0.01, 0.0, 0.01, 0.09, 0.0, 0.0, 0.0, 0.25]
    msgs = [
        (t[0], ros.nav_sat_fix(t[0], LAT0, LON0, ALT0, cov9, cov_type=1)),  # approximated: full
        (t[10], ros.nav_sat_fix(t[10], LAT0, LON0, ALT0, cov9, cov_type=2)),  # diagonal only
        (t[20], ros.nav_sat_fix(t[20], LAT0, LON0, ALT0, cov9, cov_type=0)),  # unknown
        (t[30], ros.nav_sat_fix(t[30], math.nan, math.nan, ALT0, cov9, status=-1)),  # no fix
        (t[40], ros.nav_sat_fix(t[40], LAT0, LON0, math.nan, cov9, cov_type=3)),  # no altitude
    ]
    streams = [joint_stream(ros, 60), ("/fix", NAV_SAT_FIX, msgs)]
    log = read_log(kit.write("types", "sqlite3", streams, ros))
    fixes = log.fixes
    assert len(fixes) == 4
    np.testing.assert_allclose(fixes.cov[0, :2, :2], [[0.04, 0.01], [0.01, 0.09]])
    np.testing.assert_allclose(fixes.cov[1, :2, :2], [[0.04, 0.0], [0.0, 0.09]])
    np.testing.assert_array_equal(fixes.has_cov, [True, True, False, True])
    assert np.all(np.isfinite(fixes.pose[:, :2]))
    assert any("1 of 5 NavSatFix messages have no fix (status NO_FIX" in n for n in log.notes)
    assert any("1 of 4 fixes have position_covariance_type UNKNOWN" in n for n in log.notes)


def test_nav_sat_fix_twin_of_a_pose_reference_without_heading(kit: Kit) -> None:
    ros = kit.ros(False)
    offsets = [(0.0, 0.0), (3.0, 1.0), (6.0, -2.0)]
    gps = read_log(
        kit.write(
            "g", "mcap", [joint_stream(ros, 100), gps_stream(kit, False, offsets, [5, 50, 95])]
        )
    ).fixes
    t = times(100)
    poses = [
        (t[k], ros.pose_cov_stamped(t[k], e, n, 0.0, cov36(0.04, 0.09, 1e6, 0.01)))
        for (e, n), k in zip(offsets, [5, 50, 95], strict=True)
    ]
    streams = [
        joint_stream(ros, 100),
        ("/pose", "geometry_msgs/msg/PoseWithCovarianceStamped", poses),
    ]
    pose = read_log(kit.write("p", "mcap", streams, ros)).fixes
    np.testing.assert_array_equal(gps.t_s, pose.t_s)
    np.testing.assert_array_equal(gps.known, pose.known)
    np.testing.assert_allclose(gps.pose[:, :2], pose.pose[:, :2], rtol=0, atol=1e-3)
    np.testing.assert_allclose(gps.cov, pose.cov, rtol=1e-12)


# -- TF ----------------------------------------------------------------------------------


def tf_streams(kit: Kit, ros1: bool, n: int = 100) -> list[Stream]:
    """world -> odom (a slow correction), odom -> base_link at every step, a static laser."""
    ros = kit.ros(ros1)
    t = times(n)
    dynamic = []
    for i, ti in enumerate(t):
        transforms = [ros.transform(ti, "odom", "base_link", 0.01 * i, 0.0, 0.002 * i)]
        if i % 10 == 0:
            transforms.append(ros.transform(ti, "world", "odom", 1.0, 2.0, math.pi / 2))
        dynamic.append((ti, ros.tf_message(transforms)))
    static = [(t[0], ros.tf_message([ros.transform(t[0], "base_link", "laser", 0.2, 0.0, 0.0)]))]
    return [("/tf", TF_MESSAGE, dynamic), ("/tf_static", TF_MESSAGE, static)]


@pytest.mark.parametrize("fmt", FORMATS)
def test_tf_reference_frame_chain(kit: Kit, fmt: str) -> None:
    ros = kit.ros(fmt == "ros1")
    streams = [joint_stream(ros, 100), *tf_streams(kit, fmt == "ros1")]
    path = kit.write("tf", fmt, streams, ros)
    assert len(read_log(path).fixes) == 0  # TF is never guessed
    report = read_bag(path, ReadOptions(reference_frame=("world", "laser")))
    fixes = report.log.fixes
    # world -> odom is stamped every 10th step: 91 base_link stamps lie within 0..90.
    assert len(fixes) == 91
    i = np.arange(91)
    yaw = 0.002 * i
    # odom -> base_link (0.01 i, 0), yaw 0.002 i; laser 0.2 m ahead; odom at (1, 2) facing +y.
    x_odom = 0.01 * i + 0.2 * np.cos(yaw)
    y_odom = 0.2 * np.sin(yaw)
    np.testing.assert_allclose(fixes.pose[:, 0], 1.0 - y_odom, atol=1e-12)
    np.testing.assert_allclose(fixes.pose[:, 1], 2.0 + x_odom, atol=1e-12)
    np.testing.assert_allclose(fixes.pose[:, 2], math.pi / 2 + yaw, atol=1e-12)
    assert not fixes.has_cov.any()
    notes = report.log.notes
    assert any("reference TF world -> odom -> base_link -> laser" in n and "no covariance" in n
               for n in notes)  # fmt: skip
    assert any("9 stamps lie outside another moving link's samples" in n for n in notes)
    assert report.selection.reference is not None
    assert report.selection.reference.flags == "--reference-frame world:laser"


def test_tf_reference_replays_as_its_pose_twin(kit: Kit) -> None:
    log = kit.sample_log()
    no_cov = Fixes(log.fixes.t_s, log.fixes.pose, np.zeros((3, 3, 3)), np.zeros(3, dtype=bool))
    twin = read_log(
        write_bag(Log("twin", log.wheels, no_cov), kit.tmp_path / "t.mcap", "mcap", "jointstate",
                  kit.n0)
    )  # fmt: skip
    ros = kit.ros(False)
    scale = 2 * math.pi / kit.n0
    enc_t = [round(t * 1e9) for t in held(log).t_s]
    joints = [
        (ti, ros.joint_state(ti, ["left_wheel", "right_wheel"], [lt * scale, rt * scale]))
        for ti, lt, rt in zip(
            enc_t, twin_counts(log, "left"), twin_counts(log, "right"), strict=True
        )
    ]
    tf = [
        (ti, ros.tf_message([ros.transform(ti, "mocap", "robot", *log.fixes.pose[k])]))
        for k, ti in enumerate(round(t * 1e9) for t in log.fixes.t_s)
    ]
    streams: list[Stream] = [("/joint_states", JOINT_STATE, joints), ("/tf", TF_MESSAGE, tf)]
    ours = read_log(
        kit.write("mocap", "mcap", streams, ros), ReadOptions(reference_frame=("mocap", "robot"))
    )
    np.testing.assert_allclose(ours.fixes.pose, log.fixes.pose, rtol=0, atol=1e-12)
    params = load_params(kit.params())
    a = replay(ours, params, at_times=ours.fixes.t_s)
    b = replay(twin, params, at_times=twin.fixes.t_s)
    np.testing.assert_allclose(a.at.pose, b.at.pose, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a.at.cov, b.at.cov, rtol=1e-12, atol=1e-18)


def twin_counts(log: Log, side: str) -> list[float]:
    return [float(v) for v in getattr(log.wheels, side)]


def test_tf_reference_errors(kit: Kit) -> None:
    ros = kit.ros(False)
    path = kit.write("tf", "mcap", [joint_stream(ros, 100), *tf_streams(kit, False)], ros)
    with pytest.raises(LogFormatError) as excinfo:
        read_log(path, ReadOptions(reference_frame=("world", "gripper")))
    line = error_line(excinfo)
    assert "--reference-frame world:gripper: no TF frame 'gripper'" in line
    assert "(frames: base_link, laser, odom, world)" in line
    with pytest.raises(LogFormatError, match="name the frames of the reference with"):
        read_log(path, ReadOptions(reference_topic="/tf"))
    plain = kit.write("plain", "mcap", [joint_stream(ros, 10)], ros)
    with pytest.raises(TopicNotFoundError, match="needs tf2_msgs/TFMessage topics"):
        read_log(plain, ReadOptions(reference_frame=("world", "base_link")))


def test_tf_time_header_uses_each_transform_stamp(kit: Kit) -> None:
    ros = kit.ros(False)
    t = times(50)
    tf = [
        (ti, ros.tf_message([ros.transform(ti - 20_000_000, "world", "base_link", 0.1 * i, 0, 0)]))
        for i, ti in enumerate(t)
    ]  # each transform stamped 20 ms before it was recorded
    path = kit.write("late", "mcap", [joint_stream(ros, 50), ("/tf", TF_MESSAGE, tf)], ros)
    frames = ("world", "base_link")
    by_log = read_log(path, ReadOptions(reference_frame=frames)).fixes
    by_header = read_log(path, ReadOptions(reference_frame=frames, time=TimeSource.HEADER)).fixes
    np.testing.assert_allclose(by_log.pose[:, 0], 0.1 * np.arange(50), atol=1e-12)
    # Stamped 20 ms (two steps) early: the first two fall before the encoder data.
    np.testing.assert_allclose(by_header.t_s, by_log.t_s[:48], rtol=0, atol=1e-9)
    np.testing.assert_allclose(by_header.pose[:, 0], 0.1 * np.arange(2, 50), atol=1e-12)
