"""Plausibility of wheel data: steps no wheel can make are errors that name their likely cause.

A corrupt row (both counters +1e9), a counter register that wraps, or ticks per sample
read as counter readings (or the reverse) replay without complaint into a path that
is nonsense, and a verification then blames the uncertainty. So after a log's wheel
data have become encoder counts (:func:`odocov.wheels.encoder_counts`), every step is
held against the fastest a wheel rim can move, v_max (``--max-wheel-speed``, default
:data:`~odocov.log.DEFAULT_MAX_WHEEL_SPEED_MPS`). With the paper's eq. 1's wheel travel
s = 2π R n / n0 of n counts, step k may move a wheel by at most

    (|n_k| − 1) · 2π R / n0  ≤  v_max · max(Δt_k, median Δt)

(one count of quantisation is always allowed; the median interval stands in for
steps whose time stamps bunch up, as a recorder's do). A step beyond it is an error
that names the sample (file and line, or topic and message) and what it looks like,
checked in this order:

1. ticks per sample summed by the reader (``--counts delta``) whose values, taken as
   counter readings, would be plausible everywhere: ``--counts cumulative``;
2. a jump of nearly ±2^k counts (k = 8, 16, 32) that is plausible modulo 2^k: a
   k-bit counter wrapping, ``--counter-bits k``;
3. a glitch: within :data:`GLITCH_SAMPLES` samples the count comes back to where
   the wheel could plausibly be;
4. otherwise a wheel speed beyond v_max (raise ``--max-wheel-speed`` if the vehicle
   really is that fast).

One mistake makes no impossible step: per-sample ticks read as counter readings give
a vehicle that barely moves. :class:`TravelCheck` tells it from real readings by
four signs that must all hold (:meth:`TravelCheck._ticks`); the user can say
``--counts cumulative`` to rule the guess out.

The check goes through a log block by block (:class:`TravelCheck`), so a log too long
to hold is checked as it is replayed. The median interval is needed only when a step
goes beyond the reach of its own interval, and is then found exactly in bounded
memory (:func:`odocov._median.median`, by reading the times again); an impossible
step is then looked for in one more reading, so the error is the same as if the
whole log were held.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Concatenate, ParamSpec

import numpy as np
import numpy.typing as npt

from odocov._median import median
from odocov.errors import LogFormatError
from odocov.log import (
    DEFAULT_MAX_WHEEL_SPEED_MPS,
    CountArray,
    EncoderSamples,
    SampleBlock,
    SampleOrigin,
    WheelData,
    WheelUnit,
    sample_blocks,
)
from odocov.params import RobotParams

FloatArray = npt.NDArray[np.float64]
P = ParamSpec("P")

#: Register widths whose wrap is recognised.
WRAP_BITS = (8, 16, 32)
#: How many samples a glitch may last before the count comes back.
GLITCH_SAMPLES = 16
#: Ticks read as readings: the readings span this many typical steps ...
TICKS_MIN_SPAN = 4.0
#: ... the ticks, summed, span at least this many times more than the readings do ...
TICKS_SPAN_RATIO = 20.0
#: ... a real distance [m] of wheel travel ...
TICKS_MIN_TRAVEL_M = 0.5
#: ... and the readings turn back at least this often (a share of their non-zero steps).
TICKS_MIN_REVERSAL_SHARE = 0.25
TICKS_MIN_REVERSALS = 10
#: In-memory counts are checked this many samples at a time (bounded temporaries).
_BLOCK = 1 << 20
#: Samples from the first impossible step on that the error looks at (the glitch's end).
_WINDOW = GLITCH_SAMPLES + 2

Blocks = Callable[[], Iterable[SampleBlock]]


@dataclass
class _Carry:
    """The last sample of the block before, so that steps are taken across blocks."""

    t: FloatArray | None = None
    counts: dict[str, CountArray] = field(default_factory=dict)

    def with_previous(self, block: SampleBlock) -> tuple[int, FloatArray, dict[str, CountArray]]:
        """The block's samples after the one before it (if any): the index in the log of
        the first of them, their times and their counts per wheel."""
        counts = {"left": block.left, "right": block.right}
        t, first = block.t_s, block.first
        if self.t is not None:
            t = np.concatenate((self.t, t))
            counts = {name: np.concatenate((self.counts[name], c)) for name, c in counts.items()}
            first -= 1
        if len(block):
            self.t = block.t_s[-1:]
            self.counts = {"left": block.left[-1:], "right": block.right[-1:]}
        return first, t, counts


def _allowed(dt_s: FloatArray, max_speed_mps: float, metres_per_count: float) -> FloatArray:
    """The most counts steps of Δt [s] may make: v_max Δt / (2π R / n0) + 1.

    Non-decreasing in Δt, so the limit at max(Δt, median Δt) is the larger of the limits
    at Δt and at the median.
    """
    return np.asarray(dt_s * max_speed_mps / metres_per_count + 1.0, dtype=np.float64)


def _beyond(steps: FloatArray, allowed: FloatArray) -> npt.NDArray[np.bool_]:
    """Where ``steps`` [counts] go beyond ``allowed`` (one count is always allowed; NaN is not)."""
    return np.asarray(~(np.abs(steps) <= allowed))


@dataclass
class _Suspects:
    """Steps beyond the limit of their own interval: beyond the limit, unless the median
    interval is longer than theirs. Only the largest is kept (and whether one is not a
    number, or has an interval that is not, which is beyond any limit)."""

    largest: float = -math.inf
    nan: bool = False

    def add(self, steps: FloatArray, allowed: FloatArray) -> None:
        beyond = _beyond(steps, allowed)
        if not beyond.any():
            return
        size = np.abs(steps[beyond])
        self.nan |= bool(np.isnan(size).any() or np.isnan(allowed[beyond]).any())
        finite = size[~np.isnan(size)]
        if finite.size:
            self.largest = max(self.largest, float(finite.max()))

    @property
    def found(self) -> bool:
        return self.nan or self.largest > -math.inf

    def beyond(self, allowed_at_median: float) -> bool:
        """Whether one goes beyond the limit at the median interval too."""
        return self.nan or self.largest > allowed_at_median


@dataclass
class _Wheel:
    """One wheel: what a count means, and its figures over the blocks seen so far."""

    name: str
    metres_per_count: float
    steps: _Suspects = field(default_factory=_Suspects)
    # For the signs of ticks read as readings (TravelCheck._ticks):
    readings: _Suspects = field(default_factory=_Suspects)  # each reading taken as a step
    low: float = math.inf  # smallest and largest reading
    high: float = -math.inf
    total: float = 0.0  # the readings summed so far ...
    total_low: float = math.inf  # ... and the smallest and largest sum on the way
    total_high: float = -math.inf
    moving: int = 0  # changes between readings that are not zero ...
    reversals: int = 0  # ... how many of them turn back ...
    direction: float = 0.0  # ... and the sign of the last

    def limit(self, dt_s: float, max_speed_mps: float) -> float:
        """The most counts a step of ``dt_s`` may make."""
        return float(_allowed(np.array(dt_s), max_speed_mps, self.metres_per_count))


class _Window:
    """The samples from the first impossible step on: what its error message looks at.

    Sample 0 starts the step; :data:`_WINDOW` samples at most (where a glitch may end).
    """

    def __init__(self, step: int) -> None:
        self.step = step
        self.t: list[float] = []
        self.counts: dict[str, list[np.generic]] = {"left": [], "right": []}
        self.names: list[str] = []

    @property
    def full(self) -> bool:
        return len(self.t) >= _WINDOW

    def take(
        self,
        block: SampleBlock,
        first: int,
        t: FloatArray,
        counts: dict[str, CountArray],
    ) -> None:
        """Take the window's samples among ``t``, the first of which is sample ``first``."""
        start = self.step + len(self.t) - first
        stop = min(t.shape[0], start + _WINDOW - len(self.t))
        for i in range(max(start, 0), stop):
            self.t.append(float(t[i]))
            for name, values in counts.items():
                self.counts[name].append(values[i])
            index = first + i - block.first  # the sample before the block has no name here
            self.names.append(block.where(index) if index >= 0 else "")


