"""The data path of a replay: a log's wheel samples to poses and covariances, block by block.

One reading of the wheel data does everything (:func:`propagate_log`): the samples
become encoder counts (:func:`odocov.wheels.count_blocks`), every step is held against
the fastest a wheel can move (:class:`odocov.plausibility.TravelCheck`), the run is cut
into steps from its start with the wanted times inserted (:class:`odocov.log.StepGrid`),
and the steps are propagated (:class:`odocov.propagation.BlockPropagation`) together
with the sigma points of the linearisation check. Only the poses asked for are kept, so
the memory a replay needs is a constant (a few blocks of 65536 steps) plus those poses,
whether the log is in memory or read block by block (:class:`odocov.log.WheelStream`);
the numbers are the same either way. A short log can instead be read whole into its
steps (:func:`read_short`) and propagated in a stack with others
(:mod:`odocov.propagation.stacked`), again with the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov._arrays import unique_indices
from odocov.errors import LogFormatError
from odocov.log import SampleBlock, StepBlock, StepGrid, WheelData, WheelStream
from odocov.params import RobotParams
from odocov.plausibility import TravelCheck, wheel_unit
from odocov.propagation import (
    BlockPropagation,
    Integration,
    Method,
    Propagation,
    SigmaReckoning,
)
from odocov.propagation.sigma import Comparison
from odocov.propagation.stacked import MAX_STEPS, StackedRun, propagate_alone
from odocov.wheels import count_blocks

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

__all__ = ["Kept", "ShortRun", "propagate_log", "read_short"]


@dataclass(frozen=True)
class Kept:
    """The poses a replay kept, and where the wanted ones are among them.

    Attributes:
        steps: N, the number of steps from the start to the last sample.
        prop: the method's propagation at the kept poses (increasing k).
        t_s: (K,) the time of each kept pose [s].
        counts: (K, 2) right and left counts of the step that ends at each kept pose
            (NaN for X_0).
        marks: for each wanted time, in the order given, the k of its pose.
        track: the k of the track's poses (every n-th and the last), or None.
        check_step: the k of the linearisation check.
        check: first order and sigma points there.
    """

    steps: int
    prop: Propagation
    t_s: FloatArray
    counts: FloatArray
    marks: IndexArray
    track: IndexArray | None
    check_step: int
    check: Comparison

    def rows(self, k: npt.ArrayLike) -> IndexArray:
        """The rows of ``prop`` that hold the poses k (each must have been kept)."""
        return np.asarray(np.searchsorted(self.prop.index, k), dtype=np.intp)


class _Keeper:
    """Which poses to keep as the steps arrive: wanted times, the track, a range, the check."""

    def __init__(
        self,
        track_every: int | None,
        keep_range: tuple[int, int] | None,
        check_time: float | None,
    ) -> None:
        self.track_every = track_every
        self.keep_range = keep_range
        self.check_time = check_time
        self.check_step: int | None = None
        self.begun = False  # X_0 was placed
        self.last = -1  # the last pose kept
        self.t: list[FloatArray] = []
        self.counts: list[FloatArray] = []

    def among(self, block: StepBlock, t0: float) -> tuple[IndexArray, bool]:
        """The poses to keep among those the block places (X_0 with the first block), and
        whether the check is one of them."""
        first, n = block.first, len(block)
        low = first + 1 if self.begun else 0
        self.begun = True
        picks = [block.marks]
        if self.track_every is not None:
            every = self.track_every
            picks.append(np.arange(-(-low // every) * every, first + n + 1, every, dtype=np.intp))
        if self.keep_range is not None:
            lo, hi = max(self.keep_range[0], low), min(self.keep_range[1], first + n)
            picks.append(np.arange(lo, hi + 1, dtype=np.intp))
        checked = False
        if self.check_time is not None and self.check_step is None:
            placed = np.flatnonzero(block.mark_t_s == self.check_time)
            if placed.size:
                self.check_step = int(block.marks[placed[0]])
                checked = True
        keep = unique_indices(np.concatenate(picks))
        keep = keep[keep > self.last]
        if keep.size:
            self._note(keep, block, t0)
        return keep, checked

    def _note(self, keep: IndexArray, block: StepBlock, t0: float) -> None:
        """The times and step counts of the kept poses."""
        at = keep - block.first - 1  # the step that ends at each; -1: X_0
        step = at >= 0
        t = np.full(keep.shape[0], t0)
        counts = np.full((keep.shape[0], 2), np.nan)
        t[step] = block.t_s[at[step]]
        counts[step, 0] = block.n_right[at[step]]
        counts[step, 1] = block.n_left[at[step]]
        self.t.append(t)
        self.counts.append(counts)
        self.last = int(keep[-1])

    def end(self, steps: int, last_t: float, last_counts: FloatArray) -> IndexArray:
        """The last pose, unless it was kept already."""
        if self.last >= steps:
            return np.zeros(0, dtype=np.intp)
        self.t.append(np.array([last_t]))
        self.counts.append(last_counts.reshape(1, 2))
        self.last = steps
        return np.array([steps], dtype=np.intp)


class _Reading:
    """One reading of a log's wheel data from the start: the samples' check, the step
    grid and the poses to keep, block by block (what every propagation of it shares)."""

    def __init__(
        self,
        wheels: WheelData | WheelStream,
        params: RobotParams,
        integration: Integration,
        t_start: float,
        at_times: FloatArray,
        track_every: int | None,
        check_time: float | None,
        keep_range: tuple[int, int] | None,
        watch: Callable[[SampleBlock], None] | None,
    ) -> None:
        unit = wheels.unit if isinstance(wheels, WheelStream) else wheel_unit(wheels)
        self.check = TravelCheck(unit, wheels.origin, params)
        self.wheels, self.params, self.integration = wheels, params, integration
        self.watch = watch
        try:
            self.grid = StepGrid(wheels.t_first_s, wheels.t_last_s, t_start, at_times)
        except LogFormatError:  # the samples are checked first, as they always were
            for block in self._again():
                self.check.add(block)
            self.check.finish(self._again)
            raise
        self.keeper = _Keeper(track_every, keep_range, check_time)
        self.track_every = track_every
        self.last_t, self.last_counts = t_start, np.full(2, np.nan)

    def _again(self) -> Iterator[SampleBlock]:
        return count_blocks(self.wheels, self.params, integration=self.integration)

    def blocks(self) -> Iterator[tuple[StepBlock, IndexArray, list[int]]]:
        """For each block from the one that reaches the start: its steps, the poses
        among them to keep, and the check's pose if it is one of them. The samples are
        checked as they go, and once more as a whole at the end."""
        for block in self._again():
            self.check.add(block)
            if self.watch is not None:
                self.watch(block)
            steps = self.grid.add(block)
            if not self.grid.started:
                continue
            keep, checked = self.keeper.among(steps, self.grid.t0)
            check_step = self.keeper.check_step
            yield steps, keep, [check_step] if checked and check_step is not None else []
            if len(steps):
                self.last_t = float(steps.t_s[-1])
                self.last_counts = np.array([steps.n_right[-1], steps.n_left[-1]])
        self.check.finish(self._again)

    def end(self) -> IndexArray:
        """The last pose to keep, unless it was kept already (after :meth:`blocks`)."""
        return self.keeper.end(self.grid.steps, self.last_t, self.last_counts)

    @property
    def check_step(self) -> int:
        """The k of the linearisation check (after :meth:`blocks`)."""
        n = self.grid.steps
        return n if self.keeper.check_step is None else self.keeper.check_step

    def kept(self, prop: Propagation, check: Comparison) -> Kept:
        """The replay's result, from the propagation at the kept poses."""
        n = self.grid.steps
        track = None
        if self.track_every is not None:
            track = unique_indices(np.append(np.arange(0, n + 1, self.track_every), n))
        return Kept(
            steps=n,
            prop=prop,
            t_s=np.concatenate(self.keeper.t),
            counts=np.concatenate(self.keeper.counts),
            marks=self.grid.marks,
            track=track,
            check_step=self.check_step,
            check=check,
        )


