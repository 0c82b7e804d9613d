"""First-order propagation with constant parameter errors (the "exact" method, DESIGN §3).

The parameter error eps = p - p_hat (p = [RR, RL, b]) is constant over a run,
with covariance C_p (full). With v_k = [-dy_k, dx_k, 0]::

    F_k = I + v_k e3^T          G_k = d Phi_k / d p   (3x3)
    A_{k+1} = F_k A_k + G_k     A_0 = 0       sensitivity of X_k to p
    P_{k+1} = F_k P_k F_k^T + Q_k      P_0 = C_0
    C_k = A_k C_p A_k^T + P_k

Because e3^T F_k = e3^T, the heading rows are plain cumulative sums and the
x, y rows follow from them, so the batch form is a handful of cumulative sums
(no loop over steps). :class:`ExactPropagator` is the same recursion one step
at a time, in plain floats, for use on a vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams
from odocov.propagation.kinematics import TWO_PI, model_noise, wheel_travel

FloatArray = npt.NDArray[np.float64]


def _running(start: float | FloatArray, increments: FloatArray) -> FloatArray:
    """[start, start+x0, (start+x0)+x1, ...]: the value before and after each step.

    Summed in the same order as the streaming recursion, so both agree to rounding.
    Shape (n+1, ...) for increments of shape (n, ...).
    """
    head = np.broadcast_to(np.asarray(start, dtype=np.float64), increments.shape[1:])[None]
    return np.cumsum(np.concatenate((head, increments)), axis=0)


@dataclass(frozen=True)
class ExactState:
    """State of the exact recursion after some steps.

    Attributes:
        pose: (3,) [x, y, theta].
        sensitivity: (3, 3) A_k = d X_k / d p.
        random_cov: (3, 3) P_k, the part of C_k not due to the parameters.
    """

    pose: FloatArray
    sensitivity: FloatArray
    random_cov: FloatArray


def exact_chunk(
    state: ExactState,
    n_right: FloatArray,
    n_left: FloatArray,
    params: RobotParams,
    want: npt.NDArray[np.intp],
) -> tuple[ExactState, FloatArray, FloatArray, FloatArray]:
    """Advance the exact recursion over one block of steps.

    Args:
        state: the state before the block.
        n_right, n_left: (n,) counts of the block's steps.
        params: nominal parameters and model uncertainty.
        want: (K,) indices j in 0..n-1: states after step j are returned.

    Returns:
        (state after the block, poses (K, 3), sensitivities (K, 3, 3), random covs (K, 3, 3)).
    """
    rr, rl, b = params.right_wheel_radius_m, params.left_wheel_radius_m, params.wheelbase_m
    n0 = params.counts_per_revolution
    s_r, s_l = wheel_travel(n_right, n_left, rr, rl, n0)
    ds = 0.5 * (s_r + s_l)
    dtheta = (s_r - s_l) / b
    heading = _running(state.pose[2], dtheta)
    cos_h, sin_h = np.cos(heading[:-1]), np.sin(heading[:-1])
    dx, dy = ds * cos_h, ds * sin_h
    x = _running(state.pose[0], dx)
    y = _running(state.pose[1], dy)

    # G_k columns RR, RL, b (DESIGN §2): rows x, y, theta.
    half_r, half_l = 0.5 * TWO_PI * n_right / n0, 0.5 * TWO_PI * n_left / n0
    g_t = np.stack((2.0 * half_r / b, -2.0 * half_l / b, -dtheta / b), axis=1)
    a_t = _running(state.sensitivity[2], g_t)  # heading row of A, before/after each step
    zeros = np.zeros_like(half_r)
    g_x = np.stack((half_r * cos_h, half_l * cos_h, zeros), axis=1) - dy[:, None] * a_t[:-1]
    g_y = np.stack((half_r * sin_h, half_l * sin_h, zeros), axis=1) + dx[:, None] * a_t[:-1]
    a_x = _running(state.sensitivity[0], g_x)
    a_y = _running(state.sensitivity[1], g_y)

    # P_{k+1} = F P F^T + Q with F = I + v e3^T, v = [-dy, dx, 0]:
    #   (F P F^T)_ij = P_ij + v_i P_2j + P_i2 v_j + v_i v_j P_22
    q_xx, q_xy, q_xt, q_yy, q_yt, q_tt = (
        np.broadcast_to(q, ds.shape)
        for q in model_noise(params.model, ds, dtheta, s_r, s_l, cos_h, sin_h, b)
    )
    p0 = state.random_cov
    p_tt = _running(p0[2, 2], q_tt)
    p_xt = _running(p0[0, 2], -dy * p_tt[:-1] + q_xt)
    p_yt = _running(p0[1, 2], dx * p_tt[:-1] + q_yt)
    p_xx = _running(p0[0, 0], -2.0 * dy * p_xt[:-1] + dy * dy * p_tt[:-1] + q_xx)
    p_xy = _running(p0[0, 1], -dy * p_yt[:-1] + dx * p_xt[:-1] - dx * dy * p_tt[:-1] + q_xy)
    p_yy = _running(p0[1, 1], 2.0 * dx * p_yt[:-1] + dx * dx * p_tt[:-1] + q_yy)

    def states_at(idx: npt.NDArray[np.intp]) -> tuple[FloatArray, FloatArray, FloatArray]:
        pose = np.stack((x[idx], y[idx], heading[idx]), axis=-1)
        sens = np.stack((a_x[idx], a_y[idx], a_t[idx]), axis=-2)
        rand = np.empty(idx.shape + (3, 3))
        rand[..., 0, 0], rand[..., 0, 1], rand[..., 0, 2] = p_xx[idx], p_xy[idx], p_xt[idx]
        rand[..., 1, 0], rand[..., 1, 1], rand[..., 1, 2] = p_xy[idx], p_yy[idx], p_yt[idx]
        rand[..., 2, 0], rand[..., 2, 1], rand[..., 2, 2] = p_xt[idx], p_yt[idx], p_tt[idx]
        return pose, sens, rand

    last = np.array(ds.shape[0], dtype=np.intp)
    pose_end, sens_end, rand_end = states_at(last)
    poses, sens, rand = states_at(np.asarray(want, dtype=np.intp) + 1)
    return ExactState(pose_end, sens_end, rand_end), poses, sens, rand


class ExactPropagator:
    """The exact recursion one step at a time: constant work per step, plain floats.

    Example:
        >>> prop = ExactPropagator(params)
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
        self._cp = params.cov_params
        self._model = params.model
        self._x, self._y, self._h = (float(v) for v in np.asarray(pose0, dtype=float))
        # A_k as three rows of three floats; P_k as its six distinct entries.
        self._ax = [0.0, 0.0, 0.0]
        self._ay = [0.0, 0.0, 0.0]
        self._at = [0.0, 0.0, 0.0]
        c0 = np.zeros((3, 3)) if cov0 is None else np.asarray(cov0, dtype=float)
        self._pxx, self._pxy, self._pxt = float(c0[0, 0]), float(c0[0, 1]), float(c0[0, 2])
        self._pyy, self._pyt, self._ptt = float(c0[1, 1]), float(c0[1, 2]), float(c0[2, 2])
        self.steps = 0

    def step(self, n_right: float, n_left: float) -> None:
        """Advance by one control cycle with nR, nL counts."""
        b, n0 = self._b, self._n0
        s_r, s_l = wheel_travel(float(n_right), float(n_left), self._rr, self._rl, n0)
        ds = 0.5 * (s_r + s_l)
        dtheta = (s_r - s_l) / b
        c, s = math.cos(self._h), math.sin(self._h)
        dx, dy = ds * c, ds * s
        half_r, half_l = 0.5 * TWO_PI * n_right / n0, 0.5 * TWO_PI * n_left / n0
        ax, ay, at = self._ax, self._ay, self._at
        # A_{k+1} = F A_k + G: x row gains -dy * (theta row), y row gains +dx * (theta row).
        # (Grouped as in the batch form so both round alike.)
        self._ax = [
            ax[0] + (half_r * c - dy * at[0]),
            ax[1] + (half_l * c - dy * at[1]),
            ax[2] + (0.0 - dy * at[2]),
        ]
        self._ay = [
            ay[0] + (half_r * s + dx * at[0]),
            ay[1] + (half_l * s + dx * at[1]),
            ay[2] + (0.0 + dx * at[2]),
        ]
        self._at = [at[0] + 2.0 * half_r / b, at[1] + -2.0 * half_l / b, at[2] + -dtheta / b]
        q_xx, q_xy, q_xt, q_yy, q_yt, q_tt = model_noise(self._model, ds, dtheta, s_r, s_l, c, s, b)
        pxt, pyt, ptt = self._pxt, self._pyt, self._ptt
        self._pxx += -2.0 * dy * pxt + dy * dy * ptt + q_xx
        self._pxy += -dy * pyt + dx * pxt - dx * dy * ptt + q_xy
        self._pyy += 2.0 * dx * pyt + dx * dx * ptt + q_yy
        self._pxt = pxt + (-dy * ptt + q_xt)
        self._pyt = pyt + (dx * ptt + q_yt)
        self._ptt = ptt + q_tt
        self._x += dx
        self._y += dy
        self._h += dtheta
        self.steps += 1

    @property
    def pose(self) -> FloatArray:
        """(3,) current [x, y, theta], a fresh array."""
        return np.array([self._x, self._y, self._h])

    @property
    def sensitivity(self) -> FloatArray:
        """(3, 3) A_k = d X_k / d [RR, RL, b], a fresh array."""
        return np.array([self._ax, self._ay, self._at])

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
