"""The numpy field decoder against rosbags' own deserialisation (CDR and ROS 1)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odocov.io.bag import fastdecode
from odocov.io.bag.fastdecode import (
    MAX_TEMPLATES,
    Decoder,
    FieldPlan,
    LayoutError,
    RawBatch,
    get_path,
    layout_of,
    leaf_type,
    split_path,
)

JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"


def serialize(ros: Any, message: Any, msgtype: str) -> bytes:
    if ros.ros1:
        return bytes(ros.store.serialize_ros1(message, msgtype))
    return bytes(ros.store.serialize_cdr(message, msgtype))


def deserializer(ros: Any, msgtype: str) -> Any:
    if ros.ros1:
        return lambda data: ros.store.deserialize_ros1(data, msgtype)
    return lambda data: ros.store.deserialize_cdr(data, msgtype)


def joint_plan(ros: Any) -> FieldPlan:
    def indices(message: Any) -> tuple[int, int]:
        names = list(message.name)
        return names.index("left_wheel"), names.index("right_wheel")

    def resolve(message: Any) -> tuple[list[str], list[str]]:
        i, j = indices(message)
        return [f"position[{i}]", f"position[{j}]", "header.stamp.sec"], ["name"]

    def slow(message: Any) -> list[Any]:
        i, j = indices(message)
        return [message.position[i], message.position[j], message.header.stamp.sec]

    return FieldPlan(
        JOINT_STATE, ros.store.fielddefs, not ros.ros1, 3, deserializer(ros, JOINT_STATE),
        resolve, slow,
    )  # fmt: skip


def plain_plan(ros: Any, msgtype: str, paths: list[str]) -> FieldPlan:
    return FieldPlan(
        msgtype, ros.store.fielddefs, not ros.ros1, len(paths), deserializer(ros, msgtype),
        lambda _m: (list(paths), []), lambda m: [get_path(m, p) for p in paths],
    )  # fmt: skip


joint_names = st.lists(
    st.text(alphabet="abcdefgh_", min_size=1, max_size=12), min_size=0, max_size=3, unique=True
)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(
    ros1=st.booleans(),
    frames=st.lists(
        st.sampled_from(["", "b", "base_link", "odom_frame_long"]), min_size=1, max_size=40
    ),
    extra=st.lists(joint_names, min_size=1, max_size=40),
    swap=st.lists(st.booleans(), min_size=1, max_size=40),
    velocity=st.lists(st.booleans(), min_size=1, max_size=40),
    seed=st.integers(0, 2**16),
)
def test_joint_state_fast_equals_deserialise(
    kit_ros: Any, ros1: bool, frames: list[str], extra: list[list[str]], swap: list[bool],
    velocity: list[bool], seed: int,
) -> None:  # fmt: skip
    ros = kit_ros(ros1)
    rng = np.random.default_rng(seed)
    n = len(frames)
    raws = []
    for i in range(n):
        names = ["left_wheel", "right_wheel"] + [
            x for x in extra[i % len(extra)] if "wheel" not in x
        ]
        if swap[i % len(swap)]:
            names = names[::-1]
        header = ros.header(1_000_000_000 * i + 7, frames[i])
        positions = rng.normal(size=len(names))
        message = ros.types[JOINT_STATE](
            header=header, name=names, position=positions,
            velocity=np.ones(len(names)) if velocity[i % len(velocity)] else np.zeros(0),
            effort=np.zeros(0),
        )  # fmt: skip
        raws.append(serialize(ros, message, JOINT_STATE))
    plan = joint_plan(ros)
    batch = RawBatch.from_messages(list(range(n)), raws)
    decoder = Decoder(plan, [np.float64, np.float64, np.int64], capacity=4)
    decoder.add(batch)
    _, columns = decoder.result()
    expected = np.array([plan.slow(plan.deserialize(r)) for r in raws], dtype=object)
    for k in range(3):
        np.testing.assert_array_equal(columns[k], expected[:, k].astype(columns[k].dtype))
    assert decoder.stats.fast + decoder.stats.slow == n


@pytest.mark.parametrize("ros1", [False, True])
def test_odometry_fields(kit_ros: Any, ros1: bool) -> None:
    ros = kit_ros(ros1)
    paths = ["pose.pose.position.x", "pose.pose.orientation.w", "pose.covariance[35]",
             "header.stamp.nanosec"]  # fmt: skip
    raws = []
    for i in range(20):
        cov = np.arange(36, dtype=float) * (i + 1)
        message = ros.odometry(123_000_000 * i, float(i), 2.0 * i, 0.1 * i, cov)
        message.child_frame_id = "base_link" if i % 3 else "b"
        raws.append(serialize(ros, message, ODOMETRY))
    plan = plain_plan(ros, ODOMETRY, paths)
    decoder = Decoder(plan, [np.float64, np.float64, np.float64, np.int64], 20)
    decoder.add(RawBatch.from_messages(list(range(20)), raws))
    _, columns = decoder.result()
    for k, path in enumerate(paths):
        expected = [get_path(plan.deserialize(r), path) for r in raws]
        np.testing.assert_array_equal(columns[k], expected)
    assert decoder.stats.slow == 0
    assert len(decoder.layouts) == 2  # two child frame id lengths, two templates


def test_big_endian_cdr_goes_through_its_own_template(kit_ros: Any) -> None:
    ros = kit_ros(False)
    message = ros.integer("std_msgs/msg/Int32", -5)
    little = serialize(ros, message, "std_msgs/msg/Int32")
    big = b"\x00\x00\x00\x00" + (-5).to_bytes(4, "big", signed=True)
    plan = plain_plan(ros, "std_msgs/msg/Int32", ["data"])
    decoder = Decoder(plan, [np.int64], 2)
    decoder.add(RawBatch.from_messages([0, 1], [little, big]))
    _, (values,) = decoder.result()
    np.testing.assert_array_equal(values, [-5, -5])


def test_unfit_messages_fall_back_to_deserialisation(kit_ros: Any) -> None:
    """Many different layouts: a few templates, the rest deserialised, same values."""
    ros = kit_ros(False)
    raws = []
    for i in range(3 * MAX_TEMPLATES + 3):
        frame = "x" * (4 * i)  # a new frame id length (4 apart: not hidden by padding) each time
        raws.append(serialize(ros, ros.odometry(i, float(i), 0.0, 0.0), ODOMETRY))
        message = ros.odometry(i, float(i), 0.0, 0.0)
        message.header.frame_id = frame
        raws[-1] = serialize(ros, message, ODOMETRY)
    plan = plain_plan(ros, ODOMETRY, ["pose.pose.position.x"])
    decoder = Decoder(plan, [np.float64], 1)
    decoder.add(RawBatch.from_messages(list(range(len(raws))), raws))
    _, (x,) = decoder.result()
    np.testing.assert_array_equal(x, np.arange(len(raws), dtype=float))
    assert decoder.stats.slow > 0
    assert len(decoder.layouts) <= MAX_TEMPLATES + 1


@pytest.mark.parametrize("ros1", [False, True])
def test_a_large_batch_is_decoded_in_slices_with_the_same_values(
    kit_ros: Any, ros1: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A batch above DECODE_BYTES goes in slices of the same bytes: the values, their
    order and the fast/slow counts are those of the batch decoded whole; the messages
    that fit no template (a new frame length every 25th) are deserialised in any slice."""
    ros = kit_ros(ros1)
    raws = []
    for i in range(1000):
        message = ros.odometry(i, float(i), -float(i), 0.0)
        message.header.frame_id = "odom" + "x" * (4 * (i // 25) if i % 25 == 24 else 0)
        raws.append(serialize(ros, message, ODOMETRY))
    batch = RawBatch.from_messages([10 * i for i in range(len(raws))], raws)
    plan = plain_plan(ros, ODOMETRY, ["pose.pose.position.x", "pose.pose.position.y"])

    def decoded() -> tuple[Any, list[Any], Any, int]:
        decoder = Decoder(plan, [np.float64, np.float64], 16)
        calls: list[int] = []
        real = decoder._add

        def spy(part: RawBatch) -> None:
            calls.append(len(part))
            real(part)

        monkeypatch.setattr(decoder, "_add", spy)
        decoder.add(batch)
        t_ns, columns = decoder.result()
        return t_ns, columns, decoder.stats, len(calls)

    t_whole, whole, stats_whole, slices = decoded()
    assert slices == 1
    monkeypatch.setattr(fastdecode, "DECODE_BYTES", 64 * len(raws[0]))
    t_cut, cut, stats_cut, slices = decoded()
    assert slices >= 10
    np.testing.assert_array_equal(t_cut, t_whole)
    np.testing.assert_array_equal(cut[0], np.arange(1000.0))
    np.testing.assert_array_equal(cut[1], -np.arange(1000.0))
    for a, b in zip(cut, whole, strict=True):
        np.testing.assert_array_equal(a, b)
    assert stats_cut.fast + stats_cut.slow == 1000 and stats_cut.slow > 0
    assert stats_cut.fast == stats_whole.fast


def test_custom_message_leaf_types(kit_ros: Any) -> None:
    ros = kit_ros(False)
    defs = ros.store.fielddefs
    assert leaf_type(defs, "turtlebot3_msgs/msg/SensorState", "left_encoder") == "int32"
    assert leaf_type(defs, ODOMETRY, "pose.covariance[3]") == "float64"
    with pytest.raises(LayoutError, match="has no field"):
        leaf_type(defs, "turtlebot3_msgs/msg/SensorState", "left_ticks")
    with pytest.raises(LayoutError, match="give an index"):
        leaf_type(defs, ODOMETRY, "pose.covariance")
    with pytest.raises(LayoutError, match="not a number"):
        leaf_type(defs, ODOMETRY, "child_frame_id")


def test_layout_of_rejects_truncated_template(kit_ros: Any) -> None:
    ros = kit_ros(False)
    raw = serialize(ros, ros.odometry(0, 1.0, 2.0, 0.0), ODOMETRY)
    with pytest.raises(LayoutError):
        layout_of(ros.store.fielddefs, ODOMETRY, raw[:30], True, ["pose.pose.position.x"])


def test_split_path() -> None:
    assert split_path("pose.covariance[5]") == ["pose", "covariance", 5]
    assert split_path("a.b[1][2]") == ["a", "b", 1, 2]
    with pytest.raises(ValueError):
        split_path("a..b")


@pytest.fixture(scope="module")
def kit_ros() -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    stores: dict[bool, Any] = {}

    def make(ros1: bool) -> Any:
        if ros1 not in stores:
            store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
            store.register(
                get_types_from_msg(
                    "std_msgs/Header header\nint32 left_encoder\nint32 right_encoder\n",
                    "turtlebot3_msgs/msg/SensorState",
                )
            )
            stores[ros1] = store
        from types import SimpleNamespace

        store = stores[ros1]

        def header(t_ns: int, frame: str = "base_link") -> Any:
            stamp = store.types["builtin_interfaces/msg/Time"](
                sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
            )
            if ros1:
                return store.types["std_msgs/msg/Header"](seq=1, stamp=stamp, frame_id=frame)
            return store.types["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

        def odometry(t_ns: int, x: float, y: float, yaw: float, cov: Any = None) -> Any:
            t = store.types
            zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2)
                ),
            )
            return t[ODOMETRY](
                header=header(t_ns, "odom"),
                child_frame_id="base_link",
                pose=t["geometry_msgs/msg/PoseWithCovariance"](
                    pose=pose, covariance=np.zeros(36) if cov is None else cov
                ),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](
                    twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                    covariance=np.zeros(36),
                ),
            )

        return SimpleNamespace(
            ros1=ros1,
            store=store,
            types=store.types,
            header=header,
            odometry=odometry,
            integer=lambda msgtype, v: store.types[msgtype](data=int(v)),
        )

    return make