def propagate_log(
    wheels: WheelData | WheelStream,
    params: RobotParams,
    method: Method,
    *,
    integration: Integration,
    pose0: FloatArray,
    cov0: FloatArray,
    t_start: float,
    at_times: FloatArray,
    track_every: int | None = None,
    check_time: float | None = None,
    keep_range: tuple[int, int] | None = None,
    watch: Callable[[SampleBlock], None] | None = None,
) -> Kept:
    """Replay a log's wheel data from ``t_start`` to its last sample, in one reading.

    Besides the method, the linearisation check is made at one pose (the endpoint, or
    the pose at ``check_time``): whichever of first order and sigma points the method
    lacks is propagated along.

    Args:
        wheels: the log's wheel data (in memory, or a stream read block by block).
        params: robot parameters and their uncertainty.
        method: EXACT, PAPER or SIGMA.
        integration: the scheme of each step.
        pose0, cov0: X_0 (3,) and C_0 (3, 3).
        t_start: the start time [s].
        at_times: (K,) times [s] whose poses are wanted.
        track_every: keep every n-th pose and the last; None keeps none.
        check_time: the time of the check, one of ``at_times``; None: the endpoint.
        keep_range: (lo, hi): keep every pose X_lo .. X_hi too.
        watch: called with every block of counts, from the log's first sample to its
            last, once each, in time order (verify's fingerprint reads them so).

    Raises:
        LogFormatError: the start or a wanted time lies outside the encoder log, or a
            step no wheel can make (without the log's name: the caller adds it).
    """
    reading = _Reading(
        wheels, params, integration, t_start, at_times, track_every, check_time, keep_range,
        watch,
    )  # fmt: skip
    run = BlockPropagation(params, method=method, integration=integration, pose0=pose0, cov0=cov0)
    # The linearisation check: the sigma points, and for the paper's method first order.
    sigma = SigmaReckoning(params, integration, pose0) if method is not Method.SIGMA else None
    exact = None
    if method is Method.PAPER:
        exact = BlockPropagation(params, integration=integration, pose0=pose0, cov0=cov0)
    running = [r for r in (run, sigma, exact) if r is not None]
    try:
        for steps, keep, check_keep in reading.blocks():
            run.add(steps.n_right, steps.n_left, keep)
            for other in (sigma, exact):
                if other is not None:
                    other.add(steps.n_right, steps.n_left, check_keep)
        prop = run.finish(reading.end())
        check_step = reading.check_step
        at_end = [check_step] if reading.keeper.check_step is None else []  # at the endpoint
        row = int(np.searchsorted(prop.index, check_step))
        if sigma is None:  # the sigma method has both
            comparison = prop.comparison(row)
        else:
            moments = sigma.finish(at_end)
            first = prop.take(slice(row, row + 1)) if exact is None else exact.finish(at_end)
            if first.random_cov is None:
                raise ValueError("the check needs the exact method's random part")
            comparison = Comparison(
                first.cov[0], moments.cov[0] + first.random_cov[0], moments.shift[0]
            )
        return reading.kept(prop, comparison)
    finally:  # stops the sigma points' worker threads of a run given up (none after finish)
        for reckoning in running:
            reckoning.close()


