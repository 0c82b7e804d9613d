"""The seed's propagation (De Cecco, Baglivo & Angrilli 2007, eq. 2-5): the "paper" method.

Influence vector w_k = [RR, RL, b, theta_k], C_w = diag(sRR^2, sRL^2, sb^2, s_theta_k^2)
with s_theta_k^2 = C_k[2,2], S_w = diag(sRR, sRL, sb, s_theta_k), J_k = d Phi_k / d w_k::

    C_{k+1} = C_k + J C_w J^T + J S_w I_k^T + I_k S_w J^T + Q_k      (eq. 4)
    I_{k+1} = I_k + J S_w,   I_0 = 0 (3x4)                           (eq. 5)

With M_k = J_k S_wk, J C_w J^T = M M^T, so eq. 4 telescopes to the identity
C_k = C_0 + I_k I_k^T + sum_{i<k} Q_i. Since J[2,3] = 0 the heading row of I
is a cumulative sum, which gives s_theta_k for every step first; the batch form
below uses that identity (no loop over steps). :class:`PaperPropagator` runs
eq. 4-5 literally, one step at a time; tests show both agree to 1e-12.

The seed uses standard uncertainties only: a correlation matrix in the params
is not part of this method (the exact method uses it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams
from odocov.propagation.exact import _running
from odocov.propagation.kinematics import TWO_PI, model_noise, wheel_travel

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PaperState:
    """State of the seed's recursion after some steps.

    Attributes:
        pose: (3,) [x, y, theta].
        integral: (3, 4) I_k, the integral matrix of eq. 5 (columns RR, RL, b, theta).
        noise_sum: (3, 3) sum of Q_i over the steps so far.
    """

    pose: FloatArray
    integral: FloatArray
    noise_sum: FloatArray


def paper_chunk(
    state: PaperState,
    cov0: FloatArray,
    n_right: FloatArray,
    n_left: FloatArray,
    params: RobotParams,
    want: npt.NDArray[np.intp],
) -> tuple[PaperState, FloatArray, FloatArray]:
    """Advance the seed's recursion over one block of steps.

    Args:
        state: the state before the block.
        cov0: (3, 3) C_0, the covariance at the start of the run.
        n_right, n_left: (n,) counts of the block's steps.
        params: nominal parameters, standard uncertainties and model uncertainty.
        want: (K,) indices j in 0..n-1: poses and C after step j are returned.

    Returns:
        (state after the block, poses (K, 3), covariances (K, 3, 3)).
    """
    rr, rl, b = params.right_wheel_radius_m, params.left_wheel_radius_m, params.wheelbase_m
    n0 = params.counts_per_revolution
    sigma = params.sigma
    s_r, s_l = wheel_travel(n_right, n_left, rr, rl, n0)
    ds = 0.5 * (s_r + s_l)
    dtheta = (s_r - s_l) / b
    heading = _running(state.pose[2], dtheta)
    cos_h, sin_h = np.cos(heading[:-1]), np.sin(heading[:-1])
    dx, dy = ds * cos_h, ds * sin_h
    x = _running(state.pose[0], dx)
    y = _running(state.pose[1], dy)

    q_xx, q_xy, q_xt, q_yy, q_yt, q_tt = (
        np.broadcast_to(q, ds.shape)
        for q in model_noise(params.model, ds, dtheta, s_r, s_l, cos_h, sin_h, b)
    )
    qs = state.noise_sum
    qsum = {
        (0, 0): _running(qs[0, 0], q_xx),
        (0, 1): _running(qs[0, 1], q_xy),
        (0, 2): _running(qs[0, 2], q_xt),
        (1, 1): _running(qs[1, 1], q_yy),
        (1, 2): _running(qs[1, 2], q_yt),
        (2, 2): _running(qs[2, 2], q_tt),
    }

    # Heading row of M_k = J_k S_wk; its theta column is J[2,3] * s_theta = 0.
    half_r, half_l = 0.5 * TWO_PI * n_right / n0, 0.5 * TWO_PI * n_left / n0
    m_t = np.stack((2.0 * half_r / b, -2.0 * half_l / b, -dtheta / b), axis=1) * sigma
    i_t = _running(state.integral[2, :3], m_t)
    # s_theta_k^2 = C_k[2,2] = C_0[2,2] + |I_k[2,:]|^2 + sum Q_tt
    var_t = cov0[2, 2] + np.sum(i_t[:-1] ** 2, axis=1) + qsum[2, 2][:-1]
    s_theta = np.sqrt(np.maximum(var_t, 0.0))
    m_x = np.stack(
        (half_r * cos_h * sigma[0], half_l * cos_h * sigma[1], 0.0 * ds, -dy * s_theta), 1
    )
    m_y = np.stack(
        (half_r * sin_h * sigma[0], half_l * sin_h * sigma[1], 0.0 * ds, dx * s_theta), 1
    )
    i_x = _running(state.integral[0], m_x)
    i_y = _running(state.integral[1], m_y)
    i_t4 = np.concatenate((i_t, np.zeros((i_t.shape[0], 1))), axis=1)

    def at(idx: npt.NDArray[np.intp]) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        pose = np.stack((x[idx], y[idx], heading[idx]), axis=-1)
        integral = np.stack((i_x[idx], i_y[idx], i_t4[idx]), axis=-2)
        noise = np.empty(idx.shape + (3, 3))
        for (r, c), values in qsum.items():
            noise[..., r, c] = noise[..., c, r] = values[idx]
        cov = cov0 + integral @ np.swapaxes(integral, -1, -2) + noise
        return pose, integral, noise, cov

    pose_end, integral_end, noise_end, _ = at(np.array(ds.shape[0], dtype=np.intp))
    poses, _, _, covs = at(np.asarray(want, dtype=np.intp) + 1)
    return PaperState(pose_end, integral_end, noise_end), poses, covs


class PaperPropagator:
    """The seed's eq. 4-5 literally, one step at a time: constant work per step.

    Example:
        >>> prop = PaperPropagator(params)
        >>> for n_r, n_l in counts:
        ...     prop.step(n_r, n_l)
        >>> prop.cov  # (3, 3)
    """

    def __init__(
        self,
        params: RobotParams,
        pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
        cov0: npt.ArrayLike | None = None,
    ) -> None:
        self.params = params
        self._rr, self._rl = params.right_wheel_radius_m, params.left_wheel_radius_m
        self._b, self._n0 = params.wheelbase_m, params.counts_per_revolution
        self._sigma = [float(v) for v in params.sigma]
        self._model = params.model
        self._x, self._y, self._h = (float(v) for v in np.asarray(pose0, dtype=float))
        c0 = np.zeros((3, 3)) if cov0 is None else np.asarray(cov0, dtype=float)
        self._c = [[float(c0[i, j]) for j in range(3)] for i in range(3)]
        self._i = [[0.0] * 4 for _ in range(3)]
        self.steps = 0

    def step(self, n_right: float, n_left: float) -> None:
        """Advance by one control cycle with nR, nL counts (eq. 4 and 5)."""
        b, n0 = self._b, self._n0
        s_r, s_l = wheel_travel(float(n_right), float(n_left), self._rr, self._rl, n0)
        ds = 0.5 * (s_r + s_l)
        dtheta = (s_r - s_l) / b
        c, s = math.cos(self._h), math.sin(self._h)
        dx, dy = ds * c, ds * s
        a_r, a_l = TWO_PI * n_right / n0, TWO_PI * n_left / n0
        s_rr, s_rl, s_b = self._sigma
        s_theta = math.sqrt(max(self._c[2][2], 0.0))  # s_theta_k^2 = C_k[2,2]
        # M = J_k S_wk: columns RR, RL, b, theta (DESIGN §2 Jacobian).
        m = [
            [0.5 * a_r * c * s_rr, 0.5 * a_l * c * s_rl, 0.0, -dy * s_theta],
            [0.5 * a_r * s * s_rr, 0.5 * a_l * s * s_rl, 0.0, dx * s_theta],
            [a_r / b * s_rr, -a_l / b * s_rl, -dtheta / b * s_b, 0.0],
        ]
        q = model_noise(self._model, ds, dtheta, s_r, s_l, c, s, b)
        q_mat = [[q[0], q[1], q[2]], [q[1], q[3], q[4]], [q[2], q[4], q[5]]]
        big_i, cov = self._i, self._c
        for r in range(3):
            for col in range(3):
                # J C_w J^T + J S_w I^T + I S_w J^T  =  M M^T + M I^T + I M^T
                total = 0.0
                for j in range(4):
                    total += m[r][j] * m[col][j] + m[r][j] * big_i[col][j] + big_i[r][j] * m[col][j]
                cov[r][col] += total + q_mat[r][col]
        for r in range(3):
            for j in range(4):
                big_i[r][j] += m[r][j]
        self._x += dx
        self._y += dy
        self._h += dtheta
        self.steps += 1

    @property
    def pose(self) -> FloatArray:
        """(3,) current [x, y, theta], a fresh array."""
        return np.array([self._x, self._y, self._h])

    @property
    def integral(self) -> FloatArray:
        """(3, 4) I_k of eq. 5, a fresh array."""
        return np.array(self._i)

    @property
    def cov(self) -> FloatArray:
        """(3, 3) C_k of eq. 4, a fresh array."""
        return np.array(self._c)
