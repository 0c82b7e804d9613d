"""The in-memory log every reader produces: wheel data and reference fixes.

A log holds the wheel data of a run sampled in time -- cumulative encoder counts,
cumulative wheel angles, or, when the log has neither, the odometry its drive
controller published -- and, optionally, reference-system fixes (pose and
covariance) from laser triangulation, motion capture, RTK or surveyed marks.
Readers in :mod:`odocov.io` build it and need no robot parameters;
:func:`odocov.wheels.encoder_counts` turns any wheel data into the encoder counts
that propagation works on.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

from odocov._arrays import distinct_sorted, readonly_copy
from odocov.errors import LogFormatError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
#: Encoder readings: int64 counts read from counters (exact to 2**63), float64 otherwise.
CountArray: TypeAlias = npt.NDArray[np.number[Any]]

#: The default of ``--max-wheel-speed`` [m/s at the wheel rim]: 10 m/s (36 km/h) is
#: several times the top speed of industrial AGVs and indoor robots (about 1-2 m/s) and
#: twice that of fast outdoor platforms (about 5 m/s), and far below what a glitch or a
#: wrapped counter implies (a 16-bit wrap on the paper's vehicle at 50 Hz: 460 m/s).
DEFAULT_MAX_WHEEL_SPEED_MPS = 10.0


def _frozen(a: npt.ArrayLike, shape_tail: tuple[int, ...] = ()) -> FloatArray:
    arr = readonly_copy(a)  # always a copy: callers keep their arrays
    if arr.shape[1:] != shape_tail:
        raise ValueError(f"expected shape (N, {shape_tail}), got {arr.shape}")
    return arr


def _frozen_counts(a: npt.ArrayLike) -> CountArray:
    """A read-only copy of encoder readings: int64 when they are integers, else float64."""
    arr = np.asarray(a)
    if arr.dtype.kind in "biu" and np.can_cast(arr.dtype, np.int64):
        counts: IntArray = np.array(arr, dtype=np.int64)
        counts.setflags(write=False)
        return counts
    return _frozen(arr)


def first_non_increasing(t: npt.ArrayLike) -> int | None:
    """Index i of the first sample with t[i] <= t[i-1], or None when strictly increasing."""
    t = np.asarray(t, dtype=np.float64)
    bad = np.flatnonzero(t[1:] <= t[:-1])  # diff(t) <= 0 without a float temporary
    return int(bad[0]) + 1 if bad.size else None


def unwrap_counter(raw: npt.ArrayLike, bits: int) -> npt.NDArray[np.int64]:
    """Cumulative counts from a counter register that wraps at 2**bits.

    Each difference between consecutive readings is taken modulo 2**bits into
    [-2**(bits-1), 2**(bits-1)), so signed and unsigned registers both work,
    provided a wheel never turns more than half the register between samples.

    Args:
        raw: (N,) register readings (integers).
        bits: register width, 2..64.

    Returns:
        (N,) int64 cumulative counts starting at raw[0].
    """
    if not 2 <= bits <= 64:
        raise ValueError(f"counter width must be 2..64 bits, got {bits}")
    values = np.asarray(raw)
    if values.size == 0:
        return np.zeros(0, dtype=np.int64)
    if bits == 64:  # int64 arithmetic already wraps at 2**64
        as_int = values.astype(np.int64)
        return np.concatenate(([as_int[0]], as_int[0] + np.cumsum(np.diff(as_int))))
    modulus = np.int64(1) << np.int64(bits)
    half = modulus >> np.int64(1)
    as_int = values.astype(np.int64)
    steps = (np.diff(as_int) + half) % modulus - half
    return np.concatenate(([as_int[0]], as_int[0] + np.cumsum(steps)))


class CounterUnwrap:
    """:func:`unwrap_counter` for register readings that arrive block by block.

    Args:
        bits: register width, 2..64.
    """

    def __init__(self, bits: int) -> None:
        self.bits = bits
        self._reading: npt.NDArray[np.int64] | None = None  # the last reading, and its count
        self._count: npt.NDArray[np.int64] | None = None

    def counts(self, raw: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """(n,) int64 cumulative counts of the next readings, summed on from the last."""
        values = np.asarray(raw).astype(np.int64)
        if self._reading is None or self._count is None:
            counts = unwrap_counter(values, self.bits)
        else:  # the same steps from the last reading, summed on from its count (exact)
            with_before = unwrap_counter(np.concatenate((self._reading, values)), self.bits)
            counts = self._count + (with_before[1:] - with_before[0])
        if values.shape[0]:
            self._reading, self._count = values[-1:], counts[-1:]
        return counts


class PositionKind(enum.Enum):
    """What the position of a sample counts, for messages that point at it."""

    LINE = "line"  # physical line of a text file, the first line is 1
    MESSAGE = "message"  # message on a topic, the first message is 0
    SAMPLE = "sample"  # sample of the series itself, from 0 (nothing better known)


@dataclass(frozen=True)
class Positions:
    """Where each sample of a series sits in its file or topic.

    Kept cheap: ``numbers`` is None while sample i sits at ``first + i`` (no comment
    line, blank line or dropped duplicate in between), an int64 array otherwise.

    Attributes:
        kind: what a position counts (lines, messages).
        first: the position of sample 0 when ``numbers`` is None.
        numbers: (N,) the position of each sample, or None.
    """

    kind: PositionKind = PositionKind.SAMPLE
    first: int = 0
    numbers: IntArray | None = None

    def of(self, i: int) -> int:
        """The position of sample ``i``."""
        return self.first + i if self.numbers is None else int(self.numbers[i])

    def name(self, i: int) -> str:
        """Sample ``i`` as a message names it, e.g. ``line 17`` or ``message 16``."""
        return f"{self.kind.value} {self.of(i)}"

    def block(self, start: int, stop: int) -> Positions:
        """The positions of samples ``start .. stop-1``, numbered from 0 again."""
        if self.numbers is None:
            return Positions(self.kind, self.first + start)
        return Positions(self.kind, self.first, self.numbers[start:stop])

    def kept(self, keep: npt.NDArray[np.bool_]) -> Positions:
        """The positions of the samples where ``keep`` (N,) is True."""
        if bool(np.all(keep)):
            return self
        index = np.flatnonzero(keep)
        numbers = self.first + index if self.numbers is None else self.numbers[index]
        return Positions(self.kind, self.first, numbers.astype(np.int64))


@dataclass(frozen=True)
class SampleOrigin:
    """Where a log's wheel samples came from and how the reader took them.

    Readers attach it to the wheel data so that the plausibility check that follows
    the conversion to counts (:mod:`odocov.plausibility`) can name the line or the
    message of an impossible step and the reader flag that would fix it.

    Attributes:
        source: what the samples were read from, named relative to the log
            (``Log.source``): a file (``encoders.csv``) or a topic (``topic /wheels``).
        positions: where each sample sits in it.
        deltas_summed: the values were ticks per sample that the reader summed
            (``--counts delta``), not counter readings.
        counts_given: the user said how to read the values (``--counts``): the check
            does not guess that they are the other kind.
        counter_bits: the register width the reader unwrapped with (``--counter-bits``).
        max_wheel_speed_mps: the fastest a wheel rim moves [m/s] (``--max-wheel-speed``).
    """

    source: str
    positions: Positions = field(default_factory=Positions)
    deltas_summed: bool = False
    counts_given: bool = False
    counter_bits: int | None = None
    max_wheel_speed_mps: float = DEFAULT_MAX_WHEEL_SPEED_MPS

    def where(self, i: int) -> str:
        """Sample ``i`` as a message names it, e.g. ``encoders.csv, line 17``."""
        return f"{self.source}, {self.positions.name(i)}"


def _same(a: npt.NDArray[np.generic], b: npt.NDArray[np.generic]) -> npt.NDArray[np.bool_]:
    """Element-wise equality in which NaN equals NaN (an unknown value repeated)."""
    equal: npt.NDArray[np.bool_] = a == b
    if a.dtype.kind == "f":
        equal |= np.isnan(a) & np.isnan(b)
    return equal


def _seconds_text(t: np.generic, seconds_per_unit: float) -> str:
    """A time for a message: as typed for seconds, to the nanosecond otherwise."""
    if seconds_per_unit == 1.0:
        return repr(float(t))
    return f"{float(t) * seconds_per_unit:.9f}"


class Duplicates:
    """The one duplicate policy of every reader, for samples read block by block.

    Consecutive samples with the same time and the same values (a recorder that wrote
    a row or a message twice) are reduced to the first of them; the same time with
    different values cannot be resolved and is an error naming both samples. Times
    that go backwards are left to the caller's check of increasing time. The last
    sample of a block is compared with the first of the next.

    Args:
        source: the file or topic the note and the error begin with (e.g.
            ``run/encoders.csv`` or ``run.mcap, topic /wheels``; None: neither names one).
        what: what a sample is called in the note (``rows``, ``messages``).
        seconds_per_unit: turns the times into seconds for the message (1e-9 for
            nanoseconds; times are compared as given, so integer nanoseconds stay exact).
    """

    def __init__(
        self, source: str | None = None, what: str = "samples", seconds_per_unit: float = 1.0
    ) -> None:
        self.source = source
        self.what = what
        self.seconds_per_unit = seconds_per_unit
        self.dropped = 0
        self.first_dropped: str | None = None  # where the first dropped sample was
        self._last: tuple[npt.NDArray[np.generic], list[npt.NDArray[np.generic]], str] | None
        self._last = None

    def keep(
        self,
        t_s: npt.ArrayLike,
        columns: Sequence[npt.ArrayLike],
        positions: Positions | None = None,
    ) -> npt.NDArray[np.bool_]:
        """(N,) True for the samples of the next block to keep.

        Args:
            t_s: (N,) sample times of the block, in the order read.
            columns: the values of each sample, each (N,) (NaN equals NaN).
            positions: where each sample of the block sits (default: sample numbers).

        Raises:
            LogFormatError: two consecutive samples have the same time and different values.
        """
        t = np.asarray(t_s).reshape(-1)
        values = [np.asarray(c) for c in columns]
        where = positions or Positions()
        n = t.shape[0]
        keep = np.ones(n, dtype=bool)
        if n == 0:
            return keep
        last, self._last = self._last, (t[-1:], [v[-1:] for v in values], where.name(n - 1))
        if last is not None:  # the sample before the block
            t = np.concatenate((last[0], t))
            values = [np.concatenate((a, v)) for a, v in zip(last[1], values, strict=True)]
        repeat = t[1:] == t[:-1]
        if not np.any(repeat):
            return keep
        index = np.flatnonzero(repeat)  # sample index + 1 repeats the time of sample index
        same = np.ones(index.shape[0], dtype=bool)
        for column in values:
            same &= _same(column[index + 1], column[index])
        shift = 0 if last is None else 1  # index i of ``t`` is sample i - shift of the block

        def name(i: int) -> str:
            return where.name(i - shift) if i >= shift else last[2]  # type: ignore[index]

        if not np.all(same):
            i = int(index[np.flatnonzero(~same)[0]])
            prefix = "" if self.source is None else f"{self.source}: "
            raise LogFormatError(
                f"{prefix}{name(i)} and {name(i + 1)} have the same time"
                f" {_seconds_text(t[i], self.seconds_per_unit)} s but different values"
            )
        keep[index + 1 - shift] = False
        if self.first_dropped is None:
            self.first_dropped = name(int(index[0]) + 1)
        self.dropped += int(index.shape[0])
        return keep

    @property
    def note(self) -> str | None:
        """How many samples were dropped and where the first was (None when none was)."""
        if not self.dropped:
            return None
        prefix = "" if self.source is None else f"{self.source}: "
        return (
            f"{prefix}{self.dropped} exact duplicate {self.what} dropped (same time and values"
            f" as the one before; the first at {self.first_dropped})"
        )


def dedupe(
    t_s: npt.ArrayLike,
    columns: Sequence[npt.ArrayLike],
    *,
    source: str | None = None,
    positions: Positions | None = None,
    what: str = "samples",
    seconds_per_unit: float = 1.0,
) -> tuple[npt.NDArray[np.bool_], str | None]:
    """The one duplicate policy of every reader (:class:`Duplicates`) on samples held whole.

    Args:
        t_s: (N,) sample times in the order read, compared as given (integer
            nanoseconds stay exact); ``seconds_per_unit`` turns them into seconds for
            the message (1e-9 for nanoseconds).
        columns: the values of each sample, each (N,) (NaN equals NaN).
        source: the file or topic the note and the error begin with (e.g.
            ``run/encoders.csv`` or ``run.mcap, topic /wheels``; None: neither names one).
        positions: where each sample sits, for the messages (default: sample numbers).
        what: what a sample is called in the note (``rows``, ``messages``).

    Returns:
        (N,) True for the samples to keep, and a note saying how many were dropped
        and where the first was (None when nothing was dropped).

    Raises:
        LogFormatError: two consecutive samples have the same time and different values.
    """
    policy = Duplicates(source, what, seconds_per_unit)
    keep = policy.keep(t_s, columns, positions)
    return keep, policy.note


class WheelUnit(enum.Enum):
    """What the left and right values of :class:`EncoderSamples` measure."""

    COUNTS = "counts"  # encoder counts: tick topics, CSV counters, integer message fields
    RADIANS = "radians"  # wheel angles: sensor_msgs/JointState positions


class _TimeSeries:
    """Length and time span of wheel data held in memory (``t_s``: (N,) times [s])."""

    t_s: FloatArray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def t_first_s(self) -> float:
        """Time of the first sample [s] (there must be one)."""
        return float(self.t_s[0])

    @property
    def t_last_s(self) -> float:
        """Time of the last sample [s] (there must be one)."""
        return float(self.t_s[-1])


@dataclass(frozen=True)
class EncoderSamples(_TimeSeries):
    """Cumulative wheel readings in time: encoder counts or wheel angles.

    Attributes:
        t_s: (N,) sample times in seconds, strictly increasing.
        left: (N,) cumulative left-wheel reading in ``unit``: int64 when given as
            integers (counter readings, exact to 2**63), float64 otherwise (angles,
            counts derived from odometry).
        right: (N,) cumulative right-wheel reading in ``unit``.
        unit: counts, or wheel angles in radians (which become counts with n0 / 2π,
            :func:`odocov.wheels.encoder_counts`).
        origin: where the samples came from and how they were read (None: unknown).
    """

    t_s: FloatArray
    left: CountArray
    right: CountArray
    unit: WheelUnit = WheelUnit.COUNTS
    origin: SampleOrigin | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", _frozen(self.t_s))
        for name in ("left", "right"):
            value = getattr(self, name)
            frozen = _frozen_counts(value) if self.unit is WheelUnit.COUNTS else _frozen(value)
            object.__setattr__(self, name, frozen)
        if not (self.t_s.shape == self.left.shape == self.right.shape):
            raise ValueError("t_s, left and right must have the same length")

    def require_counts(self) -> None:
        """Raise ValueError unless the samples are counts."""
        if self.unit is not WheelUnit.COUNTS:
            raise ValueError(
                f"these encoder samples are in {self.unit.value}, not counts;"
                " convert them with odocov.wheels.encoder_counts"
            )

    def counts_at(self, t_s: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Right and left cumulative counts at times inside the log, linearly interpolated.

        Returns:
            (right, left), each with the shape of ``t_s``.

        Raises:
            ValueError: the samples are not counts (convert them with
                :func:`odocov.wheels.encoder_counts` first).
        """
        self.require_counts()
        t = np.asarray(t_s, dtype=np.float64)
        right, left = (c.astype(np.float64, copy=False) for c in (self.right, self.left))
        return np.interp(t, self.t_s, right), np.interp(t, self.t_s, left)


