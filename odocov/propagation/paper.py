"""The paper's propagation (De Cecco, Baglivo & Angrilli 2007, eq. 2-5): the "paper" method.

Influence vector w_k = [RR, RL, b, theta_k], C_w = diag(sRR^2, sRL^2, sb^2, s_theta_k^2)
with s_theta_k^2 = C_k[2,2], S_w = diag(sRR, sRL, sb, s_theta_k), J_k = d Phi_k / d w_k::

    C_{k+1} = C_k + J C_w J^T + J S_w I_k^T + I_k S_w J^T + Q_k      (eq. 4)
    I_{k+1} = I_k + J S_w,   I_0 = 0 (3x4)                           (eq. 5)

The first three columns of J_k are G_k = d Phi_k / d p of the integration scheme
(:mod:`odocov.propagation.exact`), the last is d Phi_k / d theta = [-dy, dx, 0].
With the paper's own ``euler`` step the b column of the x-y rows is zero, as printed.

With M_k = J_k S_wk, J C_w J^T = M M^T, so eq. 4 telescopes to the identity
C_k = C_0 + I_k I_k^T + sum_{i<k} Q_i. Since J[2,3] = 0 the heading row of I
is a cumulative sum, which gives s_theta_k for every step first; the batch form
below uses that identity (no loop over steps). :class:`PaperPropagator` runs
eq. 4-5 literally, one step at a time; tests show both agree to 1e-12.

The paper uses standard uncertainties only: a correlation matrix in the params
is not part of this method (the exact method uses it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams
from odocov.propagation._blocks import Block, Reckoning, block_geometry, outer_sum
from odocov.propagation._streaming import StreamingPropagator
from odocov.propagation.kinematics import Integration, model_noise, wheel_columns

FloatArray = npt.NDArray[np.float64]

#: The distinct entries (r, c), r <= c, of a symmetric 3x3 matrix.
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


@dataclass(frozen=True)
class PaperState:
    """State of the paper's recursion after some steps.

    Attributes:
        reckoning: the dead reckoning (pose, counts since the start, start heading).
        integral: (3, 4) I_k, the integral matrix of eq. 5 (columns RR, RL, b, theta).
        noise_sum: (3, 3) sum of Q_i over the steps so far.
    """

    reckoning: Reckoning
    integral: FloatArray
    noise_sum: FloatArray


def paper_chunk(
    state: PaperState,
    cov0: FloatArray,
    n_right: FloatArray,
    n_left: FloatArray,
    params: RobotParams,
    integration: Integration,
    want: npt.NDArray[np.intp],
) -> tuple[PaperState, FloatArray, FloatArray]:
    """Advance the paper's recursion over one block of steps.

    Args:
        state: the state before the block.
        cov0: (3, 3) C_0, the covariance at the start of the run.
        n_right, n_left: (n,) counts of the block's steps.
        params: nominal parameters, standard uncertainties and model uncertainty.
        integration: the scheme of each step (the paper's is ``euler``).
        want: (K,) indices j in 0..n-1: poses and C after step j are returned.

    Returns:
        (state after the block, poses (K, 3), covariances (K, 3, 3)).
    """
    b = params.wheelbase_m
    s_rr, s_rl, s_b = (float(v) for v in params.sigma)
    blk = Block(n_right.shape[0], want)
    geo = block_geometry(blk, state.reckoning, n_right, n_left, params, integration)
    inc = geo.inc
    dx, dy = inc.dx, inc.dy

    q_xx, q_xy, q_xt, q_yy, q_yt, q_tt = model_noise(
        params.model, inc, geo.dtheta, geo.s_r, geo.s_l, b
    )
    qs = state.noise_sum
    q_tt_before, q_tt_end, q_tt_at = blk.running(qs[2, 2], np.broadcast_to(q_tt, dx.shape))
    noise = {(2, 2): (q_tt_end, q_tt_at)}
    for (r, c), inc_q in zip(
        ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2)), (q_xx, q_xy, q_xt, q_yy, q_yt), strict=True
    ):
        noise[r, c] = blk.total(qs[r, c], inc_q)

    # M_k = J_k S_wk. Heading row: [a_R/b sRR, -a_L/b sRL, -dtheta/b sb, 0] (J[2,3] = 0),
    # so I's heading row is the cumulative wheel rotations (and heading change) over b,
    # scaled, from the start of the run (before each step, end, at).
    h0 = state.reckoning.heading0
    r_scale, l_scale, b_scale = s_rr / b, -s_rl / b, -s_b / b
    t_cols = [
        (r_scale * geo.turn_r, r_scale * geo.turn_r_end, r_scale * geo.turn_r_at),
        (l_scale * geo.turn_l, l_scale * geo.turn_l_end, l_scale * geo.turn_l_at),
        (
            b_scale * (geo.heading - h0),
            b_scale * (geo.end.pose[2] - h0),
            b_scale * (geo.pose_at[:, 2] - h0),
        ),
    ]
    # s_theta_k^2 = C_k[2,2] = C_0[2,2] + |I_k[2,:]|^2 + sum Q_tt
    var_t = cov0[2, 2] + t_cols[0][0] ** 2 + t_cols[1][0] ** 2 + t_cols[2][0] ** 2 + q_tt_before
    s_theta = np.sqrt(np.maximum(var_t, 0.0))
    # x and y rows: [G_RR sRR, G_RL sRL, G_b sb, (d Phi / d theta) s_theta] with
    # G_RR = a_R B_R, G_RL = a_L B_L, G_b = -(dtheta/b) D, d Phi / d theta = [-dy, dx].
    b_xr, b_yr, b_xl, b_yl, d_x, d_y = wheel_columns(inc, b)
    g_b = -s_b / b * geo.dtheta
    big_i = state.integral
    x_cols = [
        blk.total(big_i[0, 0], s_rr * geo.a_r * b_xr),
        blk.total(big_i[0, 1], s_rl * geo.a_l * b_xl),
        blk.total(big_i[0, 2], g_b * d_x),
        blk.total(big_i[0, 3], -dy * s_theta),
    ]
    y_cols = [
        blk.total(big_i[1, 0], s_rr * geo.a_r * b_yr),
        blk.total(big_i[1, 1], s_rl * geo.a_l * b_yl),
        blk.total(big_i[1, 2], g_b * d_y),
        blk.total(big_i[1, 3], dx * s_theta),
    ]
    t_rows = [(c[1], c[2]) for c in t_cols] + [blk.total(big_i[2, 3], 0.0)]

    def assemble(pick: int) -> tuple[FloatArray, FloatArray]:
        """(integral, noise sum) at the end (pick 0) or at the wanted steps (pick 1)."""
        integral = np.stack(
            [
                np.stack([np.asarray(c[pick]) for c in row], axis=-1)
                for row in (x_cols, y_cols, t_rows)
            ],
            axis=-2,
        )
        total = np.empty(integral.shape[:-2] + (3, 3))
        for (r, c), values in noise.items():
            total[..., r, c] = total[..., c, r] = values[pick]
        return integral, total

    integral_end, noise_end = assemble(0)
    integral_at, noise_at = assemble(1)
    # eq. 4 telescoped: C_k = C_0 + I_k I_k^T + sum Q
    covs = cov0 + outer_sum(integral_at, integral_at) + noise_at
    return PaperState(geo.end, integral_end, noise_end), geo.pose_at, covs


class PaperPropagator(StreamingPropagator):
    """The paper's eq. 4-5 literally, one step at a time: constant work per step.

    Args:
        params: nominal parameters and their standard uncertainties.
        pose0: X_0 = [x, y, theta].
        cov0: (3, 3) C_0 (default zero).
        integration: the scheme of each step (default ``euler``, the paper's eq. 1).

    Example:
        >>> prop = PaperPropagator(params)
        >>> for n_r, n_l in counts:
        ...     prop.step(n_r, n_l)
        >>> prop.cov  # (3, 3)
    """

    DEFAULT_INTEGRATION = Integration.EULER

    def _start(self, cov0: FloatArray) -> None:
        self._sigma = [float(v) for v in self.params.sigma]
        self._c = [[float(cov0[i, j]) for j in range(3)] for i in range(3)]
        self._i = [[0.0] * 4 for _ in range(3)]

    def step(self, n_right: float, n_left: float) -> None:
        """Advance by one control cycle with nR, nL counts (eq. 4 and 5)."""
        st, (b_xr, b_yr, b_xl, b_yl, d_x, d_y) = self._advance(n_right, n_left)
        b, dx, dy = self._odo.b, st.inc.dx, st.inc.dy
        s_rr, s_rl, s_b = self._sigma
        s_theta = math.sqrt(max(self._c[2][2], 0.0))  # s_theta_k^2 = C_k[2,2]
        g_b = -s_b / b * st.dtheta
        # M = J_k S_wk: columns RR, RL, b, theta (the Jacobian of Phi_k w.r.t. w_k, eq. 3).
        m = [
            [s_rr * st.a_r * b_xr, s_rl * st.a_l * b_xl, g_b * d_x, -dy * s_theta],
            [s_rr * st.a_r * b_yr, s_rl * st.a_l * b_yl, g_b * d_y, dx * s_theta],
            [st.a_r / b * s_rr, -st.a_l / b * s_rl, -st.dtheta / b * s_b, 0.0],
        ]
        q = model_noise(self.params.model, st.inc, st.dtheta, st.s_r, st.s_l, b)
        q_mat = [[q[0], q[1], q[2]], [q[1], q[3], q[4]], [q[2], q[4], q[5]]]
        big_i, cov = self._i, self._c
        new_i = [
            [i + mm for i, mm in zip(ir, mr, strict=True)] for ir, mr in zip(big_i, m, strict=True)
        ]
        for r, c in _UPPER:
            # J C_w J^T + J S_w I^T + I S_w J^T = M M^T + M I^T + I M^T = M (I + M)^T + I M^T
            mr, mc, ir, nc = m[r], m[c], big_i[r], new_i[c]
            total = (
                mr[0] * nc[0] + mr[1] * nc[1] + mr[2] * nc[2] + mr[3] * nc[3]
                + ir[0] * mc[0] + ir[1] * mc[1] + ir[2] * mc[2] + ir[3] * mc[3]
            )  # fmt: skip
            cov[r][c] += total + q_mat[r][c]
            cov[c][r] = cov[r][c]
        self._i = new_i

    @property
    def integral(self) -> FloatArray:
        """(3, 4) I_k of eq. 5, a fresh array."""
        return np.array(self._i)

    @property
    def cov(self) -> FloatArray:
        """(3, 3) C_k of eq. 4, a fresh array."""
        return np.array(self._c)