class TravelCheck:
    """Hold every step of a log's counts against the fastest a wheel can move, block by block.

    Feed the blocks in time order to :meth:`add`; :meth:`finish` then raises for a step
    no wheel can make, or for readings that look like ticks per sample.

    Args:
        unit: the unit the log's wheel data were read in (None: an odometry track).
        origin: where they came from and how they were read (it names the samples and
            holds the speed limit; None: samples are numbered from 0 and the default
            limit applies).
        params: n0 and the wheel radii: what a count means in metres.
    """

    def __init__(
        self, unit: WheelUnit | None, origin: SampleOrigin | None, params: RobotParams
    ) -> None:
        self.origin = origin
        self.raw_counts = unit is WheelUnit.COUNTS
        self.max_speed_mps = (
            DEFAULT_MAX_WHEEL_SPEED_MPS if origin is None else origin.max_wheel_speed_mps
        )
        n0 = params.counts_per_revolution
        self.wheels = (
            _Wheel("left", 2.0 * math.pi * params.left_wheel_radius_m / n0),
            _Wheel("right", 2.0 * math.pi * params.right_wheel_radius_m / n0),
        )
        # Only readings taken as such by default can be ticks in disguise.
        self.ticks_possible = (
            origin is not None
            and self.raw_counts
            and not (origin.counts_given or origin.deltas_summed)
            and origin.counter_bits is None
        )
        self.samples = 0
        self.longest_s = -math.inf  # the longest interval
        self._carry = _Carry()
        self._median_s: float | None = None
        # The readings of blocks whose other figures of the signs of ticks wait.
        self._pending: list[tuple[_Wheel, CountArray, FloatArray, int]] = []

    def add(self, block: SampleBlock) -> None:
        """Take the next block of samples."""
        _, t, counts = self._carry.with_previous(block)
        self.samples += len(block)
        dt = np.diff(t)
        if dt.size:
            self.longest_s = max(self.longest_s, float(dt.max()))
        for wheel in self.wheels:
            allowed = _allowed(dt, self.max_speed_mps, wheel.metres_per_count)
            wheel.steps.add(np.diff(counts[wheel.name]).astype(np.float64), allowed)
            if self.ticks_possible and len(block):
                own = counts[wheel.name][counts[wheel.name].shape[0] - len(block) :]
                wheel.low = min(wheel.low, float(own.min()))
                wheel.high = max(wheel.high, float(own.max()))
                self._pending.append((wheel, counts[wheel.name], allowed, len(block)))
        if self._pending and self.samples > len(block):  # samples before: not the first
            self._readings_figures()

    def _readings_figures(self) -> None:
        """The other figures of the signs of ticks, of the blocks taken so far. Those of a
        log's first block of samples wait for a second one: a log of one block (a short
        log) needs them only when its readings all lie within a step's reach (a counter's
        leave it within seconds), and most short logs are spared them."""
        for wheel, values, allowed, n in self._pending:
            self._add_readings(wheel, values, allowed, n)
        self._pending = []

    @staticmethod
    def _add_readings(wheel: _Wheel, values: CountArray, allowed: FloatArray, n: int) -> None:
        """The figures of the signs of ticks read as readings besides the smallest and
        largest, from ``values`` (the ``n`` readings of a block, after the one before it)."""
        if n == 0:
            return
        wheel.readings.add(values[1:].astype(np.float64), allowed)  # each reading as a step
        floats = values.astype(np.float64)
        sums = np.cumsum(np.concatenate(([wheel.total], floats[floats.shape[0] - n :])))[1:]
        wheel.total = float(sums[-1])
        wheel.total_low = min(wheel.total_low, float(sums.min()))
        wheel.total_high = max(wheel.total_high, float(sums.max()))
        changes = np.diff(floats)
        moving = changes[changes != 0.0]
        if moving.size:
            direction = np.sign(moving)
            turns = int(np.count_nonzero(direction[1:] != direction[:-1]))
            turns += int(wheel.direction != 0.0 and direction[0] != wheel.direction)
            wheel.reversals += turns
            wheel.direction = float(direction[-1])
            wheel.moving += int(moving.size)

    # -- once every block was seen --------------------------------------------------------

    def finish(self, again: Blocks) -> None:
        """Raise when a step goes beyond reach, or the readings look like ticks per sample.

        Args:
            again: reads the same blocks again; needed only when a step goes beyond the
                limit of its own interval (for the median interval and the error).

        Raises:
            LogFormatError: a step beyond ``--max-wheel-speed``, or readings that look
                like ticks per sample (the message names the sample or the file, and the
                flag that would fix it).
        """
        if self.samples < 2:
            return
        if any(w.steps.found for w in self.wheels):
            floor_s = self.median_interval(again)
            if any(w.steps.beyond(w.limit(floor_s, self.max_speed_mps)) for w in self.wheels):
                raise self._speed_error(again, floor_s)
        if not self.ticks_possible or self.origin is None:
            return
        ticks = self._ticks(again)
        if ticks is not None:
            wheel, span, travel_m = ticks
            raise LogFormatError(
                f"{self.origin.source}: the {wheel.name} counter readings stay within"
                f" {span:.0f} counts ({span * wheel.metres_per_count:.3g} m) and turn back and"
                f" forth, but summed as ticks per sample they travel {travel_m:.3g} m: they"
                " look like ticks per sample; read them with --counts delta (or say --counts"
                " cumulative if they are readings)"
            )

    def median_interval(self, again: Blocks) -> float:
        """The median interval between samples [s] (the times are read again, once)."""
        if self._median_s is None:

            def intervals() -> Iterator[FloatArray]:
                carry = _Carry()
                for block in again():
                    yield np.diff(carry.with_previous(block)[1])

            self._median_s = median(intervals, self.samples - 1)
        return self._median_s

    def _ticks(self, again: Blocks) -> tuple[_Wheel, float, float] | None:
        """Whether counter readings look like ticks per sample read as readings.

        Ticks per sample of a moving vehicle, read as counter readings, are a wheel that
        stays within one step's travel of zero while jittering back and forth around the
        cruising level. All four signs must hold:

        - taken as ticks, every value is a plausible step (within reach, as above);
        - for one wheel, the readings span at least :data:`TICKS_MIN_SPAN` times their
          typical step (a level, not a counter parked at an edge that toggles);
        - the ticks summed span :data:`TICKS_SPAN_RATIO` times the span of the readings,
          and at least :data:`TICKS_MIN_TRAVEL_M` of travel;
        - the readings turn back at least :data:`TICKS_MIN_REVERSALS` times and in at
          least :data:`TICKS_MIN_REVERSAL_SHARE` of their non-zero steps (real counters
          move one way for long stretches).

        Returns:
            The wheel, its span of readings [counts] and its travel as ticks [m], or None.
        """
        speed = self.max_speed_mps
        for wheel in self.wheels:  # the first sign; cheapest first
            if max(abs(wheel.high), abs(wheel.low)) > wheel.limit(self.longest_s, speed):
                return None  # a reading beyond the longest step's reach
        self._readings_figures()
        for wheel in self.wheels:
            if wheel.readings.found:
                floor_s = self.median_interval(again)
                if wheel.readings.beyond(wheel.limit(floor_s, speed)):
                    return None
        for wheel in self.wheels:
            if wheel.moving == 0:
                continue
            span = wheel.high - wheel.low
            m_per_count = wheel.metres_per_count
            travel_m = (wheel.total_high - wheel.total_low) * m_per_count
            turns = max(TICKS_MIN_REVERSALS, TICKS_MIN_REVERSAL_SHARE * wheel.moving)
            if (  # the typical change last: it needs another reading
                travel_m >= max(TICKS_MIN_TRAVEL_M, TICKS_SPAN_RATIO * span * m_per_count)
                and wheel.reversals >= turns
                and span >= TICKS_MIN_SPAN * self._typical_change(wheel, again)
            ):
                return wheel, span, travel_m
        return None

    def _typical_change(self, wheel: _Wheel, again: Blocks) -> float:
        """The median size of a wheel's changes between readings that are not zero."""

        def changes() -> Iterator[FloatArray]:
            carry = _Carry()
            for block in again():
                change = np.diff(carry.with_previous(block)[2][wheel.name].astype(np.float64))
                yield np.abs(change[change != 0.0])

        return median(changes, wheel.moving)

    # -- the error --------------------------------------------------------------------------

    def _first_beyond(self, again: Blocks, floor_s: float) -> tuple[_Window, tuple[_Wheel, ...]]:
        """The samples from the first step beyond reach on, and the wheels that make it."""
        carry = _Carry()
        window: _Window | None = None
        culprits: tuple[_Wheel, ...] = ()
        for block in again():
            first, t, counts = carry.with_previous(block)
            if window is None:
                dt = np.maximum(np.diff(t), floor_s)
                at = {}
                for wheel in self.wheels:
                    allowed = _allowed(dt, self.max_speed_mps, wheel.metres_per_count)
                    beyond = _beyond(np.diff(counts[wheel.name]).astype(np.float64), allowed)
                    if beyond.any():
                        at[wheel.name] = first + int(np.argmax(beyond))
                if not at:
                    continue
                step = min(at.values())
                culprits = tuple(w for w in self.wheels if at.get(w.name) == step)
                window = _Window(step)
            window.take(block, first, t, counts)
            if window.full:
                break
        if window is None:  # the log read differently this time
            raise LogFormatError("the log reads differently from the first time")
        return window, culprits

    def _speed_error(self, again: Blocks, floor_s: float) -> LogFormatError:
        """The error for the first step beyond reach, with what it looks like."""
        window, culprits = self._first_beyond(again, floor_s)
        origin, max_speed_mps = self.origin, self.max_speed_mps
        wheel = culprits[0]
        counts = window.counts[wheel.name]
        step = float(counts[1] - counts[0])  # type: ignore[operator]
        dt = window.t[1] - window.t[0]
        allowed = max_speed_mps * max(dt, floor_s) / wheel.metres_per_count + 1.0
        unit = "counts" if self.raw_counts else "m"
        what = _describe_step(wheel, step, dt, unit)
        if len(culprits) == 2:
            what += ", and the right wheel too"
        what += f", faster than a wheel can turn (--max-wheel-speed {max_speed_mps:g} m/s)"

        hint: str | None = None
        summed = self.raw_counts and origin is not None and origin.deltas_summed
        if summed and self._as_readings_plausible(again, floor_s):
            hint = (
                "the values look like counter readings, not ticks per sample: read them with"
                " --counts cumulative"
            )
        if hint is None and self.raw_counts and origin is not None and not origin.deltas_summed:
            hint = _wrap_hint(step, allowed, origin)
        if hint is None and math.isfinite(step):
            j = _glitch_end(culprits, window, max_speed_mps, floor_s)
            if j is not None:
                later = j - 1
                samples = "sample" if later == 1 else "samples"
                hint = f"a glitch: the count comes back {later} {samples} later ({window.names[j]})"
        if hint is None:
            hint = "if the vehicle really is this fast, raise --max-wheel-speed"
        return LogFormatError(f"{window.names[1]}: {what}; {hint}")

    def _as_readings_plausible(self, again: Blocks, floor_s: float) -> bool:
        """Whether per-sample values summed by the reader would be plausible as counter readings.

        The values are the differences of the summed counts (the first value is the first
        count); read as readings, their steps are the second differences.
        """
        carry = _Carry()
        value_before: dict[str, CountArray] = {}
        for block in again():
            _, t, counts = carry.with_previous(block)
            dt = np.maximum(np.diff(t), floor_s)
            for wheel in self.wheels:
                summed = counts[wheel.name]
                if wheel.name in value_before:
                    values = np.concatenate((value_before[wheel.name], np.diff(summed)))
                else:
                    values = np.diff(summed, prepend=0)
                if values.size:
                    value_before[wheel.name] = values[-1:]
                allowed = _allowed(dt, self.max_speed_mps, wheel.metres_per_count)
                if _beyond(np.diff(values).astype(np.float64), allowed).any():
                    return False
        return True


