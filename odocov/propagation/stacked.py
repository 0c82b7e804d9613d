"""The sigma method for many short runs at once: the numbers each run has alone, bit for bit.

A short log (a few hundred steps) costs a few hundred numpy calls on arrays of a few
hundred numbers, and at that size a call's fixed cost is the time: ``verify`` of a
thousand such logs spent half its time so. :func:`propagate_stacked` propagates a stack
of runs with the same code as one run (:func:`odocov.propagation.exact.exact_chunk` and
:func:`odocov.propagation.kinematics.row_moves`, on (L, n) arrays, one row a run), so
the calls are paid once for the stack.

A run's numbers do not depend on the runs beside it, and are those of
:class:`odocov.propagation.BlockPropagation` with the sigma method, bit for bit
(``tests/propagation/test_stacked.py``):

- the runs are padded at the end with steps of no counts, which move nothing, and every
  sum is a cumulative sum along a run's own row, in the order one run takes it; no pose
  after a run's last step is read;
- the series of the arc's chord factor takes as many terms as the largest heading
  change of the array needs (:func:`odocov.propagation.kinematics.chord_series_terms`),
  so runs are stacked only with runs that need as many terms as they do;
- only runs that one run propagates as one block in the form used here are stacked
  (:data:`MAX_STEPS`): longer ones take the sigma points' anchored form.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams
from odocov.propagation import BlockPropagation, Method, Propagation
from odocov.propagation._blocks import Reckoning, outer_sum
from odocov.propagation.exact import ExactState, exact_chunk
from odocov.propagation.kinematics import (
    ANCHORED_FROM_STEPS,
    TWO_PI,
    Integration,
    chord_series_terms,
    heading_at,
    row_moves,
)
from odocov.propagation.sigma import _moments, sigma_points

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

__all__ = ["MAX_STEPS", "StackedRun", "propagate_alone", "propagate_stacked"]

#: The longest run stacked: one block of the exact recursion and of the sigma points'
#: reckoning, in the row-by-row form (longer runs take the anchored one).
MAX_STEPS = ANCHORED_FROM_STEPS - 1
#: Steps (runs x padded length) of one stack; its sigma points' arrays hold ten times as
#: many numbers (1.3 MB each). 1000 runs of 168 steps took 116 ms in stacks of 2^13 or
#: 2^14 steps, 170-180 ms in stacks of 2^15 to 2^17 (the cache).
STACK_STEPS = 1 << 14


@dataclass(frozen=True)
class StackedRun:
    """One run of a stack.

    Attributes:
        n_right, n_left: (n,) counts of its steps, 1 <= n <= MAX_STEPS.
        keep: (K,) the poses X_k to keep, 1 <= k <= n, increasing and distinct (K >= 1).
        pose0: (3,) X_0.
        cov0: (3, 3) C_0.
    """

    n_right: FloatArray
    n_left: FloatArray
    keep: IndexArray
    pose0: FloatArray
    cov0: FloatArray

    def __post_init__(self) -> None:
        n, keep = self.n_right.shape[0], self.keep
        if not 1 <= n <= MAX_STEPS or self.n_left.shape != self.n_right.shape:
            raise ValueError(f"a stacked run has 1..{MAX_STEPS} steps of both wheels")
        if keep.size == 0 or keep[0] < 1 or keep[-1] > n or np.any(np.diff(keep) <= 0):
            raise ValueError(f"a stacked run keeps poses 1..{n}, increasing")


def propagate_stacked(
    runs: Sequence[StackedRun], params: RobotParams, integration: Integration
) -> list[Propagation]:
    """The sigma method's propagation of each run at its kept poses, in the order given.

    Each is :meth:`odocov.propagation.BlockPropagation.finish` of the run alone
    (``method=Method.SIGMA``, the same parameters and scheme, its counts fed with its
    ``keep``), bit for bit; a single run is propagated so.
    """
    if len(runs) == 1:  # nothing to stack with: the form for one run is the faster
        run = runs[0]
        return [
            propagate_alone(
                run.n_right, run.n_left, run.keep, run.pose0, run.cov0, params, integration
            )
        ]
    out: list[Propagation | None] = [None] * len(runs)
    groups: dict[tuple[int, ...], list[int]] = defaultdict(list)
    for i, key in enumerate(_series_keys(runs, params, integration)):
        groups[key].append(i)
    for members in groups.values():
        members.sort(key=lambda i: runs[i].n_right.shape[0])  # little padding
        first = 0
        while first < len(members):
            longest = runs[members[first]].n_right.shape[0]
            stop = first + 1
            while stop < len(members):  # the next run, padded to its length, still fits
                longest = max(longest, runs[members[stop]].n_right.shape[0])
                if longest * (stop + 1 - first) > STACK_STEPS:
                    break
                stop += 1
            part = members[first:stop]
            stacked = _stack([runs[i] for i in part], params, integration)
            for i, prop in zip(part, stacked, strict=True):
                out[i] = prop
            first = stop
    return [p for p in out if p is not None]


def propagate_alone(
    n_right: FloatArray,
    n_left: FloatArray,
    keep: IndexArray,
    pose0: FloatArray,
    cov0: FloatArray,
    params: RobotParams,
    integration: Integration,
) -> Propagation:
    """One run's sigma-method propagation at the poses ``keep`` (increasing, 0..n),
    by :class:`BlockPropagation`: what a stack gives the run, and what a run that no
    stack takes (no steps, or X_0 kept) is given."""
    prop = BlockPropagation(
        params, method=Method.SIGMA, integration=integration, pose0=pose0, cov0=cov0
    )
    prop.add(n_right, n_left, keep)
    return prop.finish()


def _padded(runs: Sequence[StackedRun]) -> tuple[FloatArray, FloatArray]:
    """(L, N) counts, each run's row padded with steps of no counts."""
    longest = max(r.n_right.shape[0] for r in runs)
    nr, nl = np.zeros((len(runs), longest)), np.zeros((len(runs), longest))
    for row, run in enumerate(runs):
        n = run.n_right.shape[0]
        nr[row, :n], nl[row, :n] = run.n_right, run.n_left
    return nr, nl


