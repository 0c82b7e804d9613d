"""Running sums over one block of steps, kept only where they are needed.

The batch propagations advance a handful of recursions of the form
``v_{k+1} = v_k + inc_k``. Some values are needed *before* every step (they
feed other increments: the cumulative counts, P's heading column); the rest only
at the end of the block and at the requested steps. :class:`Block` gives each kind
with the least work: a cumulative sum where per-step values are needed, a plain sum
otherwise. The per-step sums run in order from the value before the block, exactly as
the streaming form adds one step at a time, so both round alike however long the run.

The same code works on a stack of runs (:mod:`odocov.propagation.stacked`): the steps
are then (L, n) arrays, one row a run (padded at the end with steps of no counts, which
move nothing), a run's values before the block are (L, 1) columns, and ``want`` holds
(L, K) indices, one row a run. A run's numbers in a stack are those it has alone, bit for
bit: every sum is a cumulative sum along its own row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams
from odocov.propagation.kinematics import (
    TWO_PI,
    Increment,
    Integration,
    heading_at,
    increment,
)

FloatArray = npt.NDArray[np.float64]


def outer_sum(left: FloatArray, right: FloatArray) -> FloatArray:
    """L R^T for stacks of small matrices, (K, 3, m) x (K, 3, m) -> (K, 3, 3).

    Summed over the short axis explicitly: much faster than a stacked matmul for
    millions of 3x3 products.
    """
    out = left[:, :, None, 0] * right[:, None, :, 0]
    for j in range(1, left.shape[-1]):
        out += left[:, :, None, j] * right[:, None, :, j]
    return out


class Block:
    """Accumulators for one block of ``n`` steps.

    Args:
        n: number of steps in the block.
        want: (K,) indices j in 0..n-1 of the steps after which values are kept; for a
            stack of runs (L, K), a row of them for each run.
    """

    def __init__(self, n: int, want: npt.NDArray[np.intp]) -> None:
        self.n = n
        self.want = want

    def _at(self, values: FloatArray) -> FloatArray:
        """``values`` (n,) or (L, n) at the wanted indices of each run."""
        if values.ndim == 1:
            return values[self.want]
        return np.take_along_axis(values, self.want, axis=-1)

    def running(
        self, start: float | FloatArray, inc: FloatArray
    ) -> tuple[FloatArray, float | FloatArray, FloatArray]:
        """(value before each step (n,), value after the block, values after the wanted steps).

        Summed in order from ``start`` (start + inc_0, then + inc_1, ...), as one step at
        a time does.
        """
        acc = np.empty(inc.shape[:-1] + (self.n + 1,))
        acc[..., :1] = start
        acc[..., 1:] = inc
        np.cumsum(acc, axis=-1, out=acc)
        end = float(acc[-1]) if acc.ndim == 1 else acc[..., -1:]
        return acc[..., :-1], end, self._at(acc[..., 1:])

    def products(
        self,
        start: float | FloatArray,
        terms: list[tuple[float, FloatArray | float, FloatArray | float]],
    ) -> tuple[float | FloatArray, FloatArray]:
        """Like :meth:`total` for an increment sum_i c_i * u_i * v_i.

        Only the end value is wanted most of the time, and then each term is one dot
        product, with no temporary array.
        """
        if self.want.size or np.ndim(start):
            return self.total(start, sum(c * u * v for c, u, v in terms))
        end = float(start)
        for c, u, v in terms:
            if np.ndim(u) == 0 and np.ndim(v) == 0:
                end += c * float(u) * float(v) * self.n
            elif np.ndim(v) == 0:  # a constant factor: sum the other
                end += c * float(v) * float(np.sum(u))
            elif np.ndim(u) == 0:
                end += c * float(u) * float(np.sum(v))
            else:
                # einsum, not dot or vecdot: those call a threaded BLAS, whose threads
                # cost more to wake than a block takes on a busy 2-core machine.
                end += c * float(np.einsum("i,i->", u, v))
        return end, np.zeros(0)

    def total(
        self, start: float | FloatArray, inc: FloatArray | float
    ) -> tuple[float | FloatArray, FloatArray]:
        """(value after the block, values after the wanted steps)."""
        if np.ndim(inc) == 0:
            at = start + float(inc) * (self.want + 1.0)
            return start + float(inc) * self.n, at.astype(np.float64)
        if np.ndim(start):  # a stack of runs: each row summed in order
            total = np.cumsum(inc, axis=-1)
            return start + total[..., -1:], start + self._at(total)
        if self.want.size == 0:
            return start + float(np.sum(inc)), np.zeros(0)
        total = np.cumsum(inc)
        return start + float(total[-1]), start + total[self.want]


@dataclass(frozen=True)
class Reckoning:
    """Where the dead reckoning of a run stands after some steps.

    Attributes:
        heading0: theta_0, the heading at the start of the run [rad]; (L, 1) for a stack.
        counts: (2,) right and left counts summed since the start (in order); (2, L, 1).
        pose: (3,) [x, y, theta]; (3, L, 1).
    """

    heading0: float | FloatArray
    counts: FloatArray
    pose: FloatArray

    @staticmethod
    def start(pose0: FloatArray) -> Reckoning:
        """The reckoning at X_0."""
        return Reckoning(float(pose0[2]), np.zeros(2), np.array(pose0, dtype=np.float64))


@dataclass(frozen=True)
class BlockGeometry:
    """Per-step kinematics of one block (the paper's eq. 1 and the scheme), shared by the methods.

    Attributes (arrays of shape (n,) unless noted):
        a_r, a_l: wheel rotation of each step [rad].
        s_r, s_l: wheel travel [m]; ds, dtheta: travel and heading change.
        turn_r, turn_l: cumulative wheel rotation since the start of the run, before each
            step [rad]; turn_r_end, turn_l_end after the block; turn_r_at, turn_l_at (K,)
            after the wanted steps.
        heading: heading before each step.
        inc: the steps' increments Phi_k (direction, length, dx, dy, derivatives).
        end: the reckoning after the block.
        pose_at: (K, 3) poses after the wanted steps.

    For a stack of runs (:class:`Block`) the per-step arrays are (L, n), the values
    after the block (L, 1) and those after the wanted steps (L, K); ``pose_at`` (L, K, 3).
    """

    a_r: FloatArray
    a_l: FloatArray
    s_r: FloatArray
    s_l: FloatArray
    ds: FloatArray
    dtheta: FloatArray
    turn_r: FloatArray
    turn_l: FloatArray
    turn_r_end: float | FloatArray
    turn_l_end: float | FloatArray
    turn_r_at: FloatArray
    turn_l_at: FloatArray
    heading: FloatArray
    inc: Increment[FloatArray]
    end: Reckoning
    pose_at: FloatArray


def block_geometry(
    blk: Block,
    reck: Reckoning,
    n_right: FloatArray,
    n_left: FloatArray,
    params: RobotParams,
    integration: Integration,
) -> BlockGeometry:
    """Wheel travel, headings and position increments of a block of steps."""
    rr, rl, b = params.right_wheel_radius_m, params.left_wheel_radius_m, params.wheelbase_m
    scale = TWO_PI / params.counts_per_revolution
    a_r, a_l = scale * n_right, scale * n_left
    s_r, s_l = rr * a_r, rl * a_l
    ds = 0.5 * (s_r + s_l)
    dtheta = (s_r - s_l) / b
    # Headings from the counts summed since the start: no rounding grows with the steps.
    cum_r, cum_r_end, cum_r_at = blk.running(reck.counts[0], n_right)
    cum_l, cum_l_end, cum_l_at = blk.running(reck.counts[1], n_left)
    turn_r, turn_l = scale * cum_r, scale * cum_l
    turn_r_end, turn_l_end = scale * cum_r_end, scale * cum_l_end
    turn_r_at, turn_l_at = scale * cum_r_at, scale * cum_l_at
    h0 = reck.heading0
    heading = heading_at(h0, rr, rl, b, turn_r, turn_l)
    inc = increment(ds, dtheta, heading, integration)
    x_end, x_at = blk.total(reck.pose[0], inc.dx)
    y_end, y_at = blk.total(reck.pose[1], inc.dy)
    h_end = heading_at(h0, rr, rl, b, turn_r_end, turn_l_end)
    h_at = heading_at(h0, rr, rl, b, turn_r_at, turn_l_at)
    end = Reckoning(h0, np.array([cum_r_end, cum_l_end]), np.array([x_end, y_end, h_end]))
    return BlockGeometry(
        a_r=a_r, a_l=a_l, s_r=s_r, s_l=s_l, ds=ds, dtheta=dtheta,
        turn_r=turn_r, turn_l=turn_l, turn_r_end=turn_r_end, turn_l_end=turn_l_end,
        turn_r_at=turn_r_at, turn_l_at=turn_l_at, heading=heading, inc=inc, end=end,
        pose_at=np.stack((x_at, y_at, h_at), axis=-1).reshape(blk.want.shape + (3,)),
    )  # fmt: skip
