"""Every file in tests/data is read correctly or refused with one clear line.

The files are real logs written by other tools, copied unchanged from their public
repositories (tests/data/README.md). Expected counts and values come from each
folder's README.txt. The files are read in place and never written; a new file there
fails ``test_every_file_is_classified`` until it is given an expectation here.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from odocov.errors import LogFormatError, OdocovError
from odocov.io import LogKind, ReadOptions, detect_kind, find_logs, read_log
from odocov.io.bag.decode import ReadReport, read_bag
from odocov.io.bag.source import BagSource
from odocov.io.bag.summary import inspect_log
from odocov.io.options import TimeSource
from odocov.log import OdometryTrack, WheelUnit
from odocov.params import RobotParams
from odocov.wheels import encoder_counts
from tests.io.bags import held, samples

REALDATA = Path(__file__).resolve().parents[2] / "tests" / "data"

RB2 = "rosbag2_test_resources"
JS = "rosbagjs_fixtures"
RS = "rosbags_rs_testbags"
RL = "robot_localization_test_bags"

#: Logs odocov reads: relative path -> {topic: message count}, total messages.
READ: dict[str, tuple[dict[str, int], int]] = {
    f"{RL}/test1.bag": (
        {"/husky_velocity_controller/odom": 3952, "/fix": 989, "/imu/data": 11865},
        16806,
    ),
    f"{RL}/test2.bag": ({"/jackal_velocity_controller/odom": 3060, "/imu/data": 3061}, 6121),
    f"{RB2}/rolling_mcap_talker": ({"/topic": 10, "/rosout": 10, "/parameter_events": 0}, 20),
    f"{RB2}/rolling_mcap_talker/talker.mcap": ({"/topic": 10, "/rosout": 10}, 20),
    f"{RB2}/rolling_sqlite3_talker": ({"/topic": 10, "/rosout": 10, "/parameter_events": 0}, 20),
    f"{RB2}/rolling_sqlite3_talker/talker.db3": ({"/topic": 10, "/rosout": 10}, 20),
    f"{RB2}/humble_sqlite3_talker": ({"/topic": 10, "/rosout": 10, "/parameter_events": 0}, 20),
    f"{RB2}/humble_sqlite3_talker/talker.db3": ({"/topic": 10, "/rosout": 10}, 20),
    f"{RB2}/rolling_mcap_cdr_test": ({"/test_topic": 3, "/array_topic": 4}, 7),
    f"{RB2}/rolling_mcap_cdr_test/cdr_test_0.mcap": ({"/test_topic": 3, "/array_topic": 4}, 7),
    f"{RB2}/rolling_sqlite3_cdr_test": ({"/test_topic": 3, "/array_topic": 4}, 7),
    f"{RB2}/rolling_sqlite3_cdr_test/cdr_test_0.db3": ({"/test_topic": 3, "/array_topic": 4}, 7),
    f"{RB2}/foxy_sqlite3_cdr_test": ({"/test_topic": 3, "/array_topic": 4}, 7),
    f"{RB2}/foxy_sqlite3_cdr_test/cdr_test_0.db3": ({"/test_topic": 3, "/array_topic": 4}, 7),
    f"{RB2}/rolling_mcap_wbag_split": ({"AAA": 804, "HHH": 726}, 6074),
    **{
        f"{RB2}/rolling_mcap_wbag_split/wbag_{i}.mcap": ({}, n)
        for i, n in enumerate((1246, 1240, 1240, 1240, 1108))
    },
    f"{RB2}/rolling_mcap_seek": ({"topic1": 5}, 5),
    f"{RB2}/rolling_mcap_seek/test_bag_for_seek_0.mcap": ({"topic1": 5}, 5),
    f"{RB2}/rolling_mcap_services": (
        {"/test_service1/_service_event": 4, "/test_topic1": 1, "/events/write_split": 0},
        10,
    ),
    f"{RB2}/rolling_mcap_services/bag_with_topics_and_service_events.mcap": (
        {"/test_topic2": 1},
        10,
    ),
    f"{RB2}/rolling_mcap_reindex_nometa": ({"/chatter": 1324 + 1324 + 529}, 3177),
    **{
        f"{RB2}/rolling_mcap_reindex_nometa/multiple_files_{i}.mcap": ({"/chatter": n}, n)
        for i, n in enumerate((1324, 1324, 529))
    },
    f"{RB2}/rolling_cpp_single/only_topics.mcap": ({"/parameter_events": 7}, 7),
    f"{RB2}/rolling_cpp_single/topics_and_services.db3": ({"/parameter_events": 7}, 13),
    f"{JS}/example.bag": ({"/turtle1/pose": 1344, "/turtle2/pose": 1344}, 8647),
    f"{JS}/example-bz2.bag": ({"/turtle1/pose": 1344, "/turtle2/pose": 1344}, 8647),
    f"{JS}/example-lz4.bag": ({"/turtle1/pose": 1344, "/turtle2/pose": 1344}, 8647),
    f"{JS}/example-unsorted-chunks.bag": ({"foo": 3}, 3),
    f"{JS}/no-messages.bag": ({}, 0),
    f"{RS}/test_bag_mcap": (
        {"/test/sensor_msgs/joint_state": 2, "/test/nav_msgs/odometry": 2},
        188,
    ),
    f"{RS}/test_bag_mcap/test_bag_mcap.mcap": ({"/test/sensor_msgs/joint_state": 2}, 188),
    f"{RS}/test_bag_sqlite3": ({"/test/sensor_msgs/joint_state": 2}, 188),
    f"{RS}/test_bag_sqlite3/test_bag_sqlite3.db3": ({"/test/sensor_msgs/joint_state": 2}, 188),
}

#: Paths refused, with a phrase of the one-line message.
REFUSED: dict[str, str] = {
    f"{JS}/empty-file.bag": "empty file (0 bytes)",
    f"{RB2}/rolling_cpp_single": "both .mcap and .db3 files and no metadata.yaml",
    "librsf_labyrinth_indoor_uwb": "not a log directory",
    RL: "not a log directory",
    RB2: "not a log directory",
    JS: "not a log directory",
    RS: "not a log directory",
}


def all_paths() -> list[str]:
    return sorted(str(p.relative_to(REALDATA)) for p in REALDATA.rglob("*"))


def is_refused_by_name(rel: str) -> bool:
    """Files that are not logs at all: text, licences, metadata, sqlite side files."""
    return Path(rel).suffix.lower() not in (".bag", ".mcap", ".db3", "") or (
        (REALDATA / rel).is_file() and Path(rel).suffix == ""
    )


@pytest.mark.parametrize("rel", all_paths())
def test_every_file_is_classified(rel: str) -> None:
    assert rel in READ or rel in REFUSED or is_refused_by_name(rel), f"no expectation for {rel}"


@pytest.mark.parametrize("rel", sorted(READ))
def test_read_counts(rel: str) -> None:
    counts, total = READ[rel]
    info = inspect_log(REALDATA / rel)
    assert info.message_count == total
    by_name = {t.name: t for t in info.topics}
    for topic, count in counts.items():
        assert by_name[topic].count == count, topic
    if total:
        with BagSource(REALDATA / rel) as bag:  # the messages are really there
            for topic, count in counts.items():
                assert sum(len(b) for b in bag.batches(topic)) == count, topic


@pytest.mark.parametrize(
    "rel", sorted(set(REFUSED) | {p for p in all_paths() if is_refused_by_name(p)})
)
def test_refused_with_one_line(rel: str) -> None:
    with pytest.raises(OdocovError) as excinfo:
        read_log(REALDATA / rel)
    text = str(excinfo.value)
    assert "\n" not in text
    assert str(REALDATA / rel) in text
    if rel in REFUSED:
        assert REFUSED[rel] in text
    else:
        assert "unknown log format" in text or "not a log directory" in text


#: Clearpath's nominal Husky (README.txt); n0 is arbitrary here, the counts are derived.
HUSKY = RobotParams(
    counts_per_revolution=1000.0, right_wheel_radius_m=0.165, left_wheel_radius_m=0.165,
    wheelbase_m=0.555,
)  # fmt: skip

FloatArray = npt.NDArray[np.float64]


def odometry_track(
    rel: str, topic: str, time: TimeSource = TimeSource.LOG
) -> tuple[ReadReport, FloatArray, FloatArray]:
    """The read report, and each step's travel ds [m] and turn d theta [rad] from its counts."""
    report = read_bag(REALDATA / rel, ReadOptions(odometry_topic=topic, time=time))
    assert isinstance(report.log.wheels, OdometryTrack)
    enc = encoder_counts(report.log.wheels, HUSKY)
    metres = 2 * math.pi * 0.165 / 1000.0
    s_right, s_left = np.diff(enc.right) * metres, np.diff(enc.left) * metres
    return report, (s_right + s_left) / 2, (s_right - s_left) / 0.555