class ShortRun:
    """A short log's steps, read whole for the sigma method: a run to propagate in a stack
    with others (:func:`odocov.propagation.stacked.propagate_stacked`), then :meth:`kept`.

    Made by :func:`read_short`; the numbers are those of :func:`propagate_log`.
    """

    def __init__(self, reading: _Reading, run: StackedRun | None, alone: Propagation | None):
        self._reading = reading
        #: The run for a stack; None when it cannot go in one (no steps), and then
        #: :attr:`alone` holds its propagation.
        self.run = run
        self.alone = alone

    def kept(self, prop: Propagation | None = None) -> Kept:
        """The replay's result, from the stack's propagation of :attr:`run` (or alone)."""
        prop = self.alone if prop is None else prop
        if prop is None:
            raise ValueError("a stacked run needs its propagation")
        row = int(np.searchsorted(prop.index, self._reading.check_step))
        return self._reading.kept(prop, prop.comparison(row))


def read_short(
    wheels: WheelData | WheelStream,
    params: RobotParams,
    *,
    integration: Integration,
    pose0: FloatArray,
    cov0: FloatArray,
    t_start: float,
    at_times: FloatArray,
    check_time: float | None = None,
    watch: Callable[[SampleBlock], None] | None = None,
) -> ShortRun | None:
    """Read a short log's steps for the sigma method, or None for a log too long to stack.

    The arguments are those of :func:`propagate_log` (``method=Method.SIGMA``, no track
    and no range); a log is short when its samples and the wanted times make at most
    :data:`odocov.propagation.stacked.MAX_STEPS` steps. None is decided before anything
    is read.

    Raises:
        LogFormatError: as :func:`propagate_log`.
    """
    if isinstance(wheels, WheelStream) or len(wheels) + at_times.shape[0] + 1 > MAX_STEPS:
        return None
    reading = _Reading(
        wheels, params, integration, t_start, at_times, None, check_time, None, watch
    )
    rights, lefts, keeps = [], [], []
    for steps, keep, _ in reading.blocks():
        rights.append(steps.n_right)
        lefts.append(steps.n_left)
        keeps.append(keep)
    keeps.append(reading.end())
    n_right = np.concatenate(rights) if rights else np.zeros(0)
    n_left = np.concatenate(lefts) if lefts else np.zeros(0)
    keep = np.concatenate(keeps)
    if n_right.shape[0] and keep[0] >= 1:
        return ShortRun(reading, StackedRun(n_right, n_left, keep, pose0, cov0), None)
    # no steps, or X_0 kept: alone (the same numbers)
    alone = propagate_alone(n_right, n_left, keep, pose0, cov0, params, integration)
    return ShortRun(reading, None, alone)
