"""Write a :class:`~odocov.log.Log` as a ROS log with the rosbags writers.

Formats (:class:`BagFormat`): a single ``.mcap`` file (ROS 2 CDR), a ROS 2 bag
directory with sqlite3 storage, or a ROS 1 ``.bag``. Messages are built as
rosbags message objects and serialised by rosbags; the containers are written
by rosbags' own writers.

Topics:

- encoders as ``sensor_msgs/JointState`` on ``/joint_states``, joints
  ``left_wheel_joint`` and ``right_wheel_joint``, positions = counts · 2π / n0
  (or the wheel angles themselves);
  or as ``std_msgs/Int32`` ticks on ``/wheel/left_ticks`` and
  ``/wheel/right_ticks``, wrapping at 32 bits like a real register;
- fixes as ``geometry_msgs/PoseWithCovarianceStamped`` on ``/reference/pose``
  (frame ``map``), the planar covariance in the x, y, yaw entries of the 6×6
  matrix, all zeros for a fix without covariance; an axis the fix does not know
  (``Fixes.known``) gets the placeholder variance :data:`UNKNOWN_VARIANCE` on its
  diagonal entry (and 0 m, or the identity orientation, as its value), as GPS- and
  laser-derived poses publish it, so that the reader finds the same axes unknown.

Header stamps equal the log time.
"""

from __future__ import annotations

import enum
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from odocov.errors import OdocovError
from odocov.log import EncoderSamples, Log, WheelStream, WheelUnit

JOINT_TOPIC = "/joint_states"
LEFT_JOINT = "left_wheel_joint"
RIGHT_JOINT = "right_wheel_joint"
LEFT_TICKS_TOPIC = "/wheel/left_ticks"
RIGHT_TICKS_TOPIC = "/wheel/right_ticks"
REFERENCE_TOPIC = "/reference/pose"
BASE_FRAME = "base_link"
MAP_FRAME = "map"

#: The variance written for an axis a fix does not know (a ROS "unknown" placeholder).
UNKNOWN_VARIANCE = 1e6


class BagFormat(enum.Enum):
    """Container formats :func:`write_bag` writes."""

    MCAP = "mcap"
    ROS2_SQLITE3 = "ros2-sqlite3"
    ROS1 = "ros1"


class EncoderShape(enum.Enum):
    """How the encoder counts are published."""

    JOINT_STATE = "jointstate"
    TICKS = "ticks"


#: Compression each format accepts (None: uncompressed).
COMPRESSIONS = {
    BagFormat.MCAP: ("zstd",),
    BagFormat.ROS2_SQLITE3: (),
    BagFormat.ROS1: ("bz2", "lz4"),
}


def _wrap_int32(counts: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    as_int = np.round(counts).astype(np.int64)
    return ((as_int + (1 << 31)) % (1 << 32)) - (1 << 31)


class _Builder:
    """Message objects of one ROS version."""

    def __init__(self, ros1: bool) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.types = self.store.types
        self.seq = 0

    def header(self, t_ns: int, frame: str) -> Any:
        stamp = self.types["builtin_interfaces/msg/Time"](
            sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000
        )
        Header = self.types["std_msgs/msg/Header"]
        if self.ros1:
            self.seq += 1
            return Header(seq=self.seq, stamp=stamp, frame_id=frame)
        return Header(stamp=stamp, frame_id=frame)

    def serialize(self, message: Any, msgtype: str) -> bytes:
        if self.ros1:
            return bytes(self.store.serialize_ros1(message, msgtype))
        return bytes(self.store.serialize_cdr(message, msgtype))

    def joint_state(self, t_ns: int, left_rad: float, right_rad: float) -> bytes:
        msgtype = "sensor_msgs/msg/JointState"
        message = self.types[msgtype](
            header=self.header(t_ns, BASE_FRAME),
            name=[LEFT_JOINT, RIGHT_JOINT],
            position=np.array([left_rad, right_rad], dtype=np.float64),
            velocity=np.zeros(0, dtype=np.float64),
            effort=np.zeros(0, dtype=np.float64),
        )
        return self.serialize(message, msgtype)

    def int32(self, value: int) -> bytes:
        msgtype = "std_msgs/msg/Int32"
        return self.serialize(self.types[msgtype](data=int(value)), msgtype)

    def pose_with_covariance(
        self, t_ns: int, pose: Any, cov: Any, has_cov: bool, known: Any
    ) -> bytes:
        t = self.types
        msgtype = "geometry_msgs/msg/PoseWithCovarianceStamped"
        x, y, theta = (float(v) if k else 0.0 for v, k in zip(pose, known, strict=True))
        full = np.zeros((6, 6), dtype=np.float64)
        planar = (0, 1, 5)
        if has_cov:
            for i, a in enumerate(planar):
                for j, b in enumerate(planar):
                    full[a, b] = cov[i, j]
        for i, a in enumerate(planar):
            if not known[i]:
                full[a, :] = full[:, a] = 0.0
                full[a, a] = UNKNOWN_VARIANCE
        message = t[msgtype](
            header=self.header(t_ns, MAP_FRAME),
            pose=t["geometry_msgs/msg/PoseWithCovariance"](
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                    orientation=t["geometry_msgs/msg/Quaternion"](
                        x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0)
                    ),
                ),
                covariance=full.reshape(36),
            ),
        )
        return self.serialize(message, msgtype)