def test_husky_wheel_odometry() -> None:
    """test1.bag: 3952 odometry messages over 395.3 s, a 359 m path (README)."""
    report, ds, _ = odometry_track(f"{RL}/test1.bag", "/husky_velocity_controller/odom")
    log = report.log
    assert len(log.wheels) == 3952
    assert held(log).t_s[-1] - held(log).t_s[0] == pytest.approx(395.3, abs=0.05)
    assert np.sum(np.abs(ds)) == pytest.approx(359.0, rel=0.01)
    assert "encoder counts derived from nav_msgs/Odometry" in log.notes[0]
    assert len(log.fixes) == 989  # the GPS on /fix, the one reference candidate
    assert report.stats["/husky_velocity_controller/odom"].slow == 0
    with BagSource(REALDATA / RL / "test1.bag") as bag:
        first = bag.first_message("/husky_velocity_controller/odom")
    assert first.pose.pose.position.x == pytest.approx(8.25, abs=0.005)  # type: ignore[attr-defined]
    assert first.pose.pose.position.y == pytest.approx(-0.30, abs=0.005)  # type: ignore[attr-defined]
    with pytest.raises(LogFormatError, match="--odometry-topic /husky_velocity_controller/odom"):
        read_log(REALDATA / RL / "test1.bag")


