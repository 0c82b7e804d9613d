"""The encoder input of a bag read into wheel data: counts, wheel angles or an odometry track.

- ``sensor_msgs/JointState``: the wheel joints' positions [rad]. Continuous joints
  whose positions a driver wraps to (-π, π] are unwrapped (detected: every
  position within [-π, π] and jumps of more than π between messages, i.e. about
  2π). A JointState with velocities only (no positions) is integrated into
  wheel angles over the message times (the log time, or the header stamps with
  ``--time header``) by the trapezoid rule, starting at 0, with a note: speed
  errors then accumulate into the angles.
- Two tick topics, one per wheel: std_msgs integers, or any message with an
  integer field (Duckietown's ``WheelEncoderStamped``: ``data``); the register
  readings are unwrapped at the type's width, or at ``--counter-bits``; with
  ``--counts delta`` they are ticks since the previous message and are summed.
- A custom message with two integer fields, read the same way.
- ``nav_msgs/Odometry`` from the drive controller, as an odometry track.

Counts are worked on as int64; the log holds them as float64 (counts interpolated
between samples need not be integers).

A topic is read block by block (:func:`~odocov.io.bag.columns.decode_blocks`) and
its samples are held in memory or, for a long log, spooled
(:func:`odocov.io.spool.gather`), so memory stays bounded however long the bag. Two
exceptions are read whole: a topic stored out of time order, and two tick topics whose
time stamps differ (their counts are interpolated at the times of both).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from odocov.errors import LogFormatError
from odocov.io.bag.columns import (
    Decoded,
    IntArray,
    OutOfOrder,
    Settle,
    decode_blocks,
    decode_topic,
    seconds,
)
from odocov.io.bag.fastdecode import INTEGER_BITS, DecodeStats, LayoutError, get_path, leaf_type
from odocov.io.bag.selection import TICK_TYPES, EncoderChoice, EncoderKind
from odocov.io.bag.source import BagSource
from odocov.io.options import CountsMode, ReadOptions, TimeSource
from odocov.io.spool import gather
from odocov.log import (
    CounterUnwrap,
    EncoderSamples,
    OdometryTrack,
    PositionKind,
    Positions,
    SampleOrigin,
    WheelBlock,
    WheelData,
    WheelStream,
    WheelUnit,
)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class WheelRead:
    """The encoder input of a bag as read: wheel data, their time span, notes, statistics.

    Attributes:
        wheels: the wheel data (in memory, or a stream for a long log).
        span_ns: the first and the last sample's time [ns].
        notes: remarks for the report.
        stats: messages decoded by the fast path and by deserialisation.
    """

    wheels: WheelData | WheelStream
    span_ns: tuple[int, int]
    notes: list[str]
    stats: DecodeStats


def _message_positions(index: IntArray) -> Positions:
    """Where samples sit in their topic: an offset while no message was left out."""
    if index.shape[0] and int(index[-1]) - int(index[0]) == index.shape[0] - 1:
        return Positions(PositionKind.MESSAGE, int(index[0]))
    return Positions(PositionKind.MESSAGE, numbers=np.asarray(index))


def origin(topic: str, decoded: Decoded | None, options: ReadOptions) -> SampleOrigin:
    """Where the samples of one topic came from, for the plausibility check's messages
    (``decoded``: the samples named; None: positions are each block's)."""
    positions = Positions(PositionKind.MESSAGE)
    if decoded is not None:
        positions = _message_positions(decoded.index)
    return SampleOrigin(
        source=f"topic {topic}",
        positions=positions,
        deltas_summed=options.counts is CountsMode.DELTA,
        counts_given=options.counts is not None,
        counter_bits=options.counter_bits,
        max_wheel_speed_mps=options.max_wheel_speed_mps,
    )


class _Reading:
    """One reading of a topic, block by block: decoded, settled, and what it found.

    Args:
        bag: the open bag.
        topic: the topic.
        paths, dtypes: the fields to decode and their types.
        options: the time source.
        cumulative: the fields are cumulative readings (the coarse-clock rule applies).
        whole: decode the topic whole (a topic stored out of time order).
        resolve, slow: see :func:`~odocov.io.bag.columns.decode_topic`.
    """

    def __init__(
        self,
        bag: BagSource,
        topic: str,
        paths: list[str],
        dtypes: list[npt.DTypeLike],
        options: ReadOptions,
        *,
        cumulative: bool,
        whole: bool,
        resolve: Callable[[object], tuple[list[str], list[str]]] | None = None,
        slow: Callable[[object], list[float]] | None = None,
    ) -> None:
        self.bag, self.topic, self.options = bag, topic, options
        self.cumulative, self.whole = cumulative, whole
        self.paths, self.dtypes, self.resolve, self.slow = paths, dtypes, resolve, slow
        self.notes: list[str] = []  # the duplicate policy's, once the last block is out
        self.stats = DecodeStats()
        self.first_ns: int | None = None
        self.last_ns: int | None = None

    def blocks(self, prepare: Callable[[Decoded], Decoded] | None = None) -> Iterator[Decoded]:
        """The topic's blocks, in time order, after ``prepare`` and the duplicate policy."""
        args = (self.bag, self.bag.topics[self.topic], self.paths, self.dtypes, self.options.time,
                self.resolve, self.slow)  # fmt: skip
        source = iter([decode_topic(*args)]) if self.whole else decode_blocks(*args)
        policy = Settle(self.bag, self.topic, self.options.time, cumulative=self.cumulative)
        pending: Decoded | None = None  # a block waits: the message held back joins the last
        for decoded in source:
            self.stats = decoded.stats
            done = policy.block(prepare(decoded) if prepare is not None else decoded)
            if done.t_ns.shape[0]:
                if pending is not None:
                    yield self._seen(pending)
                pending = done
        held, self.notes = policy.finish()
        if held is not None:
            pending = held if pending is None else _joined([pending, held])
        if pending is not None:
            yield self._seen(pending)

    def joined(self, prepare: Callable[[Decoded], Decoded] | None = None) -> Decoded:
        """All of :meth:`blocks` as one."""
        parts = list(self.blocks(prepare))
        if not parts:
            raise _NoSamples(self.topic)
        return _joined(parts)

    def _seen(self, decoded: Decoded) -> Decoded:
        if self.first_ns is None:
            self.first_ns = int(decoded.t_ns[0])
        self.last_ns = int(decoded.t_ns[-1])
        return decoded

    @property
    def span_ns(self) -> tuple[int, int]:
        """The first and last sample's time [ns]."""
        if self.first_ns is None or self.last_ns is None:
            raise _NoSamples(self.topic)
        return self.first_ns, self.last_ns


def _joined(parts: list[Decoded]) -> Decoded:
    """Consecutive blocks of a topic as one."""
    first = parts[0]
    if len(parts) == 1:
        return first
    return Decoded(
        first.topic,
        np.concatenate([p.t_ns for p in parts]),
        [np.concatenate(c) for c in zip(*(p.columns for p in parts), strict=True)],
        np.concatenate([p.index for p in parts]),
        first.stats,
    )


class _NoSamples(Exception):
    """No sample of a topic was kept (every message was left out)."""


def _read_in_blocks(
    read: Callable[[bool], tuple[_Reading, Iterator[WheelData]]], where: SampleOrigin
) -> tuple[WheelData | WheelStream, _Reading]:
    """Gather the wheel data a reading gives (:func:`odocov.io.spool.gather`): block by
    block, or whole when the topic is stored out of time order. Returns the data and the
    first reading (its notes and span)."""
    for whole in (False, True):
        readings: list[_Reading] = []

        def blocks(whole: bool = whole, readings: list[_Reading] = readings) -> Iterator[WheelData]:
            reading, data = read(whole)
            readings.append(reading)
            return data

        try:
            wheels = gather(blocks, where)
        except OutOfOrder:
            continue
        readings[0].span_ns  # noqa: B018 (raises _NoSamples when no sample was kept)
        return wheels, readings[0]
    raise AssertionError("a topic read whole is never out of order")


def yaw_from_quaternion(x: FloatArray, y: FloatArray, z: FloatArray, w: FloatArray) -> FloatArray:
    """Heading about z [rad] of unit quaternions (x, y, z, w), in (-π, π]."""
    return np.asarray(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


# -- JointState -------------------------------------------------------------------------


def _joint_field(bag: BagSource, choice: EncoderChoice) -> str:
    """``position``, or ``velocity`` when the first message gives only velocities."""
    message = bag.first_message(choice.topics[0])
    names = [str(n) for n in get_path(message, "name")]
    wanted = max(names.index(choice.left), names.index(choice.right))
    if len(get_path(message, "position")) > wanted:
        return "position"
    if len(get_path(message, "velocity")) > wanted:
        return "velocity"
    raise LogFormatError(
        f"{bag.path}: the first message on {choice.topics[0]} gives neither positions nor"
        f" velocities of {choice.left} and {choice.right}"
    )


def wrapped_at_pi(angles: FloatArray) -> bool:
    """True when angles look wrapped to (-π, π]: all inside, with jumps of about 2π."""
    if angles.size < 2 or not np.all(np.abs(angles) <= math.pi + 1e-9):
        return False
    return bool(np.any(np.abs(np.diff(angles)) > math.pi))


def integrate_trapezoid(t_ns: IntArray, rate: FloatArray) -> FloatArray:
    """Cumulative integral of a rate sampled at ``t_ns`` [ns], 0 at the first sample.

    angle_k = angle_{k-1} + (v_{k-1} + v_k) / 2 · (t_k − t_{k-1}), the trapezoid rule.
    """
    dt = np.diff(t_ns).astype(np.float64) / 1e9  # differences in int64 first: no rounding
    return np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)))