@dataclass(frozen=True)
class OdometryTrack(_TimeSeries):
    """Poses the drive controller integrated and published (``nav_msgs/Odometry``), in time.

    The stand-in for wheel data in a log without raw counts; its increments become
    equivalent wheel counts in :func:`odocov.wheels.encoder_counts`.

    Attributes:
        t_s: (N,) pose times in seconds, strictly increasing.
        pose: (N, 3) [x, y, yaw] in metres and radians (yaw as published, in (-π, π]).
        origin: where the poses came from and how they were read (None: unknown).
    """

    t_s: FloatArray
    pose: FloatArray
    origin: SampleOrigin | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", _frozen(self.t_s))
        object.__setattr__(self, "pose", _frozen(self.pose, (3,)))
        if self.pose.shape[0] != self.t_s.shape[0]:
            raise ValueError("t_s and pose must have the same length")


#: What a log holds of the wheels: counts or angles, or the controller's odometry.
#: Both have ``t_s`` (N,) and a length, which is all a caller needs before conversion.
WheelData: TypeAlias = EncoderSamples | OdometryTrack


@dataclass(frozen=True)
class SampleBlock:
    """Consecutive encoder counts of a log, in time order: what the data path works on.

    Attributes:
        first: index of the block's first sample in the log.
        t_s: (n,) sample times [s].
        left, right: (n,) cumulative counts (int64 as read from counters, else float64).
        origin: where the samples came from; its positions name the block's samples,
            the first being 0 (None: samples are named by their index in the log).
    """

    first: int
    t_s: FloatArray
    left: CountArray
    right: CountArray
    origin: SampleOrigin | None = None

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    def where(self, i: int) -> str:
        """Sample ``i`` of the block as a message names it (``encoders.csv, line 17``)."""
        return f"sample {self.first + i}" if self.origin is None else self.origin.where(i)