def test_husky_gps_fixes() -> None:
    """test1.bag /fix: 989 NavSatFix, sigma 0.9 m, 13.4 m from start to end, 394 m path (README)."""
    log = read_log(
        REALDATA / RL / "test1.bag",
        ReadOptions(odometry_topic="/husky_velocity_controller/odom", reference_topic="/fix"),
    )
    fixes = log.fixes
    assert len(fixes) == 989
    np.testing.assert_array_equal(fixes.known, np.tile([True, True, False], (989, 1)))
    assert np.all(np.isnan(fixes.pose[:, 2]))
    np.testing.assert_array_equal(fixes.pose[0, :2], [0.0, 0.0])  # ENU at the first fix
    assert fixes.has_cov.all()
    np.testing.assert_allclose(fixes.cov[0], np.diag([0.81, 0.81, 0.0]))
    assert float(np.hypot(*fixes.pose[-1, :2])) == pytest.approx(13.4, abs=0.1)
    path = np.sum(np.hypot(*np.diff(fixes.pose[:, :2], axis=0).T))
    assert float(path) == pytest.approx(394.0, rel=0.01)
    assert any("NavSatFix" in n and "42.3758120 deg, -71.1473947 deg" in n for n in log.notes)


def test_jackal_spins_about_2044_degrees() -> None:
    """test2.bag: 61.2 s, the yaw reaches about 2044 deg (README)."""
    report, _, dtheta = odometry_track(
        f"{RL}/test2.bag", "/jackal_velocity_controller/odom", time=TimeSource.HEADER
    )
    assert len(report.log.wheels) == 3060
    assert math.degrees(np.sum(dtheta)) == pytest.approx(2044.0, abs=10.0)
    # Log time has repeated stamps: the last of each group is used, with a note.
    report, _, dtheta = odometry_track(f"{RL}/test2.bag", "/jackal_velocity_controller/odom")
    assert len(report.log.wheels) < 3060
    assert any("--time header" in n for n in report.log.notes)
    assert math.degrees(np.sum(dtheta)) == pytest.approx(2044.0, abs=10.0)


def test_talker_topic_ids_differ_between_metadata_and_storage() -> None:
    for name in ("rolling_mcap_talker", "rolling_sqlite3_talker", "humble_sqlite3_talker"):
        with BagSource(REALDATA / RB2 / name) as bag:
            decode = bag.deserializer("std_msgs/msg/String")
            batches = list(bag.batches("/topic"))
            texts = [decode(b.message(i)).data for b in batches for i in range(len(b))]  # type: ignore[attr-defined]
        assert texts == [f"Hello, world! {i}" for i in range(10)], name


@pytest.mark.parametrize("name", ["test_bag_mcap", "test_bag_sqlite3"])
def test_rosbags_rs_joint_state_and_odometry(name: str) -> None:
    """JointState joint1..3 at [0.1, 0.2, 0.3] rad, Odometry at (1, 2, 0); no Statistics record."""
    path = REALDATA / RS / name
    info = inspect_log(path)
    assert len(info.topics) == 94
    assert info.selection.encoder is None  # joint1..3: no left/right wheel
    assert "--left-joint" in info.selection.encoder_problem
    log = read_log(
        path,
        ReadOptions(
            encoder_topic="/test/sensor_msgs/joint_state", left_joint="joint1",
            right_joint="joint3", reference_topic="/test/nav_msgs/odometry",
        ),
    )  # fmt: skip
    assert samples(log).unit is WheelUnit.RADIANS
    np.testing.assert_allclose(samples(log).left, [0.1, 0.1])
    np.testing.assert_allclose(samples(log).right, [0.3, 0.3])
    np.testing.assert_allclose(log.fixes.pose[0], [1.0, 2.0, 0.0])


