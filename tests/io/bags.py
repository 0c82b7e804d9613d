"""Bags built in tmp_path with the rosbags writers, small synthetic runs, and test helpers.

The test vehicle is the paper's (``sample_logs/robot.toml``, :data:`tests.vehicles.SEED_VEHICLE`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
from rosbags.interfaces import Connection

from odocov.io.bag.fastdecode import RawBatch
from odocov.io.bag.source import BagSource
from odocov.log import EncoderSamples, Fixes, Log, WheelData, WheelStream
from odocov.params import RobotParams
from odocov.wheels import encoder_counts
from tests.vehicles import ROBOT_TOML, SEED_VEHICLE

#: turtlebot3_msgs/SensorState, the custom encoder message of the issue.
SENSOR_STATE = """\
std_msgs/Header header
uint8 bumper
float32 cliff
float32 sonar
float32 illumination
uint8 led
uint8 button
bool torque
int32 left_encoder
int32 right_encoder
float32 battery
"""
SENSOR_STATE_TYPE = "turtlebot3_msgs/msg/SensorState"
#: duckietown_msgs/WheelEncoderStamped, one message per wheel (the issue's Duckietown encoders).
WHEEL_ENCODER = """\
std_msgs/Header header
uint8 ENCODER_TYPE_ABSOLUTE=0
uint8 ENCODER_TYPE_INCREMENTAL=1
int32 data
uint16 resolution
uint8 type
"""
WHEEL_ENCODER_TYPE = "duckietown_msgs/msg/WheelEncoderStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
INT32 = "std_msgs/msg/Int32"
NAV_SAT_FIX = "sensor_msgs/msg/NavSatFix"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


def sample_log(n: int = 401, dt: float = 0.01, t0: float = 0.0, seed: int = 3) -> Log:
    """A curving run with whole counts and three fixes (two with covariance)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n, dtype=np.float64)
    t = t0 + k * dt
    left = np.cumsum(np.round(20 + 5 * np.sin(k / 40) + rng.integers(-1, 2, n)), dtype=np.float64)
    right = np.cumsum(np.round(22 + 5 * np.cos(k / 50) + rng.integers(-1, 2, n)), dtype=np.float64)
    left[0] = right[0] = 0.0
    at = np.array([0, n // 2, n - 1])
    fixes = Fixes(
        t_s=t[at],
        pose=np.array([[0.5, -0.25, 0.1], [1.2, 0.3, 0.5], [2.0, 0.9, 1.1]]),
        cov=np.array([np.diag([1e-6, 2e-6, 1e-7]), np.zeros((3, 3)), np.diag([4e-6, 4e-6, 1e-6])]),
        has_cov=np.array([True, False, True]),
    )
    return Log("sample", EncoderSamples(t, left, right), fixes)


@dataclass
class Ros:
    """Message objects of one ROS version, built with rosbags' type store."""

    ros1: bool
    store: Any

    @property
    def types(self) -> Any:
        return self.store.types

    def stamp(self, t_ns: int) -> Any:
        return self.types["builtin_interfaces/msg/Time"](
            sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
        )

    def header(self, t_ns: int, frame: str = "base_link") -> Any:
        header = self.types["std_msgs/msg/Header"]
        if self.ros1:
            return header(seq=0, stamp=self.stamp(t_ns), frame_id=frame)
        return header(stamp=self.stamp(t_ns), frame_id=frame)

    def joint_state(
        self,
        t_ns: int,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float] = (),
    ) -> Any:
        return self.types["sensor_msgs/msg/JointState"](
            header=self.header(t_ns),
            name=list(names),
            position=np.asarray(positions, dtype=np.float64),
            velocity=np.asarray(velocities, dtype=np.float64),
            effort=np.zeros(0),
        )

    def wheel_encoder(self, t_ns: int, ticks: int) -> Any:
        return self.types[WHEEL_ENCODER_TYPE](
            header=self.header(t_ns, "left_wheel_axis"), data=int(ticks), resolution=135, type=1
        )

    def nav_sat_fix(
        self,
        t_ns: int,
        lat: float,
        lon: float,
        alt: float,
        cov9: npt.ArrayLike,
        cov_type: int = 2,
        status: int = 0,
    ) -> Any:
        t = self.types
        return t[NAV_SAT_FIX](
            header=self.header(t_ns, "gps"),
            status=t["sensor_msgs/msg/NavSatStatus"](status=status, service=1),
            latitude=lat, longitude=lon, altitude=alt,
            position_covariance=np.asarray(cov9, dtype=np.float64),
            position_covariance_type=cov_type,
        )  # fmt: skip

    def transform(
        self, t_ns: int, parent: str, child: str, x: float, y: float, yaw: float, z: float = 0.0
    ) -> Any:
        t = self.types
        return t["geometry_msgs/msg/TransformStamped"](
            header=self.header(t_ns, parent),
            child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                rotation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
                ),
            ),
        )

    def tf_message(self, transforms: Sequence[Any]) -> Any:
        return self.types[TF_MESSAGE](transforms=list(transforms))

    def pose(self, x: float, y: float, yaw: float) -> Any:
        t = self.types
        return t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
            ),
        )

    def pose_cov(self, x: float, y: float, yaw: float, cov36: npt.ArrayLike) -> Any:
        return self.types["geometry_msgs/msg/PoseWithCovariance"](
            pose=self.pose(x, y, yaw), covariance=np.asarray(cov36, dtype=np.float64)
        )

    def pose_cov_stamped(self, t_ns: int, x: float, y: float, yaw: float, cov36: Any) -> Any:
        return self.types["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.header(t_ns, "map"), pose=self.pose_cov(x, y, yaw, cov36)
        )

    def pose_stamped(self, t_ns: int, x: float, y: float, yaw: float) -> Any:
        return self.types["geometry_msgs/msg/PoseStamped"](
            header=self.header(t_ns, "map"), pose=self.pose(x, y, yaw)
        )

    def odometry(
        self, t_ns: int, x: float, y: float, yaw: float, cov36: npt.ArrayLike | None = None
    ) -> Any:
        t = self.types
        zero = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        return t["nav_msgs/msg/Odometry"](
            header=self.header(t_ns, "odom"),
            child_frame_id="base_link",
            pose=self.pose_cov(x, y, yaw, np.zeros(36) if cov36 is None else cov36),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=t["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                covariance=np.zeros(36),
            ),
        )

    def integer(self, msgtype: str, value: int) -> Any:
        return self.types[msgtype](data=int(value))

    def sensor_state(self, t_ns: int, left: int, right: int) -> Any:
        return self.types[SENSOR_STATE_TYPE](
            header=self.header(t_ns), bumper=0, cliff=0.0, sonar=0.0, illumination=0.0,
            led=0, button=0, torque=True, left_encoder=int(left), right_encoder=int(right),
            battery=12.0,
        )  # fmt: skip