def _glitch_end(
    wheels: tuple[_Wheel, ...], window: _Window, reach_mps: float, floor_s: float
) -> int | None:
    """The sample j > 1 of the window at which every wheel is back within reach of its
    sample 0, or None."""
    t = window.t
    for j in range(2, len(t)):
        reach = reach_mps * max(t[j] - t[0], floor_s)
        back = all(
            (abs(float(window.counts[w.name][j] - window.counts[w.name][0])) - 1.0)  # type: ignore[operator]
            * w.metres_per_count
            <= reach
            for w in wheels
        )
        if back:
            return j
    return None


def _wrap_hint(step: float, allowed: float, origin: SampleOrigin) -> str | None:
    """``--counter-bits k`` when ``step`` is within reach of ±2^k, else None.

    Only registers that can be read at all are candidates: a wheel must turn less than
    half the register between samples (``allowed`` < 2^(k-1)).
    """
    for bits in WRAP_BITS:
        register = 2.0**bits
        if bits == origin.counter_bits or allowed >= register / 2:
            continue
        if abs(abs(step) - register) <= allowed:
            instead = "" if origin.counter_bits is None else f" instead of {origin.counter_bits}"
            return (
                f"a jump of nearly 2^{bits} counts: does the counter wrap at {bits} bits? read"
                f" it with --counter-bits {bits}{instead}"
            )
    return None