def sample_blocks(
    counts: EncoderSamples, size: int = 1 << 16, origin: SampleOrigin | None = None
) -> Iterator[SampleBlock]:
    """In-memory counts as blocks of ``size`` samples (views, no copies).

    Args:
        counts: the samples, in counts.
        size: samples per block.
        origin: names the samples (default: the counts' own); counts converted from
            angles or odometry are named by the data they came from.
    """
    origin = counts.origin if origin is None else origin
    for start in range(0, len(counts), size):
        stop = min(start + size, len(counts))
        part = None
        if origin is not None:
            part = SampleOrigin(
                origin.source,
                origin.positions.block(start, stop),
                origin.deltas_summed,
                origin.counts_given,
                origin.counter_bits,
                origin.max_wheel_speed_mps,
            )
        yield SampleBlock(
            start, counts.t_s[start:stop], counts.left[start:stop], counts.right[start:stop], part
        )


@dataclass(frozen=True)
class WheelBlock:
    """Consecutive samples of a log's wheel data, as a :class:`WheelStream` hands them out.

    Attributes:
        first: index of the block's first sample in the log.
        data: the samples; ``data.origin.positions`` name them, the first being 0.
    """

    first: int
    data: WheelData


@dataclass(frozen=True)
class NonFinite:
    """The first sample of a log's wheel data holding a value that is not finite.

    Attributes:
        index: the sample's index (0 = the first).
        column: ``t``, ``left``, ``right`` (encoder samples) or ``x``, ``y``, ``theta``.
        value: the value.
        t_s: the sample's time [s] (may itself be the value that is not finite).
    """

    index: int
    column: str
    value: float
    t_s: float