def make_ros(ros1: bool) -> Ros:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(SENSOR_STATE, SENSOR_STATE_TYPE))
    store.register(get_types_from_msg(WHEEL_ENCODER, WHEEL_ENCODER_TYPE))
    if TF_MESSAGE not in store.types:  # not in rosbags' ROS 1 store
        store.register(
            get_types_from_msg("geometry_msgs/TransformStamped[] transforms", TF_MESSAGE)
        )
    return Ros(ros1, store)


Stream = tuple[str, str, Sequence[tuple[int, Any]]]  # topic, type, [(t_ns, message)]

#: Bag formats the tests write: single mcap file, ROS 2 directories, ROS 1.
FORMATS = ("mcap", "mcap-dir", "sqlite3", "ros1")


def write_streams(
    path: Path,
    fmt: str,
    streams: Sequence[Stream],
    ros: Ros | None = None,
    compression: str | None = None,
) -> Path:
    """Write message objects with the rosbags writers; returns the log path."""
    ros = ros or make_ros(fmt == "ros1")
    records = sorted(
        ((t_ns, topic, msgtype, msg) for topic, msgtype, msgs in streams for t_ns, msg in msgs),
        key=lambda r: r[0],
    )
    if fmt == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        target = path.with_suffix(".bag")
        writer1 = Writer1(target)
        if compression:
            writer1.set_compression(Writer1.CompressionFormat[compression.upper()])
        with writer1:
            conns = {
                topic: writer1.add_connection(topic, msgtype, typestore=ros.store)
                for topic, msgtype, _ in streams
            }
            for t_ns, topic, msgtype, msg in records:
                writer1.write(conns[topic], t_ns, ros.store.serialize_ros1(msg, msgtype))
        return target
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    plugin = StoragePlugin.SQLITE3 if fmt == "sqlite3" else StoragePlugin.MCAP
    bagdir = path if fmt != "mcap" else path.parent / f"{path.name}-dir"
    writer = Writer(bagdir, version=9, storage_plugin=plugin)
    if compression == "zstd":
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    elif compression in ("file", "message"):
        writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with writer:
        conns = {
            topic: writer.add_connection(topic, msgtype, typestore=ros.store)
            for topic, msgtype, _ in streams
        }
        for t_ns, topic, msgtype, msg in records:
            writer.write(conns[topic], t_ns, ros.store.serialize_cdr(msg, msgtype))
    if fmt == "mcap":
        target = path.with_suffix(".mcap")
        (bagdir / f"{bagdir.name}.mcap").rename(target)
        return target
    return bagdir


def ns(t_s: float) -> int:
    return round(t_s * 1e9)


def counts(log: Log, vehicle: RobotParams = SEED_VEHICLE) -> EncoderSamples:
    """The log's wheel data as encoder counts of ``vehicle`` (as replay sees them)."""
    return encoder_counts(held(log), vehicle)


def held(log: Log) -> WheelData:
    """The log's wheel data, which the test expects to be held in memory (a short log)."""
    assert not isinstance(log.wheels, WheelStream), "a short log is held in memory"
    return log.wheels