@pytest.mark.parametrize("name", ["test_bag_mcap", "test_bag_sqlite3"])
def test_rosbags_rs_nav_sat_fix_and_tf_references(name: str) -> None:
    """NavSatFix at (37.7749, -122.4194, 100 m), all-ones covariance (APPROXIMATED); a TF
    test_frame -> child_frame at (1, 2, 3) with no rotation. The second of each lies after the
    last JointState message."""
    path = REALDATA / RS / name
    joints = ReadOptions(
        encoder_topic="/test/sensor_msgs/joint_state", left_joint="joint1", right_joint="joint3"
    )
    gps = read_log(path, replace(joints, reference_topic="/test/sensor_msgs/nav_sat_fix"))
    np.testing.assert_array_equal(gps.fixes.pose[:, :2], [[0.0, 0.0]])
    np.testing.assert_array_equal(gps.fixes.known, [[True, True, False]])
    np.testing.assert_array_equal(gps.fixes.cov[0], [[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0] * 3])
    assert any("(37.7749000 deg, -122.4194000 deg, 100.00 m)" in n for n in gps.notes)
    tf = read_log(
        path,
        replace(
            joints, reference_topic="/test/tf2_msgs/tf_message",
            reference_frame=("test_frame", "child_frame"),
        ),
    )  # fmt: skip
    np.testing.assert_array_equal(tf.fixes.pose, [[1.0, 2.0, 0.0]])
    assert not tf.fixes.has_cov.any()
    assert any("1 of 2 fixes lie outside the encoder data" in n for n in tf.notes)


def test_turtlesim_pose_is_equal_in_all_three_compressions() -> None:
    """example.bag, -bz2 and -lz4 hold the same 1344 turtlesim/Pose messages per turtle."""
    results = []
    for name in ("example.bag", "example-bz2.bag", "example-lz4.bag"):
        report = read_bag(
            REALDATA / JS / name,
            ReadOptions(encoder_topic="/turtle1/color_sensor", left_field="r", right_field="g"),
        )
        results.append(samples(report.log))
        assert report.stats["/turtle1/color_sensor"].slow == 0
    for other in results[1:]:
        np.testing.assert_array_equal(other.t_s, results[0].t_s)
        np.testing.assert_array_equal(other.left, results[0].left)
    with BagSource(REALDATA / JS / "example.bag") as bag:
        pose = bag.first_message("/turtle1/pose")
    assert 0.0 <= pose.x <= 11.1 and 0.0 <= pose.y <= 11.1  # type: ignore[attr-defined]


def test_unsorted_chunks_come_out_in_time_order() -> None:
    with BagSource(REALDATA / JS / "example-unsorted-chunks.bag") as bag:
        decode = bag.deserializer("std_msgs/msg/String")
        rows: list[tuple[int, Any]] = [
            (int(b.t_ns[i]), decode(b.message(i)))
            for b in bag.batches("foo")
            for i in range(len(b))
        ]
    assert [message.data for _, message in sorted(rows, key=lambda r: r[0])] == ["1", "2", "3"]


def test_no_messages_bag() -> None:
    info = inspect_log(REALDATA / JS / "no-messages.bag")
    assert info.message_count == 0 and info.topics == ()
    with pytest.raises(LogFormatError, match="holds no messages"):
        read_log(REALDATA / JS / "no-messages.bag")


def test_service_event_definitions_do_not_make_the_bag_unreadable() -> None:
    info = inspect_log(REALDATA / RB2 / "rolling_mcap_services")
    assert any("test_msgs/srv/BasicTypes_Event" in n for n in info.notes)
    with BagSource(REALDATA / RB2 / "rolling_mcap_services") as bag:
        message = bag.first_message("/test_topic1")
    assert message is not None


def test_split_bag_without_metadata_is_one_bag() -> None:
    info = inspect_log(REALDATA / RB2 / "rolling_mcap_reindex_nometa")
    assert len(info.files) == 3
    assert any("split bag" in n for n in info.notes)


@pytest.mark.parametrize("name", ["rolling_mcap_wbag_split", "rolling_mcap_reindex_nometa"])
def test_split_bags_are_one_log_to_read_and_to_search(name: str) -> None:
    path = REALDATA / RB2 / name
    assert detect_kind(path) is LogKind.ROS2
    assert find_logs([path]) == [path]
    found = find_logs([REALDATA / RB2])
    assert path in found
    assert not any(isinstance(p, Path) and p.parent == path for p in found)