def _describe_step(wheel: _Wheel, step: float, dt: float, unit: str) -> str:
    """``the left wheel moves +1000000000 counts (1.41e+05 m) in 0.02 s (7.05e+06 m/s)``."""
    if not math.isfinite(step):
        return f"the {wheel.name} wheel's count is not a finite number"
    metres = abs(step) * wheel.metres_per_count
    amount = f"{step:+.0f} counts ({metres:.3g} m)" if unit == "counts" else f"{metres:.3g} m"
    return f"the {wheel.name} wheel moves {amount} in {dt:.3g} s ({metres / dt:.4g} m/s)"


def wheel_unit(data: WheelData) -> WheelUnit | None:
    """The unit of wheel data as read: counts or radians, or None for an odometry track."""
    return data.unit if isinstance(data, EncoderSamples) else None


def check_wheel_travel(data: WheelData, counts: EncoderSamples, params: RobotParams) -> None:
    """Raise when a log's counts hold a step no wheel can make, naming its likely cause.

    Args:
        data: the log's wheel data as read (its ``origin`` names the samples and says
            how they were read; without one, samples are numbered from 0 and the
            default speed limit applies).
        counts: ``data`` as cumulative encoder counts, (N,) at the same times.
        params: n0 and the wheel radii: what a count means in metres.

    Raises:
        LogFormatError: a step beyond ``--max-wheel-speed``, or readings that look like
            ticks per sample (the message names the sample or the file, and the flag
            that would fix it).
    """
    check = TravelCheck(wheel_unit(data), data.origin, params)

    def blocks() -> Iterator[SampleBlock]:
        return sample_blocks(counts, _BLOCK, origin=data.origin)

    for block in blocks():
        check.add(block)
    check.finish(blocks)


def checked_wheel_travel(
    convert: Callable[Concatenate[WheelData, RobotParams, P], EncoderSamples],
) -> Callable[Concatenate[WheelData, RobotParams, P], EncoderSamples]:
    """Decorate a conversion of wheel data into counts with :func:`check_wheel_travel`."""

    @functools.wraps(convert)
    def checked(
        data: WheelData, params: RobotParams, /, *args: P.args, **kwargs: P.kwargs
    ) -> EncoderSamples:
        counts = convert(data, params, *args, **kwargs)
        check_wheel_travel(data, counts, params)
        return counts

    return checked
