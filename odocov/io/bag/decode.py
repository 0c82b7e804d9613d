"""ROS logs (MCAP, ROS 2 bag directories, ROS 1 bags) read into a :class:`~odocov.log.Log`.

Encoder input, chosen with the topic flags or detected when exactly one candidate
exists:

- ``sensor_msgs/JointState`` (``--encoder-topic``): the wheel joints by name
  (``--left-joint``/``--right-joint``, default the one joint whose name holds
  ``left``/``right``), positions [rad] read as wheel angles (unwrapped when a
  continuous joint wraps at ±π; velocities integrated when there are no positions);
- two tick topics (``--left-topic``/``--right-topic``), std_msgs Int16/32/64 or
  UInt16/32/64, or one custom message per wheel with an integer field
  (``--left-field``/``--right-field``, default ``data``): cumulative register
  readings, unwrapped at the type's width (or ``--counter-bits``), or ticks per
  message with ``--counts delta``;
- a custom message with two integer fields (``--encoder-topic T --left-field a.b
  --right-field c``), e.g. ``turtlebot3_msgs/SensorState``;
- ``nav_msgs/Odometry`` from the drive controller (``--odometry-topic``) when the
  log holds no raw counts: read as an :class:`~odocov.log.OdometryTrack`.

No robot parameters are needed: angles and odometry become counts in
:func:`odocov.wheels.encoder_counts`.

Reference fixes (``--reference-topic``, or the single candidate):
``geometry_msgs/PoseWithCovarianceStamped``, ``geometry_msgs/PoseStamped``,
``nav_msgs/Odometry`` or ``sensor_msgs/NavSatFix``; or a TF frame chain
(``--reference-frame PARENT:CHILD``). A fix may know only some axes
(:mod:`~odocov.io.bag.references`).

Time is the log (recording) time, or the header stamps with ``--time header``;
duplicates follow one policy (:mod:`~odocov.io.bag.columns`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from odocov.errors import LogFormatError
from odocov.io.bag.encoders import WHEEL_READERS, yaw_from_quaternion
from odocov.io.bag.fastdecode import DecodeStats
from odocov.io.bag.references import read_fixes
from odocov.io.bag.selection import Selection, select_topics
from odocov.io.bag.source import BagSource
from odocov.io.options import ReadOptions
from odocov.log import Fixes, Log

__all__ = ["ReadReport", "read_bag", "read_bag_log", "yaw_from_quaternion"]


@dataclass(frozen=True)
class ReadReport:
    """A read log with what the reader decided along the way.

    Attributes:
        log: the log.
        selection: which topics were used.
        stats: per topic, messages decoded by the fast path and by deserialisation.
    """

    log: Log
    selection: Selection
    stats: dict[str, DecodeStats]


def read_bag(path: Path, options: ReadOptions | None = None) -> ReadReport:
    """Read a bag and say how: see :func:`read_bag_log`."""
    options = options or ReadOptions()
    with BagSource(Path(path)) as bag:
        selection = select_topics(bag, options)
        choice = selection.encoder
        if choice is None:
            why = "".join(f" ({note})" for note in bag.notes if "ROS 1 bag was read by" in note)
            raise LogFormatError(f"{bag.path}: {selection.encoder_problem}{why}")
        read = WHEEL_READERS[choice.kind](bag, choice, options)
        notes = [*bag.notes, *read.notes, *selection.notes]
        stats = {" + ".join(choice.topics): read.stats}
        fixes = Fixes.empty()
        if selection.reference is not None:
            _, fixes, more, fix_stats = read_fixes(
                bag, selection.reference, options, read.span_ns[0], read.span_ns[1]
            )
            notes += more
            stats[selection.reference.topic] = fix_stats
        log = Log(source=str(path), wheels=read.wheels, fixes=fixes, notes=tuple(notes))
        return ReadReport(log, selection, stats)


def read_bag_log(path: Path, options: ReadOptions | None = None) -> Log:
    """Read a ROS log (``.mcap``, ROS 2 bag directory or ``.db3``, ROS 1 ``.bag``).

    Args:
        path: the log.
        options: topic flags, counter width and time source.

    Raises:
        LogFormatError: the file is damaged, empty, or of another kind; a named topic
            has the wrong type or no messages; time goes backwards; no encoder input.
        TopicNotFoundError: a named topic is not in the log.
    """
    return read_bag(path, options).log
