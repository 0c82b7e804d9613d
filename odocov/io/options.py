"""What a caller may tell a reader about a log (the shared topic and counter flags)."""

from __future__ import annotations

import enum
from dataclasses import dataclass

from odocov.log import DEFAULT_MAX_WHEEL_SPEED_MPS


class CountsMode(enum.Enum):
    """How encoder values in a table are to be read."""

    CUMULATIVE = "cumulative"  # counter readings (may start anywhere, may wrap)
    DELTA = "delta"  # ticks since the previous sample


class TimeSource(enum.Enum):
    """Which time stamps a bag reader uses."""

    LOG = "log"  # the time the message was recorded
    HEADER = "header"  # the message's header.stamp


@dataclass(frozen=True)
class ReadOptions:
    """Reader settings; every field has a default that suits the common case.

    Attributes:
        counter_bits: width of the encoder register when counters wrap (None: they do not).
        counts: cumulative counter readings or per-sample deltas (CSV, bag tick topics and
            integer fields); None: readings, as the user did not say (the plausibility
            check may then say that they look like deltas).
        encoder_topic: JointState or custom tick message topic.
        left_topic, right_topic: one topic per wheel: integer ticks, or a message
            with an integer field (``left_field``/``right_field``).
        reference_topic: topic of the reference fixes.
        reference_frame: (parent, child) frames of a TF reference: the pose of
            ``child`` in ``parent``, from ``tf2_msgs/TFMessage`` topics.
        odometry_topic: nav_msgs/Odometry used when the log has no raw counts.
        left_joint, right_joint: JointState joint names.
        left_field, right_field: dotted field paths of the counts in a custom encoder
            message (one message with both, or one per wheel topic).
        time: log time or header stamps.
        max_wheel_speed_mps: the fastest a wheel rim moves [m/s]; a step beyond it is an
            error (:mod:`odocov.plausibility`).
        reference: False reads no reference fixes at all (``replay --no-reference``): no
            reference topic is chosen, ``fixes.csv`` is not opened.

    Robot parameters are not reader settings: readers return counts, wheel angles or
    an odometry track as the log holds them (:func:`odocov.wheels.encoder_counts`).
    """

    counter_bits: int | None = None
    counts: CountsMode | None = None
    encoder_topic: str | None = None
    left_topic: str | None = None
    right_topic: str | None = None
    reference_topic: str | None = None
    reference_frame: tuple[str, str] | None = None
    odometry_topic: str | None = None
    left_joint: str | None = None
    right_joint: str | None = None
    left_field: str | None = None
    right_field: str | None = None
    time: TimeSource = TimeSource.LOG
    max_wheel_speed_mps: float = DEFAULT_MAX_WHEEL_SPEED_MPS
    reference: bool = True