class _Wraps:
    """Whether a joint's positions look wrapped to (-π, π] (see :func:`wrapped_at_pi`),
    from its blocks in order."""

    def __init__(self) -> None:
        self.inside = True  # every position within [-π, π]
        self.jumps = 0  # changes of more than π
        self.samples = 0
        self._last: FloatArray | None = None

    def add(self, angles: FloatArray) -> None:
        values = angles if self._last is None else np.concatenate((self._last, angles))
        self.inside &= bool(np.all(np.abs(angles) <= math.pi + 1e-9))
        self.jumps += int(np.sum(np.abs(np.diff(values)) > math.pi))
        self.samples += angles.shape[0]
        if angles.shape[0]:
            self._last = angles[-1:]

    @property
    def wrapped(self) -> bool:
        return self.samples >= 2 and self.inside and self.jumps > 0


class _Unwrap:
    """``numpy.unwrap`` (period 2π) of angles that arrive block by block."""

    def __init__(self) -> None:
        self._last: FloatArray | None = None  # the last angle as read
        self._correction = 0.0  # the corrections summed so far

    def angles(self, raw: FloatArray) -> FloatArray:
        if raw.shape[0] == 0:
            return raw
        if self._last is None:
            values, start = raw, 1
        else:
            values, start = np.concatenate((self._last, raw)), 0
        dd = np.diff(values)
        ddmod = np.mod(dd + math.pi, 2.0 * math.pi) - math.pi
        np.copyto(ddmod, math.pi, where=(ddmod == -math.pi) & (dd > 0))
        correction = ddmod - dd
        np.copyto(correction, 0.0, where=np.abs(dd) < math.pi)
        sums = np.cumsum(np.concatenate(([self._correction], correction)))[1:]
        out = np.array(raw, dtype=np.float64)
        out[start:] = raw[start:] + sums
        self._last = raw[-1:]
        self._correction = float(sums[-1]) if sums.size else self._correction
        return out


