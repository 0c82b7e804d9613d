"""Running sums over one block of steps, kept only where they are needed.

Both batch propagations advance a handful of recursions of the form
``v_{k+1} = v_k + inc_k``. Some values are needed *before* every step (they
feed other increments: heading, the heading row of A or I, P's heading
column); the rest only at the end of the block and at the requested steps.
:class:`Block` gives each kind with the least work: a cumulative sum where
per-step values are needed, a plain sum otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams
from odocov.propagation.kinematics import TWO_PI, sincos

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
        want: (K,) indices j in 0..n-1 of the steps after which values are kept.
    """

    def __init__(self, n: int, want: npt.NDArray[np.intp]) -> None:
        self.n = n
        self.want = want

    def running(self, start: float, inc: FloatArray) -> tuple[FloatArray, float, FloatArray]:
        """(value before each step (n,), value after the block, values after the wanted steps)."""
        total = np.cumsum(inc)
        before = np.empty(self.n)
        before[0] = start
        np.add(total[:-1], start, out=before[1:])
        return before, start + float(total[-1]), start + total[self.want]

    def products(
        self, start: float, terms: list[tuple[float, FloatArray | float, FloatArray | float]]
    ) -> tuple[float, FloatArray]:
        """Like :meth:`total` for an increment sum_i c_i * u_i * v_i.

        Only the end value is wanted most of the time, and then each term is one dot
        product, with no temporary array.
        """
        if self.want.size:
            return self.total(start, sum(c * u * v for c, u, v in terms))
        end = start
        for c, u, v in terms:
            if np.ndim(v) == 0:  # u summed over the steps, times a constant
                end += c * float(v) * (float(np.sum(u)) if np.ndim(u) else float(u) * self.n)
            else:
                # einsum, not dot or vecdot: those call a threaded BLAS, whose threads
                # cost more to wake than a block takes on a busy 2-core machine.
                end += c * float(np.einsum("i,i->", u, v))
        return end, np.zeros(0)

    def total(self, start: float, inc: FloatArray | float) -> tuple[float, FloatArray]:
        """(value after the block, values after the wanted steps)."""
        if np.ndim(inc) == 0:
            at = start + float(inc) * (self.want + 1.0)
            return start + float(inc) * self.n, at.astype(np.float64)
        if self.want.size == 0:
            return start + float(np.sum(inc)), np.zeros(0)
        total = np.cumsum(inc)
        return start + float(total[-1]), start + total[self.want]


@dataclass(frozen=True)
class BlockGeometry:
    """Per-step kinematics of one block (seed eq. 1), shared by both methods.

    Attributes (arrays of shape (n,) unless noted):
        a_r, a_l: wheel rotation of each step [rad].
        s_r, s_l: wheel travel [m]; ds, dtheta: travel and heading change.
        turn_r, turn_l: cumulative wheel rotation before each step, from the block start.
        heading: heading before each step; cos_h, sin_h its cosine and sine.
        dx, dy: position increments.
        pose_end: (3,) pose after the block; pose_at: (K, 3) after the wanted steps.
        turn_r_end, turn_l_end: cumulative rotation over the block; turn_r_at, turn_l_at: (K,).
    """

    a_r: FloatArray
    a_l: FloatArray
    s_r: FloatArray
    s_l: FloatArray
    ds: FloatArray
    dtheta: FloatArray
    turn_r: FloatArray
    turn_l: FloatArray
    turn_r_end: float
    turn_l_end: float
    turn_r_at: FloatArray
    turn_l_at: FloatArray
    heading: FloatArray
    cos_h: FloatArray
    sin_h: FloatArray
    dx: FloatArray
    dy: FloatArray
    pose_end: FloatArray
    pose_at: FloatArray


def block_geometry(
    blk: Block,
    pose: FloatArray,
    n_right: FloatArray,
    n_left: FloatArray,
    params: RobotParams,
) -> BlockGeometry:
    """Wheel travel, headings and position increments of a block of steps."""
    rr, rl, b = params.right_wheel_radius_m, params.left_wheel_radius_m, params.wheelbase_m
    a_r = (TWO_PI / params.counts_per_revolution) * n_right
    a_l = (TWO_PI / params.counts_per_revolution) * n_left
    s_r, s_l = rr * a_r, rl * a_l
    ds = 0.5 * (s_r + s_l)
    dtheta = (s_r - s_l) / b
    # The cumulative wheel rotations give the heading rows of A (exact) or I (paper);
    # the heading has its own sum, which stays accurate where the rotations grow large.
    turn_r, turn_r_end, turn_r_at = blk.running(0.0, a_r)
    turn_l, turn_l_end, turn_l_at = blk.running(0.0, a_l)
    x0, y0, h0 = (float(v) for v in pose)
    heading, h_end, h_at = blk.running(h0, dtheta)
    cos_h, sin_h = sincos(heading)
    dx, dy = ds * cos_h, ds * sin_h
    x_end, x_at = blk.total(x0, dx)
    y_end, y_at = blk.total(y0, dy)
    return BlockGeometry(
        a_r=a_r, a_l=a_l, s_r=s_r, s_l=s_l, ds=ds, dtheta=dtheta,
        turn_r=turn_r, turn_l=turn_l, turn_r_end=turn_r_end, turn_l_end=turn_l_end,
        turn_r_at=turn_r_at, turn_l_at=turn_l_at,
        heading=heading, cos_h=cos_h, sin_h=sin_h, dx=dx, dy=dy,
        pose_end=np.array([x_end, y_end, h_end]),
        pose_at=np.stack((x_at, y_at, h_at), axis=-1).reshape(-1, 3),
    )  # fmt: skip