def first_nonfinite(data: WheelData, first: int = 0) -> NonFinite | None:
    """The first sample of ``data`` with a value that is not finite, or None.

    Args:
        data: encoder samples or an odometry track.
        first: the index of ``data``'s first sample in its log.
    """
    if isinstance(data, EncoderSamples):
        columns = {"t": data.t_s, "left": data.left, "right": data.right}
    else:
        columns = {"t": data.t_s, "x": data.pose[:, 0], "y": data.pose[:, 1]}
        columns["theta"] = data.pose[:, 2]
    bad: npt.NDArray[np.bool_] | None = None
    for values in columns.values():
        if values.dtype.kind == "f":
            here = ~np.isfinite(values)
            bad = here if bad is None else bad | here
    if bad is None or not bad.any():
        return None
    i = int(np.argmax(bad))
    name, values = next((n, v) for n, v in columns.items() if not np.isfinite(v[i]))
    return NonFinite(first + i, name, float(values[i]), float(data.t_s[i]))


@dataclass(frozen=True, eq=False)
class WheelStream:
    """A log's wheel data read block by block, for logs too long to hold in memory.

    Readers return one for a long log (:mod:`odocov.io`): they have read it once to
    learn what is here, and read it again whenever its samples are wanted. Everything
    that works on wheel data takes it as well as :data:`WheelData`.

    Attributes:
        unit: what the blocks hold: :class:`EncoderSamples` in counts or radians, or
            (None) an :class:`OdometryTrack`.
        length: N, the number of samples.
        t_first_s, t_last_s: the times of the first and the last sample [s].
        reader: called once per reading; yields the blocks, in time order.
        origin: where the samples come from and how they were read (the positions are
            each block's), or None.
        nonfinite: the first sample holding a value that is not finite, or None.
    """

    unit: WheelUnit | None
    length: int
    t_first_s: float
    t_last_s: float
    reader: Callable[[], Iterator[WheelBlock]]
    origin: SampleOrigin | None = None
    nonfinite: NonFinite | None = None

    def __len__(self) -> int:
        return self.length

    def blocks(self) -> Iterator[WheelBlock]:
        """Read the samples again, block by block.

        Raises:
            LogFormatError: the log reads differently from the first time (it changed).
        """
        count = 0
        last = math.nan
        for block in self.reader():
            if block.first != count:
                break
            count += len(block.data)
            if len(block.data):
                last = block.data.t_last_s
            yield block
        if count != self.length or last != self.t_last_s:
            source = "the log" if self.origin is None else self.origin.source
            raise LogFormatError(
                f"{source}: reads differently from the first time (the file changed while it"
                " was read)"
            )

    def materialize(self) -> WheelData:
        """All samples in memory (for writing a copy, say)."""
        parts = [block.data for block in self.blocks()]
        return join_blocks(parts, self.origin)