def _unwrapped(
    wheels: WheelData | WheelStream, which: tuple[bool, bool]
) -> WheelData | WheelStream:
    """Joint angles with the (left, right) joints marked in ``which`` unwrapped."""

    def unwrap(blocks: Iterator[WheelBlock]) -> Iterator[WheelBlock]:
        left, right = _Unwrap(), _Unwrap()
        for block in blocks:
            data = block.data
            if not isinstance(data, EncoderSamples):
                raise TypeError("joint angles are encoder samples")
            yield WheelBlock(
                block.first,
                EncoderSamples(
                    data.t_s,
                    left.angles(data.left.astype(np.float64)) if which[0] else data.left,
                    right.angles(data.right.astype(np.float64)) if which[1] else data.right,
                    data.unit,
                    data.origin,
                ),
            )

    if isinstance(wheels, WheelStream):
        stream = wheels

        def reader() -> Iterator[WheelBlock]:
            return unwrap(stream.reader())

        return dataclasses.replace(wheels, reader=reader)
    return next(unwrap(iter([WheelBlock(0, wheels)]))).data


def _trapezoid(
    t_ns: IntArray, rate: FloatArray, before: tuple[IntArray, FloatArray, float] | None
) -> FloatArray:
    """:func:`integrate_trapezoid` of a block, continuing the one before (``before``: its
    last time, rate and angle)."""
    if before is None:
        return integrate_trapezoid(t_ns, rate)
    t_prev, rate_prev, angle = before
    t_all, r_all = np.concatenate((t_prev, t_ns)), np.concatenate((rate_prev, rate))
    dt = np.diff(t_all).astype(np.float64) / 1e9
    return np.cumsum(np.concatenate(([angle], 0.5 * (r_all[1:] + r_all[:-1]) * dt)))[1:]