def _messages(
    log: Log, builder: _Builder, shape: EncoderShape, n0: float | None
) -> tuple[dict[str, str], list[tuple[int, str, bytes]]]:
    """Topic -> type, and (t_ns, topic, raw) of every message in time order."""
    enc = log.wheels
    if isinstance(enc, WheelStream):  # a long log read block by block
        enc = enc.materialize()
    if not isinstance(enc, EncoderSamples):
        raise OdocovError(
            f"{log.source}: an odometry track is not written as encoder topics; turn it into"
            " counts first (odocov.wheels.encoder_counts)"
        )
    t_ns = np.round(np.asarray(enc.t_s) * 1e9).astype(np.int64)
    if np.any(t_ns < 0):
        raise OdocovError(f"{log.source}: negative times cannot be written to a bag")
    records: list[tuple[int, str, bytes]] = []
    topics: dict[str, str] = {}
    if shape is EncoderShape.JOINT_STATE:
        scale = 1.0  # rad per unit
        if enc.unit is WheelUnit.COUNTS:
            if n0 is None or not n0 > 0:
                raise OdocovError("writing JointState needs counts_per_revolution (positive)")
            scale = 2.0 * math.pi / n0
        topics[JOINT_TOPIC] = "sensor_msgs/msg/JointState"
        left, right = enc.left * scale, enc.right * scale
        for i in range(len(enc)):
            stamp = int(t_ns[i])
            raw = builder.joint_state(stamp, float(left[i]), float(right[i]))
            records.append((stamp, JOINT_TOPIC, raw))
    else:
        if enc.unit is not WheelUnit.COUNTS:
            raise OdocovError(
                f"{log.source}: the wheel data are {enc.unit.value}; tick topics carry counts"
            )
        for name, counts in (("left", enc.left), ("right", enc.right)):
            frac = np.abs(counts - np.round(counts))
            if np.any(frac > 1e-6):
                raise OdocovError(
                    f"{log.source}: {name} counts are not whole numbers; tick topics carry integers"
                )
        topics[LEFT_TICKS_TOPIC] = "std_msgs/msg/Int32"
        topics[RIGHT_TICKS_TOPIC] = "std_msgs/msg/Int32"
        left_i, right_i = _wrap_int32(enc.left), _wrap_int32(enc.right)
        for i in range(len(enc)):
            stamp = int(t_ns[i])
            records.append((stamp, LEFT_TICKS_TOPIC, builder.int32(int(left_i[i]))))
            records.append((stamp, RIGHT_TICKS_TOPIC, builder.int32(int(right_i[i]))))
    fixes = log.fixes
    if len(fixes):
        topics[REFERENCE_TOPIC] = "geometry_msgs/msg/PoseWithCovarianceStamped"
        fix_ns = np.round(np.asarray(fixes.t_s) * 1e9).astype(np.int64)
        for k in range(len(fixes)):
            stamp = int(fix_ns[k])
            raw = builder.pose_with_covariance(
                stamp, fixes.pose[k], fixes.cov[k], bool(fixes.has_cov[k]), fixes.known[k]
            )
            records.append((stamp, REFERENCE_TOPIC, raw))
    records.sort(key=lambda r: r[0])  # stable: encoder before fix at equal times
    return topics, records