def join_blocks(parts: Sequence[WheelData], origin: SampleOrigin | None) -> WheelData:
    """Consecutive blocks of wheel data as one (their positions joined in ``origin``).

    Args:
        parts: blocks of one kind, in time order (at least one).
        origin: the flags of the whole; its positions are replaced by the blocks'.
    """
    joined = None
    if origin is not None:
        joined = SampleOrigin(
            origin.source,
            join_positions([p.origin.positions if p.origin else Positions() for p in parts],
                           [len(p) for p in parts]),
            origin.deltas_summed,
            origin.counts_given,
            origin.counter_bits,
            origin.max_wheel_speed_mps,
        )  # fmt: skip
    t_s = np.concatenate([p.t_s for p in parts])
    if isinstance(parts[0], OdometryTrack):
        pose = np.concatenate([p.pose for p in parts if isinstance(p, OdometryTrack)])
        return OdometryTrack(t_s, pose, origin=joined)
    samples = [p for p in parts if isinstance(p, EncoderSamples)]
    return EncoderSamples(
        t_s,
        np.concatenate([p.left for p in samples]),
        np.concatenate([p.right for p in samples]),
        samples[0].unit,
        origin=joined,
    )


def join_positions(parts: Sequence[Positions], lengths: Sequence[int]) -> Positions:
    """The positions of consecutive blocks as one: an offset while they follow on."""
    kind = parts[0].kind if parts else PositionKind.SAMPLE
    first = parts[0].first if parts else 0
    expected = first
    follow_on = True
    for part, n in zip(parts, lengths, strict=True):
        follow_on &= part.numbers is None and part.first == expected
        expected += n
    if follow_on:
        return Positions(kind, first)
    numbers = np.concatenate(
        [
            np.arange(p.first, p.first + n, dtype=np.int64) if p.numbers is None else p.numbers
            for p, n in zip(parts, lengths, strict=True)
        ]
    )
    return Positions(kind, first, numbers)