class _JointReading(_Reading):
    """A reading of a JointState topic: its messages without both joints are left out,
    velocities are integrated, and whether positions wrap at ±π is found."""

    def __init__(self, field: str, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.field = field
        self.messages = 0  # decoded
        self.left_out = 0  # without both joints
        self.kept = 0
        self.wraps = (_Wraps(), _Wraps())

    def _without_nan(self, decoded: Decoded) -> Decoded:
        keep = np.isfinite(decoded.columns[0]) & np.isfinite(decoded.columns[1])
        self.messages += keep.size
        self.left_out += int(np.sum(~keep))
        if not np.all(keep):
            decoded.keep(keep)
        return decoded

    def angles(self) -> Iterator[WheelData]:
        """The wheel angles [rad] block by block (positions not yet unwrapped)."""
        before: list[tuple[IntArray, FloatArray, float] | None] = [None, None]
        for decoded in self.blocks(self._without_nan):
            self.kept += decoded.t_ns.shape[0]
            columns = decoded.columns
            if self.field == "velocity":
                angles = [
                    _trapezoid(decoded.t_ns, c, b) for c, b in zip(columns, before, strict=True)
                ]
                before = [
                    (decoded.t_ns[-1:], c[-1:], float(a[-1]))
                    for c, a in zip(columns, angles, strict=True)
                ]
                columns = angles
            else:
                for wraps, column in zip(self.wraps, columns, strict=True):
                    wraps.add(column)
            yield EncoderSamples(
                seconds(decoded.t_ns), columns[0], columns[1], WheelUnit.RADIANS,
                origin=origin(self.topic, decoded, self.options),
            )  # fmt: skip


def _joint_angles(bag: BagSource, choice: EncoderChoice, options: ReadOptions) -> WheelRead:
    """The wheel joints' angles [rad], messages without both joints left out."""
    topic = choice.topics[0]
    left, right = choice.left, choice.right
    field = _joint_field(bag, choice)

    def indices(message: object) -> tuple[int, int] | None:
        names = [str(n) for n in get_path(message, "name")]
        count = len(get_path(message, field))
        if left not in names or right not in names:
            return None
        i, j = names.index(left), names.index(right)
        return (i, j) if max(i, j) < count else None

    def resolve(message: object) -> tuple[list[str], list[str]]:
        found = indices(message)
        if found is None:
            raise LayoutError("message without the wheel joints")
        return [f"{field}[{found[0]}]", f"{field}[{found[1]}]"], ["name"]

    def slow(message: object) -> list[float]:
        found = indices(message)
        if found is None:  # e.g. another joint group published on the same topic
            return [math.nan, math.nan]
        values = get_path(message, field)
        return [float(values[found[0]]), float(values[found[1]])]

    def read(whole: bool) -> tuple[_Reading, Iterator[WheelData]]:
        reading = _JointReading(
            field, bag, topic, [f"{field}[0]", f"{field}[1]"], [np.float64, np.float64], options,
            cumulative=field == "position", whole=whole, resolve=resolve, slow=slow,
        )  # fmt: skip
        return reading, reading.angles()

    try:
        wheels, first = _read_in_blocks(read, origin(topic, None, options))
    except _NoSamples:
        raise LogFormatError(
            f"{bag.path}: no message on {topic} gives {field}s of both joints {left!r}, {right!r}"
        ) from None
    reading = first if isinstance(first, _JointReading) else None
    if reading is None:
        raise TypeError("a JointState topic is read by a _JointReading")
    notes = []
    if reading.left_out:
        notes.append(
            f"{reading.left_out} of {reading.messages} messages on {topic} give no {field} for"
            f" {left} and {right} (another joint group, or NaN); left out"
        )
    notes += reading.notes
    if field == "velocity":
        notes.append(
            f"{topic} gives joint velocities only: wheel angles integrated over the"
            f" {options.time.value} time by the trapezoid rule (speed errors accumulate)"
        )
    else:
        which = (reading.wraps[0].wrapped, reading.wraps[1].wrapped)
        for joint, wraps, unwrap in zip((left, right), reading.wraps, which, strict=True):
            if unwrap:
                notes.append(
                    f"positions of {joint} on {topic} wrap at +-pi (a continuous joint):"
                    f" unwrapped ({wraps.jumps} wraps)"
                )
        if any(which):
            wheels = _unwrapped(wheels, which)
    return WheelRead(wheels, reading.span_ns, notes, reading.stats)


# -- counts -------------------------------------------------------------------------------


def _width(bits: int, options: ReadOptions, what: str) -> int:
    if options.counter_bits is None:
        return bits
    if options.counter_bits > bits:
        raise LogFormatError(
            f"--counter-bits {options.counter_bits} is wider than {what} ({bits} bits)"
        )
    return options.counter_bits


def _signed(values: IntArray, bits: int) -> IntArray:
    """Values of a ``bits``-wide register read as signed ticks (an unsigned −1 is −1)."""
    if bits == 64:
        return values.astype(np.int64)
    modulus = np.int64(1) << np.int64(bits)
    half = modulus >> np.int64(1)
    return (values.astype(np.int64) + half) % modulus - half


class _Counts:
    """Cumulative counts [int64] of integer columns read block by block.

    Register readings are unwrapped at their width; with ``--counts delta`` the ticks
    are summed (at log time before the coarse-clock rule, so that ticks of messages
    sharing a time stamp all count: :meth:`before_policy`, else :meth:`after_policy`).
    """

    def __init__(self, bits: list[int], options: ReadOptions) -> None:
        self.bits = bits
        self.delta = options.counts is CountsMode.DELTA
        self.early = self.delta and options.time is TimeSource.LOG
        self._sums = [np.zeros(1, dtype=np.int64) for _ in bits]
        self._unwraps = [CounterUnwrap(b) for b in bits]

    def _summed(self, columns: list[IntArray]) -> list[IntArray]:
        out = []
        for k, (column, bits) in enumerate(zip(columns, self.bits, strict=True)):
            summed = self._sums[k] + np.cumsum(_signed(column, bits))
            if summed.size:
                self._sums[k] = summed[-1:]
            out.append(summed)
        return out

    def before_policy(self, decoded: Decoded) -> Decoded:
        if self.early:
            decoded.columns = self._summed(decoded.columns)
        return decoded

    def after_policy(self, columns: list[IntArray]) -> list[IntArray]:
        if self.early:
            return list(columns)
        if self.delta:
            return self._summed(columns)
        return [u.counts(c) for u, c in zip(self._unwraps, columns, strict=True)]


def _field_bits(bag: BagSource, msgtype: str, path: str) -> int:
    if msgtype in TICK_TYPES:
        return TICK_TYPES[msgtype]
    return INTEGER_BITS[leaf_type(bag.fielddefs(msgtype), bag.reader_msgtype(msgtype), path)]


def _tick_counts(bag: BagSource, choice: EncoderChoice, options: ReadOptions) -> WheelRead:
    """Counts of a left and a right tick topic, unwrapped, on the times of both (read whole)."""
    sides = []
    stats = DecodeStats()
    notes = []
    index = np.zeros(0, dtype=np.int64)
    for topic, path in zip(choice.topics, (choice.left, choice.right), strict=True):
        info = bag.topics[topic]
        counts = _Counts([_width(_field_bits(bag, info.msgtype, path), options, topic)], options)
        reading = _Reading(bag, topic, [path], [np.int64], options, cumulative=True, whole=True)
        decoded = reading.joined(counts.before_policy)
        (column,) = counts.after_policy(decoded.columns)
        notes += reading.notes
        stats.fast += reading.stats.fast
        stats.slow += reading.stats.slow
        sides.append((decoded.t_ns, column))
        index = decoded.index if not index.size else index
    (t_left, c_left), (t_right, c_right) = sides
    if t_left.shape == t_right.shape and np.array_equal(t_left, t_right):
        where = origin(" + ".join(choice.topics), None, options)
        where = dataclasses.replace(where, positions=_message_positions(index))
        wheels = EncoderSamples(seconds(t_left), c_left, c_right, origin=where)
        return WheelRead(wheels, (int(t_left[0]), int(t_left[-1])), notes, stats)
    lo, hi = max(t_left[0], t_right[0]), min(t_left[-1], t_right[-1])
    if lo > hi:
        raise LogFormatError(
            f"{bag.path}: {choice.topics[0]} [{t_left[0] / 1e9:.3f}, {t_left[-1] / 1e9:.3f}] s and"
            f" {choice.topics[1]} [{t_right[0] / 1e9:.3f}, {t_right[-1] / 1e9:.3f}] s do not"
            " overlap in time"
        )
    t_all = np.unique(np.concatenate([t_left, t_right]))
    t_all = t_all[(t_all >= lo) & (t_all <= hi)]
    base = t_all[0]
    rel = (t_all - base).astype(np.float64)
    left = np.interp(rel, (t_left - base).astype(np.float64), c_left.astype(np.float64))
    right = np.interp(rel, (t_right - base).astype(np.float64), c_right.astype(np.float64))
    notes.append(
        "left and right tick topics have different time stamps: counts interpolated at the"
        f" {t_all.size} times of both, within their overlap"
    )
    wheels = EncoderSamples(seconds(t_all), left, right)
    return WheelRead(wheels, (int(t_all[0]), int(t_all[-1])), notes, stats)


def _custom_counts(bag: BagSource, choice: EncoderChoice, options: ReadOptions) -> WheelRead:
    """Counts of two integer fields of a custom message, unwrapped at their width."""
    topic = choice.topics[0]
    info = bag.topics[topic]
    paths = [choice.left, choice.right]
    bits = [_width(_field_bits(bag, info.msgtype, p), options, p) for p in paths]

    def read(whole: bool) -> tuple[_Reading, Iterator[WheelData]]:
        reading = _Reading(
            bag, topic, paths, [np.int64, np.int64], options, cumulative=True, whole=whole
        )
        return reading, blocks(reading)

    def blocks(reading: _Reading) -> Iterator[WheelData]:
        counts = _Counts(bits, options)
        for decoded in reading.blocks(counts.before_policy):
            left, right = counts.after_policy(decoded.columns)
            yield EncoderSamples(
                seconds(decoded.t_ns), left, right, origin=origin(topic, decoded, options)
            )

    wheels, reading = _read_in_blocks(read, origin(topic, None, options))
    return WheelRead(wheels, reading.span_ns, reading.notes, reading.stats)


# -- odometry -----------------------------------------------------------------------------

#: Position and orientation fields of a pose inside ``nav_msgs/Odometry``.
ODOMETRY_POSE = [
    *(f"pose.pose.position.{a}" for a in "xy"),
    *(f"pose.pose.orientation.{q}" for q in "xyzw"),
]


def _odometry_track(bag: BagSource, choice: EncoderChoice, options: ReadOptions) -> WheelRead:
    """The poses a drive controller published, standing in for the wheel counts."""
    topic = choice.topics[0]

    def read(whole: bool) -> tuple[_Reading, Iterator[WheelData]]:
        reading = _Reading(
            bag, topic, ODOMETRY_POSE, [np.float64] * 6, options, cumulative=True, whole=whole
        )
        return reading, blocks(reading)

    def blocks(reading: _Reading) -> Iterator[WheelData]:
        for decoded in reading.blocks():
            x, y, qx, qy, qz, qw = decoded.columns
            pose = np.stack([x, y, yaw_from_quaternion(qx, qy, qz, qw)], axis=1)
            yield OdometryTrack(seconds(decoded.t_ns), pose, origin=origin(topic, decoded, options))

    wheels, reading = _read_in_blocks(read, origin(topic, None, options))
    notes = [
        *reading.notes,
        f"encoder counts derived from nav_msgs/Odometry on {topic}, not raw counts",
    ]
    return WheelRead(wheels, reading.span_ns, notes, reading.stats)


WheelReader = Callable[[BagSource, EncoderChoice, ReadOptions], WheelRead]

#: The reader of each kind of encoder input.
WHEEL_READERS: dict[EncoderKind, WheelReader] = {
    EncoderKind.JOINT_STATE: _joint_angles,
    EncoderKind.TICKS: _tick_counts,
    EncoderKind.CUSTOM: _custom_counts,
    EncoderKind.ODOMETRY: _odometry_track,
}