def _ros2_writer(target: Path, storage: str, compression: str | None) -> Any:
    """A rosbags ROS 2 writer for a bag directory (``mcap`` or ``sqlite3`` storage)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(target, version=Writer.VERSION_LATEST, storage_plugin=plugin)
    if compression == "zstd":
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    return writer


def _ros1_writer(target: Path, compression: str | None) -> Any:
    """A rosbags ROS 1 writer for a ``.bag`` file."""
    from rosbags.rosbag1 import Writer

    writer = Writer(target)
    if compression is not None:
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    return writer


def _write(
    writer: Any, topics: dict[str, str], records: list[tuple[int, str, bytes]], store: Any
) -> None:
    """One connection per topic, then every record; both rosbags writers take these calls."""
    with writer:
        conns = {
            name: writer.add_connection(name, msgtype, typestore=store)
            for name, msgtype in topics.items()
        }
        for stamp, topic, raw in records:
            writer.write(conns[topic], stamp, raw)


def write_bag(
    log: Log,
    path: Path | str,
    fmt: str | BagFormat,
    encoder_shape: str | EncoderShape = EncoderShape.JOINT_STATE,
    counts_per_revolution: float | None = None,
    *,
    compression: str | None = None,
) -> Path:
    """Write a log as a ROS bag with the rosbags writers.

    Args:
        log: encoder samples (cumulative counts, or wheel angles for ``"jointstate"``)
            and fixes to write; times in seconds >= 0.
        path: the output: a ``.mcap`` file (``mcap``), a bag directory
            (``ros2-sqlite3``) or a ``.bag`` file (``ros1``). Must not exist.
        fmt: ``"mcap"``, ``"ros2-sqlite3"`` or ``"ros1"``.
        encoder_shape: ``"jointstate"`` (positions = counts · 2π / n0) or ``"ticks"``
            (two std_msgs/Int32 topics; counts must be whole numbers).
        counts_per_revolution: n0, needed for ``"jointstate"`` from counts.
        compression: ``"zstd"`` chunks for mcap, ``"bz2"`` or ``"lz4"`` for ros1.

    Returns:
        The path written.

    Raises:
        OdocovError: the path exists, an option is unknown, or the wheel data do not
            fit the shape (an odometry track, angles as ticks, counts that are not
            whole); rosbags writer errors are wrapped.
    """
    try:
        fmt = BagFormat(fmt)
        shape = EncoderShape(encoder_shape)
    except ValueError as err:
        raise OdocovError(f"unknown bag format or encoder shape ({err})") from None
    if compression is not None and compression not in COMPRESSIONS[fmt]:
        allowed = ", ".join(COMPRESSIONS[fmt]) or "none"
        raise OdocovError(f"{fmt.value} does not take compression {compression!r} ({allowed})")
    target = Path(path)
    if target.exists():
        raise OdocovError(f"{target}: exists already")
    builder = _Builder(ros1=fmt is BagFormat.ROS1)
    topics, records = _messages(log, builder, shape, counts_per_revolution)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        if fmt is BagFormat.ROS1:
            _write(_ros1_writer(target, compression), topics, records, builder.store)
        elif fmt is BagFormat.ROS2_SQLITE3:
            _write(_ros2_writer(target, "sqlite3", None), topics, records, builder.store)
        else:
            # rosbags writes a bag directory; the lone .mcap inside is the file wanted.
            with tempfile.TemporaryDirectory(dir=target.parent, prefix=".odocov-") as tmp:
                bagdir = Path(tmp) / target.stem
                writer = _ros2_writer(bagdir, "mcap", compression)
                _write(writer, topics, records, builder.store)
                shutil.move(str(bagdir / f"{target.stem}.mcap"), str(target))
    except OdocovError:
        raise
    except Exception as err:
        raise OdocovError(f"{target}: cannot write the bag ({err})") from err
    return target