@dataclass(frozen=True)
class Fixes:
    """Reference-system fixes (environment-referred poses).

    A fix may know only some of its axes: GPS and many laser or motion-capture poses
    give no heading. ``known`` says which; an unknown axis is NaN in ``pose`` and has a
    zero row and column in ``cov``, and the tests at that fix leave it out.

    Attributes:
        t_s: (M,) fix times in seconds, strictly increasing.
        pose: (M, 3) [x, y, theta] in metres and radians; NaN where an axis is unknown.
        cov: (M, 3, 3) covariance of each fix; zeros where none was given, and in the
            rows and columns of unknown axes.
        has_cov: (M,) True where the fix carried a usable covariance (of its known axes).
        known: (M, 3) True where the fix knows x, y and theta; all True when omitted.
    """

    t_s: FloatArray
    pose: FloatArray
    cov: FloatArray
    has_cov: npt.NDArray[np.bool_]
    known: npt.NDArray[np.bool_] = field(default_factory=lambda: np.zeros((0, 3), dtype=bool))

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_s", _frozen(self.t_s))
        object.__setattr__(self, "pose", _frozen(self.pose, (3,)))
        object.__setattr__(self, "cov", _frozen(self.cov, (3, 3)))
        has_cov = np.array(self.has_cov, dtype=bool)
        has_cov.setflags(write=False)
        object.__setattr__(self, "has_cov", has_cov)
        m = self.t_s.shape[0]
        if not (self.pose.shape[0] == self.cov.shape[0] == has_cov.shape[0] == m):
            raise ValueError("t_s, pose, cov and has_cov must have the same length")
        known = np.array(self.known, dtype=bool).reshape(-1, 3)
        if known.shape[0] == 0:  # omitted: every axis known
            known = np.ones((m, 3), dtype=bool)
        else:
            if known.shape != (m, 3):
                raise ValueError(f"known must have shape ({m}, 3), got {known.shape}")
            pose = np.where(known, self.pose, np.nan)
            cov = self.cov * (known[:, :, None] & known[:, None, :])
            object.__setattr__(self, "pose", _frozen(pose, (3,)))
            object.__setattr__(self, "cov", _frozen(cov, (3, 3)))
        known.setflags(write=False)
        object.__setattr__(self, "known", known)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @staticmethod
    def empty() -> Fixes:
        """No fixes at all."""
        return Fixes(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0, dtype=bool))


