"""First-order propagation with constant parameter errors (the "exact" method).

The parameter error eps = p - p_hat (p = [RR, RL, b]) is constant over a run,
with covariance C_p (full). With v_k = [-dy_k, dx_k, 0] (the derivative of Phi_k
by the heading, the same in every integration scheme)::

    F_k = I + v_k e3^T          G_k = d Phi_k / d p   (3x3)
    A_{k+1} = F_k A_k + G_k     A_0 = 0       sensitivity of X_k to p
    P_{k+1} = F_k P_k F_k^T + Q_k      P_0 = C_0
    C_k = A_k C_p A_k^T + P_k

G_k comes from the scheme's increment by the chain rule (see
:mod:`odocov.propagation.kinematics`): its x-y columns are aR B_R, aL B_L and
-(dtheta/b) D, its heading row [aR/b, -aL/b, -dtheta/b] (the paper's eq. 1 differentiated).
Because e3^T F_k = e3^T, the heading row of A_k is the cumulative wheel rotations
over b (and the heading change over b), and the x, y rows follow from it, so the
batch form is a handful of cumulative sums (no loop over steps).
:class:`ExactPropagator` is the same recursion one step at a time, in plain
floats, for use on a vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams
from odocov.propagation._blocks import Block, Reckoning, block_geometry
from odocov.propagation._streaming import Step, StreamingPropagator
from odocov.propagation.kinematics import (
    Integration,
    model_noise,
    wheel_columns,
)

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ExactState:
    """State of the exact recursion after some steps.

    Attributes:
        reckoning: the dead reckoning (pose, counts since the start, start heading).
        sensitivity: (3, 3) A_k = d X_k / d p.
        random_cov: (3, 3) P_k, the part of C_k not due to the parameters.
    """

    reckoning: Reckoning
    sensitivity: FloatArray
    random_cov: FloatArray


def exact_chunk(
    state: ExactState,
    n_right: FloatArray,
    n_left: FloatArray,
    params: RobotParams,
    integration: Integration,
    want: npt.NDArray[np.intp],
) -> tuple[ExactState, FloatArray, FloatArray, FloatArray]:
    """Advance the exact recursion over one block of steps.

    Args:
        state: the state before the block.
        n_right, n_left: (n,) counts of the block's steps.
        params: nominal parameters and model uncertainty.
        integration: the scheme of each step.
        want: (K,) indices j in 0..n-1: states after step j are returned.

    Returns:
        (state after the block, poses (K, 3), sensitivities (K, 3, 3), random covs (K, 3, 3)).

    A stack of L runs goes through the same code (:mod:`odocov.propagation.stacked`):
    counts (L, n), ``want`` (L, K), a state whose per-run values are (L, 1) columns
    (sensitivity and random cov (3, 3, L, 1)); the results are then (L, K, ...).
    """
    b = params.wheelbase_m
    blk = Block(n_right.shape[-1], want)
    geo = block_geometry(blk, state.reckoning, n_right, n_left, params, integration)
    inc = geo.inc
    dx, dy = inc.dx, inc.dy
    h0 = state.reckoning.heading0

    # Heading row of A: G_t = [aR/b, -aL/b, -dtheta/b] summed from the start of the run,
    # i.e. the cumulative wheel rotations and heading change over b (before, end, at).
    t_cols = [
        (geo.turn_r / b, geo.turn_r_end / b, geo.turn_r_at / b),
        (-geo.turn_l / b, -geo.turn_l_end / b, -geo.turn_l_at / b),
        (
            -(geo.heading - h0) / b,
            -(geo.end.pose[2] - h0) / b,
            -(geo.pose_at[..., 2] - h0) / b,
        ),
    ]
    # x, y rows: A_{k+1} = A_k + G_k + v_k (heading row of A_k), v_k = [-dy, dx].
    b_xr, b_yr, b_xl, b_yl, d_x, d_y = wheel_columns(inc, b)
    a = state.sensitivity
    x_cols = [
        blk.products(a[0, 0], [(1.0, geo.a_r, b_xr), (-1.0, dy, t_cols[0][0])]),
        blk.products(a[0, 1], [(1.0, geo.a_l, b_xl), (-1.0, dy, t_cols[1][0])]),
        blk.products(a[0, 2], [(-1.0 / b, geo.dtheta, d_x), (-1.0, dy, t_cols[2][0])]),
    ]
    y_cols = [
        blk.products(a[1, 0], [(1.0, geo.a_r, b_yr), (1.0, dx, t_cols[0][0])]),
        blk.products(a[1, 1], [(1.0, geo.a_l, b_yl), (1.0, dx, t_cols[1][0])]),
        blk.products(a[1, 2], [(-1.0 / b, geo.dtheta, d_y), (1.0, dx, t_cols[2][0])]),
    ]

    # P_{k+1} = F P F^T + Q with F = I + v e3^T, v = [-dy, dx, 0]:
    #   (F P F^T)_ij = P_ij + v_i P_2j + P_i2 v_j + v_i v_j P_22
    q_xx, q_xy, q_xt, q_yy, q_yt, q_tt = model_noise(
        params.model, inc, geo.dtheta, geo.s_r, geo.s_l, b
    )
    p = state.random_cov
    p_tt, p_tt_end, p_tt_at = blk.running(p[2, 2], np.broadcast_to(q_tt, dx.shape))
    p_xt, p_xt_end, p_xt_at = blk.running(p[0, 2], q_xt - dy * p_tt)
    p_yt, p_yt_end, p_yt_at = blk.running(p[1, 2], q_yt + dx * p_tt)
    dy_p_tt, dx_p_tt = dy * p_tt, dx * p_tt
    p_xx_end, p_xx_at = blk.products(
        p[0, 0], [(1.0, q_xx, 1.0), (-2.0, dy, p_xt), (1.0, dy, dy_p_tt)]
    )
    p_xy_end, p_xy_at = blk.products(
        p[0, 1], [(1.0, q_xy, 1.0), (-1.0, dy, p_yt), (1.0, dx, p_xt), (-1.0, dx, dy_p_tt)]
    )
    p_yy_end, p_yy_at = blk.products(
        p[1, 1], [(1.0, q_yy, 1.0), (2.0, dx, p_yt), (1.0, dx, dx_p_tt)]
    )

    end = ExactState(
        reckoning=geo.end,
        sensitivity=np.array(
            [[c[0] for c in x_cols], [c[0] for c in y_cols], [c[1] for c in t_cols]]
        ),
        random_cov=np.array(
            [
                [p_xx_end, p_xy_end, p_xt_end],
                [p_xy_end, p_yy_end, p_yt_end],
                [p_xt_end, p_yt_end, p_tt_end],
            ]
        ),
    )
    sens = np.empty(want.shape + (3, 3))
    for j in range(3):
        sens[..., 0, j], sens[..., 1, j], sens[..., 2, j] = (
            x_cols[j][1], y_cols[j][1], t_cols[j][2],
        )  # fmt: skip
    rand = np.empty(want.shape + (3, 3))
    rand[..., 0, 0], rand[..., 1, 1], rand[..., 2, 2] = p_xx_at, p_yy_at, p_tt_at
    rand[..., 0, 1] = rand[..., 1, 0] = p_xy_at
    rand[..., 0, 2] = rand[..., 2, 0] = p_xt_at
    rand[..., 1, 2] = rand[..., 2, 1] = p_yt_at
    return end, geo.pose_at, sens, rand


class ExactPropagator(StreamingPropagator):
    """The exact recursion one step at a time: constant work per step, plain floats.

    Args:
        params: nominal parameters and their uncertainty.
        pose0: X_0 = [x, y, theta].
        cov0: (3, 3) C_0 (default zero).
        integration: the scheme of each step (default ``arc``).

    Example:
        >>> prop = ExactPropagator(params)
        >>> for n_r, n_l in counts:
        ...     prop.step(n_r, n_l)
        >>> prop.cov  # (3, 3)
    """

    def _start(self, cov0: FloatArray) -> None:
        self._cp = self.params.cov_params
        # x and y rows of A_k (its heading row follows from the counts); P_k's six entries.
        self._ax = [0.0, 0.0, 0.0]
        self._ay = [0.0, 0.0, 0.0]
        c0 = cov0
        self._pxx, self._pxy, self._pxt = float(c0[0, 0]), float(c0[0, 1]), float(c0[0, 2])
        self._pyy, self._pyt, self._ptt = float(c0[1, 1]), float(c0[1, 2]), float(c0[2, 2])

    def step(self, n_right: float, n_left: float) -> Step:
        """Advance by one control cycle with nR, nL counts; the step's kinematics."""
        st, (b_xr, b_yr, b_xl, b_yl, d_x, d_y) = self._advance(n_right, n_left)
        b, dx, dy = self._odo.b, st.inc.dx, st.inc.dy
        # heading row of A_k: the rotations and heading change since the start, over b
        t_r, t_l = st.turn_r / b, -st.turn_l / b
        t_b = -(st.heading - self._odo.heading0) / b
        g_b = -st.dtheta / b
        ax, ay = self._ax, self._ay
        # A_{k+1} = F A_k + G: x row gains -dy * (heading row), y row gains +dx * it.
        ax[0] += st.a_r * b_xr - dy * t_r
        ax[1] += st.a_l * b_xl - dy * t_l
        ax[2] += g_b * d_x - dy * t_b
        ay[0] += st.a_r * b_yr + dx * t_r
        ay[1] += st.a_l * b_yl + dx * t_l
        ay[2] += g_b * d_y + dx * t_b
        q_xx, q_xy, q_xt, q_yy, q_yt, q_tt = model_noise(
            self.params.model, st.inc, st.dtheta, st.s_r, st.s_l, b
        )
        pxt, pyt, ptt = self._pxt, self._pyt, self._ptt
        self._pxx += -2.0 * dy * pxt + dy * dy * ptt + q_xx
        self._pxy += -dy * pyt + dx * pxt - dx * dy * ptt + q_xy
        self._pyy += 2.0 * dx * pyt + dx * dx * ptt + q_yy
        self._pxt = pxt + (q_xt - dy * ptt)
        self._pyt = pyt + (q_yt + dx * ptt)
        self._ptt = ptt + q_tt
        return st

    @property
    def sensitivity(self) -> FloatArray:
        """(3, 3) A_k = d X_k / d [RR, RL, b], a fresh array."""
        b = self._odo.b
        turn_r, turn_l = self._odo.turns
        heading_row = [turn_r / b, -turn_l / b, -(self._odo.theta - self._odo.heading0) / b]
        return np.array([self._ax, self._ay, heading_row])

    @property
    def random_cov(self) -> FloatArray:
        """(3, 3) P_k, the covariance not due to the parameters."""
        return np.array(
            [
                [self._pxx, self._pxy, self._pxt],
                [self._pxy, self._pyy, self._pyt],
                [self._pxt, self._pyt, self._ptt],
            ]
        )

    @property
    def cov(self) -> FloatArray:
        """(3, 3) C_k = A_k C_p A_k^T + P_k."""
        a = self.sensitivity
        return np.asarray(a @ self._cp @ a.T + self.random_cov)