def _sigma_rows(params: RobotParams) -> FloatArray:
    """The parameter sets of the sigma points, nominal first (as SigmaReckoning's)."""
    nominal = params.nominal
    return np.vstack((nominal, nominal + sigma_points(params.cov_params)))


def _series_keys(
    runs: Sequence[StackedRun], params: RobotParams, integration: Integration
) -> list[tuple[int, ...]]:
    """For each run, the terms its arc's series take alone: those of the exact
    recursion's heading changes and those of the sigma points' (every set's), with the
    arithmetic of :func:`odocov.propagation._blocks.block_geometry` and :func:`row_moves`."""
    if integration is not Integration.ARC or not runs:
        return [() for _ in runs]
    nr, nl = _padded(runs)
    scale = TWO_PI / params.counts_per_revolution
    a_r, a_l = scale * nr, scale * nl
    rr, rl, b = params.right_wheel_radius_m, params.left_wheel_radius_m, params.wheelbase_m
    half = 0.5 * ((rr * a_r - rl * a_l) / b)
    exact = (half * half).max(axis=1)
    rows = _sigma_rows(params)
    rr_s, rl_s, b_s = rows[:, 0:1, None], rows[:, 1:2, None], rows[:, 2:3, None]
    half_s = 0.5 * ((rr_s * a_r - rl_s * a_l) / b_s)
    sigma = (half_s * half_s).max(axis=(0, 2))
    return [
        chord_series_terms(float(e)) + chord_series_terms(float(s))[:1]
        for e, s in zip(exact, sigma, strict=True)
    ]


def _stack(
    runs: Sequence[StackedRun], params: RobotParams, integration: Integration
) -> list[Propagation]:
    """:func:`propagate_stacked` of runs whose series take the same terms."""
    count = len(runs)
    nr, nl = _padded(runs)
    widest = max(r.keep.shape[0] for r in runs)
    keep = np.empty((count, widest), dtype=np.intp)
    for row, run in enumerate(runs):  # a short row repeats its last pose
        keep[row, : run.keep.shape[0]] = run.keep
        keep[row, run.keep.shape[0] :] = run.keep[-1]
    pose0 = np.array([r.pose0 for r in runs], dtype=np.float64)  # (L, 3)
    cov0 = np.array([r.cov0 for r in runs], dtype=np.float64)  # (L, 3, 3)

    # First order: the exact recursion, every run's values before the block as (L, 1).
    start = Reckoning(pose0[:, 2:3], np.zeros((2, count, 1)), pose0.T[:, :, None].copy())
    state = ExactState(start, np.zeros((3, 3, count, 1)), cov0.transpose(1, 2, 0)[..., None])
    _, pose, sens, rand = exact_chunk(state, nr, nl, params, integration, keep - 1)
    flat_sens, flat_rand = sens.reshape(-1, 3, 3), rand.reshape(-1, 3, 3)
    first_cov = (outer_sum(flat_sens @ params.cov_params, flat_sens) + flat_rand).reshape(
        count, widest, 3, 3
    )

    # The sigma points' dead reckonings: (R, L, n), differences from the nominal set.
    rows = _sigma_rows(params)
    sets = (rows[:, 0:1, None], rows[:, 1:2, None], rows[:, 2:3, None])
    zero = np.zeros((count, 1))
    cum_r = np.cumsum(np.concatenate((zero, nr), axis=1), axis=1)
    cum_l = np.cumsum(np.concatenate((zero, nl), axis=1), axis=1)
    scale = TWO_PI / params.counts_per_revolution
    dx, dy = row_moves(sets, scale, pose0[:, 2:3], nr, nl, cum_r, cum_l, integration, relative=True)
    d = np.empty((rows.shape[0], count, widest, 3))
    steps = np.broadcast_to((keep - 1)[None], (rows.shape[0], count, widest))
    for axis, move in enumerate((dx, dy)):
        d[..., axis] = np.take_along_axis(np.cumsum(move, axis=-1), steps, -1)
    turn_r = scale * np.take_along_axis(cum_r, keep, 1)
    turn_l = scale * np.take_along_axis(cum_l, keep, 1)
    d[..., 2] = heading_at(pose0[:, 2:3], sets[0], sets[1], sets[2], turn_r, turn_l)
    d[1:, ..., 2] -= d[0, ..., 2]
    moments = _moments(d[1:].reshape(rows.shape[0] - 1, count * widest, 3))
    shift = moments.shift.reshape(count, widest, 3)
    c_eps = moments.cov.reshape(count, widest, 3, 3)
    loadings = moments.loadings.reshape(count, widest, 3, 9)

    out = []
    for row, run in enumerate(runs):
        k = run.keep.shape[0]
        arrays = (
            pose[row, :k].copy(), (c_eps[row, :k] + rand[row, :k]), sens[row, :k].copy(),
            rand[row, :k].copy(), shift[row, :k].copy(), first_cov[row, :k].copy(),
            loadings[row, :k].copy(), run.keep.copy(),
        )  # fmt: skip
        for arr in arrays:
            arr.setflags(write=False)
        p, cov, a, r, m, fo, u, index = arrays
        prop = Propagation(
            Method.SIGMA, integration, run.n_right.shape[0], index, p, cov,
            sensitivity=a, random_cov=r, mean_shift=m, first_order_cov=fo, loadings=u,
        )  # fmt: skip
        out.append(prop)
    return out