@dataclass(frozen=True)
class Log:
    """One recorded run.

    Attributes:
        source: where it was read from (a path), used in messages and reports.
        wheels: the wheel data: encoder counts, wheel angles or an odometry track, in
            memory or (a long log) read block by block.
        fixes: the reference fixes (may be empty).
        notes: remarks a report should carry, e.g. that the input was not raw counts.
    """

    source: str
    wheels: WheelData | WheelStream
    fixes: Fixes = field(default_factory=Fixes.empty)
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class StepSeries:
    """The per-step wheel counts of a run, ready for propagation.

    Attributes:
        t_s: (N+1,) times of the poses X_0..X_N (X_0 at the start time).
        n_right: (N,) right-wheel counts of each step.
        n_left: (N,) left-wheel counts of each step.
        marks: (K,) for each requested time, the index k of the pose X_k at that time.
    """

    t_s: FloatArray
    n_right: FloatArray
    n_left: FloatArray
    marks: npt.NDArray[np.intp]

    @property
    def steps(self) -> int:
        """N, the number of steps."""
        return int(self.n_right.shape[0])


@dataclass(frozen=True)
class StepBlock:
    """Consecutive propagation steps of a run.

    Attributes:
        first: k of the pose X_k before the block's first step.
        t_s: (n,) times of the poses after each step, X_{k+1} .. X_{k+n}.
        n_right, n_left: (n,) right and left wheel counts of each step.
        marks: (m,) the indices of the poses at wanted times placed in the block (X_0
            among them in the first block), increasing.
        mark_t_s: (m,) those wanted times.
    """

    first: int
    t_s: FloatArray
    n_right: FloatArray
    n_left: FloatArray
    marks: npt.NDArray[np.intp]
    mark_t_s: FloatArray

    def __len__(self) -> int:
        return int(self.t_s.shape[0])