def whole(log: Log) -> EncoderSamples:
    """The log's encoder samples in memory, a log read in several blocks joined."""
    wheels = log.wheels.materialize() if isinstance(log.wheels, WheelStream) else log.wheels
    assert isinstance(wheels, EncoderSamples), type(wheels)
    return wheels


def samples(log: Log) -> EncoderSamples:
    """The log's wheel data, which the test expects to be encoder samples."""
    assert isinstance(log.wheels, EncoderSamples), type(log.wheels)
    return log.wheels


def times(n: int, dt: float = 0.01, t0: float = 100.0) -> list[int]:
    """``n`` log times [ns] from ``t0`` [s], ``dt`` [s] apart."""
    return [round((t0 + i * dt) * 1e9) for i in range(n)]


def joint_stream(
    ros: Ros,
    n: int = 50,
    names: tuple[str, ...] = ("left_wheel", "right_wheel"),
    topic: str = "/joint_states",
) -> Stream:
    """JointState messages whose k-th joint turns 0.01 (k + 1) rad a message."""
    msgs = []
    for i, t in enumerate(times(n)):
        positions = [0.01 * i * (k + 1) for k in range(len(names))]
        msgs.append((t, ros.joint_state(t, names, positions)))
    return (topic, JOINT_STATE, msgs)


def tick_streams(
    ros: Ros, left: Sequence[int], right: Sequence[int], msgtype: str = INT32, shift_ns: int = 0
) -> list[Stream]:
    """A left and a right tick topic; the right one ``shift_ns`` later."""
    t = times(len(left))
    left_msgs = [(ti, ros.integer(msgtype, v)) for ti, v in zip(t, left, strict=True)]
    right_msgs = [(ti + shift_ns, ros.integer(msgtype, v)) for ti, v in zip(t, right, strict=True)]
    return [("/wheel/left_ticks", msgtype, left_msgs), ("/wheel/right_ticks", msgtype, right_msgs)]


def error_line(excinfo: pytest.ExceptionInfo[BaseException]) -> str:
    """The error's message, which must be one line."""
    text = str(excinfo.value)
    assert "\n" not in text
    return text


def cov36(var_x: float, var_y: float, var_yaw: float, xy: float = 0.0) -> npt.NDArray[np.float64]:
    """A row-major 6x6 ROS covariance with the given planar entries, z/roll/pitch unknown."""
    c = np.zeros((6, 6))
    c[0, 0], c[1, 1], c[5, 5] = var_x, var_y, var_yaw
    c[0, 1] = c[1, 0] = xy
    c[2, 2] = c[3, 3] = c[4, 4] = 99999.0  # z, roll, pitch unknown: ignored
    return c.reshape(36)


def storage_file(bag: BagSource, topic: str) -> tuple[Path, object, list[Connection]]:
    """The one storage file of a topic, its rosbags reader and the topic's connections."""
    conns = list(bag.topics[topic].connections)
    owner = conns[0].owner
    return Path(getattr(owner, "path", "")), owner, conns


def general(bag: BagSource, conns: list[Connection]) -> list[tuple[int, bytes]]:
    """(log time [ns], raw bytes) of every message of ``conns`` through rosbags' AnyReader."""
    return [(int(t), bytes(data)) for _, t, data in bag.reader.messages(connections=conns)]


def raw(batches: Iterable[RawBatch]) -> list[tuple[int, bytes]]:
    """(log time [ns], raw bytes) of every message of raw batches, in batch order."""
    return [(int(b.t_ns[i]), b.message(i)) for b in batches for i in range(len(b))]


@dataclass
class Kit:
    """The helpers above with a temporary folder, handed to tests as the ``kit`` fixture."""

    tmp_path: Path
    vehicle: RobotParams = field(default=SEED_VEHICLE)
    sensor_state_type: str = SENSOR_STATE_TYPE
    formats: tuple[str, ...] = FORMATS

    @property
    def n0(self) -> float:
        """Counts per wheel revolution of the test vehicle."""
        return self.vehicle.counts_per_revolution

    @property
    def radius(self) -> float:
        """Wheel radius [m] of the test vehicle (both wheels)."""
        return self.vehicle.right_wheel_radius_m

    @property
    def wheelbase(self) -> float:
        """Wheelbase [m] of the test vehicle."""
        return self.vehicle.wheelbase_m

    @staticmethod
    def ros(ros1: bool) -> Ros:
        return make_ros(ros1)

    @staticmethod
    def sample_log(n: int = 401, dt: float = 0.01, t0: float = 0.0, seed: int = 3) -> Log:
        return sample_log(n, dt, t0, seed)

    @staticmethod
    def ns(t_s: float) -> int:
        return ns(t_s)

    def write(
        self,
        name: str,
        fmt: str,
        streams: Sequence[Stream],
        ros: Ros | None = None,
        compression: str | None = None,
    ) -> Path:
        return write_streams(self.tmp_path / name, fmt, streams, ros, compression)

    @staticmethod
    def params() -> Path:
        """The params file of the test vehicle."""
        return ROBOT_TOML