class StepGrid:
    """Cut a log's counts into propagation steps from a start time to its end, block by block.

    The run starts at ``t_start`` (default: the first sample). Cumulative counts at
    ``t_start`` and at every time in ``at_times`` are linearly interpolated between
    encoder samples and inserted as extra samples, so the pose at those times is a pose
    of the step series. Feed the count blocks in time order to :meth:`add`, which gives
    the steps each completes.

    Args:
        t_first_s, t_last_s: the times of the log's first and last sample.
        t_start: start time [s], inside the log.
        at_times: (K,) times in [t_start, last sample] where poses are wanted.

    Raises:
        LogFormatError: the start or a wanted time lies outside the encoder log.
    """

    def __init__(
        self,
        t_first_s: float,
        t_last_s: float,
        t_start: float | None = None,
        at_times: npt.ArrayLike = (),
    ) -> None:
        t0 = t_first_s if t_start is None else float(t_start)
        wanted = np.asarray(at_times, dtype=np.float64).reshape(-1)
        outside = ~((wanted >= t0) & (wanted <= t_last_s))  # NaN counts as outside
        if not t_first_s <= t0 <= t_last_s:
            raise LogFormatError(
                f"start time {t0:.6f} s lies outside the encoder log"
                f" [{t_first_s:.6f}, {t_last_s:.6f}] s"
            )
        if np.any(outside):
            bad = float(wanted[outside][0])
            raise LogFormatError(
                f"time {bad:.6f} s lies outside the encoder log [{t0:.6f}, {t_last_s:.6f}] s"
            )
        self.t0 = t0
        self._wanted, self._order = np.unique(wanted, return_inverse=True)
        self._marks = np.zeros(self._wanted.shape[0], dtype=np.intp)
        self._next = 0  # the first wanted time not placed yet
        self._base: dict[str, CountArray] = {}  # int64 counts are taken relative to the first
        self._before: tuple[FloatArray, FloatArray, FloatArray] | None = None  # last sample
        self._last: FloatArray | None = None  # (2,) counts at the last pose so far
        self.steps = 0  # steps so far

    @property
    def started(self) -> bool:
        """Whether the blocks so far reach the start (X_0 is placed)."""
        return self._last is not None

    @property
    def marks(self) -> npt.NDArray[np.intp]:
        """(K,) for each wanted time, in the order given, the index k of its pose X_k."""
        return np.asarray(self._marks[self._order], dtype=np.intp)

    def _relative(self, name: str, counts: CountArray) -> FloatArray:
        """Cumulative counts as float64; int64 counts relative to the log's first, exactly.

        The difference is taken in int64 (exact) and is then exact in float64 as long as
        a run covers fewer than 2**53 counts.
        """
        if counts.dtype == np.int64:
            base = self._base.setdefault(name, counts[:1])
            counts = counts - base
        floats: FloatArray = counts.astype(np.float64, copy=False)
        return floats

    def add(self, block: SampleBlock) -> StepBlock:
        """The steps up to the last sample of ``block`` (the next block of the log)."""
        t = block.t_s
        right, left = self._relative("right", block.right), self._relative("left", block.left)
        before = self._before
        if t.shape[0]:
            self._before = (t[-1:], right[-1:], left[-1:])
        empty = np.zeros(0)
        if t.shape[0] == 0 or t[-1] < self.t0:
            return StepBlock(self.steps, empty, empty, empty, np.zeros(0, dtype=np.intp), empty)
        if before is not None:  # the sample before the block: poses between the two
            t_p, r_p, l_p = before
            t_all = np.concatenate((t_p, t))
            right, left = np.concatenate((r_p, right)), np.concatenate((l_p, left))
        else:
            t_all = t
        starting = self._last is None
        low = -math.inf if starting else float(t_all[0])
        stop = int(np.searchsorted(self._wanted, t[-1], side="right"))
        extra = self._wanted[self._next : stop]  # wanted times after ``low``, up to the block's end
        if starting:
            extra = distinct_sorted(np.concatenate(([self.t0], extra)))
        samples = t[t > max(self.t0, low)]
        poses = samples
        if extra.size:  # merged into the sorted samples (a wanted time may be a sample's)
            at = np.searchsorted(samples, extra)
            known = np.zeros(extra.shape[0], dtype=bool)
            if samples.size:
                known = (at < samples.shape[0]) & (
                    samples[np.minimum(at, samples.size - 1)] == extra
                )
            poses = np.insert(samples, at[~known], extra[~known])
        # Samples keep their exact counts (np.interp returns them exactly).
        counts = np.stack((np.interp(poses, t_all, right), np.interp(poses, t_all, left)))
        if self._last is not None:
            counts = np.concatenate((self._last[:, None], counts), axis=1)
            first_pose = self.steps + 1
        else:
            first_pose = 0
        self._last = counts[:, -1]
        placed = self._wanted[self._next : stop]
        marks = first_pose + np.searchsorted(poses, placed)
        self._marks[self._next : stop] = marks
        self._next = stop
        steps = np.diff(counts, axis=1)
        result = StepBlock(
            self.steps, poses[poses.shape[0] - steps.shape[1] :], steps[0], steps[1],
            marks.astype(np.intp), placed,
        )  # fmt: skip
        self.steps += steps.shape[1]
        return result


def steps_from(
    encoders: EncoderSamples, t_start: float | None = None, at_times: npt.ArrayLike = ()
) -> StepSeries:
    """Cut the encoder log into propagation steps from ``t_start`` to its end.

    The run starts at ``t_start`` (default: the first sample). Cumulative counts at
    ``t_start`` and at every time in ``at_times`` are linearly interpolated between
    encoder samples and inserted as extra samples, so the pose at those
    times is a pose of the step series (:class:`StepGrid` over the whole log).

    Args:
        encoders: the samples, in counts (:func:`odocov.wheels.encoder_counts`).
        t_start: start time in seconds, inside the log.
        at_times: (K,) times in [t_start, last sample] where poses are wanted.

    Raises:
        LogFormatError: a time lies outside the encoder log, or the log has fewer
            than one sample.
        ValueError: the samples are not counts.
    """
    if len(encoders) == 0:
        raise LogFormatError("the log holds no encoder samples")
    grid = StepGrid(encoders.t_first_s, encoders.t_last_s, t_start, at_times)
    encoders.require_counts()
    blocks = [grid.add(b) for b in sample_blocks(encoders, max(len(encoders), 1))]
    return StepSeries(
        t_s=np.concatenate([[grid.t0], *(b.t_s for b in blocks)]),
        n_right=np.concatenate([b.n_right for b in blocks]),
        n_left=np.concatenate([b.n_left for b in blocks]),
        marks=grid.marks,
    )
