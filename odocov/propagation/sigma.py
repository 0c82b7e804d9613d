"""Beyond first order: sigma points over the constant parameter errors (the "sigma" method).

The parameter error eps = p - p_hat (p = [RR, RL, b]) is constant over a run and has
only three components, so its non-linear effect on the pose can be propagated by
re-integrating the same counts at a few parameter sets. With eps = S z, S S^T = C_p
(a symmetric square root, so a singular C_p is fine) and z ~ N(0, I), the points are
the seven of the unscented transform (Julier & Uhlmann 1997) with n + kappa = 3, and
the three that cross them::

    z = 0,   z = +-h e_i  (i = 1..3),   z = h (e_i + e_j)  (i < j),   h = sqrt(3)

With d(z) = X_N(p_hat + S z) - X_N(p_hat) (summed step by step, so the small
differences keep their digits), the first and second derivatives of the endpoint in z
follow by differences::

    g_i  = (d(h e_i) - d(-h e_i)) / 2h
    H_ii = (d(h e_i) + d(-h e_i)) / h^2
    H_ij = (d(h e_i + h e_j) - d(h e_i) - d(h e_j)) / h^2

and the mean and covariance of the endpoint under eps ~ N(0, C_p) are those of its
second-order expansion d = g z + z^T H z / 2::

    mean shift      m = sum_i H_ii / 2                     (the second-order bias)
    parameter part  C_eps = sum_i g_i g_i^T + sum_i H_ii H_ii^T / 2 + sum_{i<j} H_ij H_ij^T
    C = C_eps + P_N                         (P_N, with C_0, from the exact method)

Written as C_eps = U U^T with the loadings U = [g_1, g_2, g_3, H_11 / sqrt(2),
H_22 / sqrt(2), H_33 / sqrt(2), H_12, H_13, H_23] (:attr:`SigmaMoments.loadings`; the
quadratic part is uncorrelated with the linear one, odd moments of z vanishing), the
parameter parts at two steps k, l of one run, or of two runs sharing the parameter
error, covary by U_k U_l^T: what the same-robot test stacks (:mod:`odocov.joint`).

Both are exact when the endpoint is quadratic in eps. The unscented transform alone
gets the mean right but not the variance of a quadratic effect whose principal axes are
not those of C_p (it never sees H_ij): on a closed square with spins, where the
first-order terms cancel across the ellipse's minor axis, that variance is what is
left, and in a comparison on 4000 simulated runs the seven points alone put 0.907 of
the truth inside the 95 % ellipse (first order 0.769; these ten points 0.938, an
ellipse with the sample mean and covariance of the truth 0.936).
:func:`check_linearisation` says when first order and sigma points disagree enough to
matter, and when the heading is so uncertain that no ellipse summarises the pose.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov._arrays import step_indices
from odocov.params import RobotParams
from odocov.propagation._streaming import Step, two_sum
from odocov.propagation.exact import ExactPropagator
from odocov.propagation.kinematics import (
    BlockReckoning,
    Integration,
    displacement,
    heading_at,
)
from odocov.stats import chi2_quantile

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

__all__ = [
    "COVERAGE_TOLERANCE",
    "HEADING_SIGMA_LIMIT_RAD",
    "SIGMA_STEP",
    "Comparison",
    "Linearisation",
    "SigmaMoments",
    "SigmaPropagator",
    "SigmaReckoning",
    "check_linearisation",
    "check_linearisations",
    "ellipse_coverage",
    "ellipse_coverages",
    "sigma_moments",
    "sigma_points",
    "symmetric_root",
]

#: h, the distance of the sigma points from the nominal one in standard deviations:
#: sqrt(n + kappa) of the unscented transform with n = 3, kappa = 0.
SIGMA_STEP = math.sqrt(3.0)
#: Heading standard uncertainty beyond which no ellipse is a good summary of the pose:
#: over +-2 sigma = +-20 deg the small-angle step cos(a) ~ 1 is already 6 % off.
HEADING_SIGMA_LIMIT_RAD = math.radians(10.0)
#: How far from p the first-order ellipse's share of the sigma-point distribution may lie
#: before the two are said to disagree (one percentage point).
COVERAGE_TOLERANCE = 0.01
#: The pairs (i, j) of the cross points, in order.
_PAIRS = ((0, 1), (0, 2), (1, 2))


def sigma_points(cov_params: npt.ArrayLike) -> FloatArray:
    """The parameter deviations eps of the sigma points other than the nominal one.

    Args:
        cov_params: (3, 3) C_p [m^2].

    Returns:
        (9, 3) deviations [m]: h s_1, h s_2, h s_3, then -h s_1, -h s_2, -h s_3, then
        h (s_1 + s_2), h (s_1 + s_3), h (s_2 + s_3), with s_i the columns of the
        symmetric square root of C_p (by eigen-decomposition).
    """
    c = np.asarray(cov_params, dtype=np.float64).reshape(3, 3)
    return _sigma_points(tuple(c.reshape(-1).tolist())).copy()


def symmetric_root(cov_params: npt.ArrayLike) -> FloatArray:
    """S, the symmetric square root of C_p (S S^T = C_p; a singular C_p is fine): the
    coordinates z of the sigma points, eps = S z.

    Args:
        cov_params: (3, 3) symmetric positive semi-definite C_p [m^2].
    """
    c = np.asarray(cov_params, dtype=np.float64).reshape(3, 3)
    values, vectors = np.linalg.eigh(0.5 * (c + c.T))
    return np.asarray((vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T)


@functools.lru_cache(maxsize=64)
def _sigma_points(cov: tuple[float, ...]) -> FloatArray:
    """:func:`sigma_points` of C_p given by its nine entries (one vehicle's logs share it)."""
    axes = SIGMA_STEP * symmetric_root(np.array(cov)).T  # rows h s_i
    cross = np.array([axes[i] + axes[j] for i, j in _PAIRS])
    return np.concatenate((axes, -axes, cross))


@dataclass(frozen=True)
class SigmaMoments:
    """The sigma points' answer at chosen steps.

    Attributes:
        shift: (K, 3) mean - nominal pose [m, m, rad].
        cov: (K, 3, 3) C_eps, the covariance due to the parameter errors.
        loadings: (K, 3, 9) U_k with C_eps = U_k U_k^T: the columns g_i (i = 1..3),
            H_ii / sqrt(2), then H_12, H_13, H_23.
    """

    shift: FloatArray
    cov: FloatArray
    loadings: FloatArray


def _moments(d: FloatArray) -> SigmaMoments:
    """Mean shift and covariance from (9, K, 3) pose differences d at the sigma points."""
    plus, minus, cross = d[0:3], d[3:6], d[6:9]
    h = SIGMA_STEP
    grad = (plus - minus) / (2.0 * h)  # g_i, (3, K, 3)
    diag = (plus + minus) / (h * h)  # H_ii
    off = np.array([cross[k] - plus[i] - plus[j] for k, (i, j) in enumerate(_PAIRS)]) / (h * h)
    shift = 0.5 * diag.sum(axis=0)
    cov = (
        np.einsum("mki,mkj->kij", grad, grad)
        + 0.5 * np.einsum("mki,mkj->kij", diag, diag)
        + np.einsum("mki,mkj->kij", off, off)
    )
    loadings = np.concatenate((grad, diag / math.sqrt(2.0), off)).transpose(1, 2, 0)
    return SigmaMoments(shift, cov, loadings)


def sigma_moments(
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    params: RobotParams,
    *,
    integration: Integration,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    at: npt.ArrayLike | None = None,
) -> SigmaMoments:
    """The mean shift and covariance due to the parameter errors over a run, at chosen steps.

    Args:
        n_right, n_left: (N,) counts per step.
        params: nominal parameters and C_p.
        integration: the scheme of each step.
        pose0: X_0 = [x, y, theta].
        at: (K,) step indices in 0..N (any order, repeats allowed); default ``[N]``.

    Returns:
        The mean shift, C_eps and its loadings at ``at``, in the order given.
    """
    nr = np.asarray(n_right, dtype=np.float64).reshape(-1)
    nl = np.asarray(n_left, dtype=np.float64).reshape(-1)
    n = nr.shape[0]
    index = step_indices(at, n)
    steps, inverse = np.unique(index, return_inverse=True)
    reckoning = SigmaReckoning(params, integration, pose0)
    reckoning.add(nr, nl, steps)
    result = reckoning.finish()
    return SigmaMoments(result.shift[inverse], result.cov[inverse], result.loadings[inverse])


class SigmaReckoning:
    """The sigma points' dead reckonings over a run whose steps arrive block by block.

    :func:`sigma_moments` for a log read in pieces: the same numbers, whatever the blocks.

    Args:
        params: nominal parameters and C_p.
        integration: the scheme of each step.
        pose0: X_0 = [x, y, theta].
        threads: work a long run's blocks on worker threads (:class:`BlockReckoning`).
    """

    def __init__(
        self,
        params: RobotParams,
        integration: Integration,
        pose0: npt.ArrayLike,
        *,
        threads: bool = True,
    ) -> None:
        nominal = params.nominal
        rows = np.vstack((nominal, nominal + sigma_points(params.cov_params)))
        heading0 = float(np.asarray(pose0, dtype=np.float64).reshape(3)[2])
        self._reckoning = BlockReckoning(
            rows, params.counts_per_revolution, integration, heading0, relative=True,
            threads=threads,
        )  # fmt: skip

    def add(self, n_right: FloatArray, n_left: FloatArray, keep: npt.ArrayLike = ()) -> None:
        """The next steps' counts, and the poses among them to keep (increasing k).

        A long run's blocks are worked on by worker threads
        (:mod:`odocov.propagation._background`): the arrays must not change after this
        call (as for any block fed).
        """
        self._reckoning.add(n_right, n_left, keep)

    def finish(self, keep: npt.ArrayLike = ()) -> SigmaMoments:
        """The mean shift and C_eps at the kept poses, in increasing k."""
        return _moments(self._reckoning.finish(keep)[1])

    def close(self) -> None:
        """Stop the worker threads of a run given up; harmless after :meth:`finish`."""
        self._reckoning.close()


class SigmaPropagator(ExactPropagator):
    """The sigma method one step at a time: the exact recursion and nine dead reckonings.

    Its ``pose`` is the dead-reckoned one, :attr:`mean` the sigma-point mean, :attr:`cov`
    the covariance about that mean and :attr:`first_order_cov` the exact method's.

    Args:
        params: nominal parameters and their uncertainty.
        pose0: X_0 = [x, y, theta].
        cov0: (3, 3) C_0 (default zero).
        integration: the scheme of each step (default ``arc``).
    """

    def _start(self, cov0: FloatArray) -> None:
        super()._start(cov0)
        rr, rl, b = (float(v) for v in self.params.nominal)
        deviations = sigma_points(self.params.cov_params).tolist()
        self._points = [(rr + d_r, rl + d_l, b + d_b) for d_r, d_l, d_b in deviations]
        # d_i, the x-y difference of each point from the nominal pose, with its two-sum error
        self._dev = [[0.0, 0.0, 0.0, 0.0] for _ in self._points]

    def step(self, n_right: float, n_left: float) -> Step:
        """Advance by one control cycle with nR, nL counts; the nominal step's kinematics."""
        st = super().step(n_right, n_left)
        dx0, dy0 = st.inc.dx, st.inc.dy
        h0, integration = self._odo.heading0, self.integration
        for (rr, rl, b), dev in zip(self._points, self._dev, strict=True):
            s_r, s_l = rr * st.a_r, rl * st.a_l
            heading = heading_at(h0, rr, rl, b, st.turn_r, st.turn_l)
            dx, dy = displacement(0.5 * (s_r + s_l), (s_r - s_l) / b, heading, integration)
            dev[0], dev[1] = two_sum(dev[0], dev[1], dx - dx0)
            dev[2], dev[3] = two_sum(dev[2], dev[3], dy - dy0)
        return st

    def _moments(self) -> SigmaMoments:
        turn_r, turn_l = self.turns
        h0, nominal = self._odo.heading0, self._odo.theta
        d = np.array(
            [
                [dev[0] + dev[1], dev[2] + dev[3], heading_at(h0, rr, rl, b, turn_r, turn_l)]
                for (rr, rl, b), dev in zip(self._points, self._dev, strict=True)
            ]
        )
        d[:, 2] -= nominal
        return _moments(d[:, None, :])

    @property
    def mean_shift(self) -> FloatArray:
        """(3,) the sigma-point mean minus the dead-reckoned pose."""
        return np.asarray(self._moments().shift[0])

    @property
    def mean(self) -> FloatArray:
        """(3,) the sigma-point mean of the pose."""
        return np.asarray(self.pose + self.mean_shift)

    @property
    def first_order_cov(self) -> FloatArray:
        """(3, 3) the exact method's C_k = A_k C_p A_k^T + P_k."""
        return super().cov

    @property
    def cov(self) -> FloatArray:
        """(3, 3) C_k = C_eps + P_k, about :attr:`mean`."""
        return np.asarray(self._moments().cov[0] + self.random_cov)


# --- when first order is not enough ----------------------------------------------------

#: Gauss-Legendre nodes of :func:`ellipse_coverage` on [-1, 1].
_GL_POINTS = 96


@functools.cache
def _gauss_legendre() -> tuple[FloatArray, FloatArray]:
    """The Gauss-Legendre nodes and weights on [-1, 1] (made at the first coverage: with
    numpy.polynomial's import they cost 9 ms, which a process that checks nothing need
    not pay)."""
    from numpy.polynomial.legendre import leggauss

    nodes, weights = leggauss(_GL_POINTS)
    nodes.setflags(write=False)
    weights.setflags(write=False)
    return nodes, weights


#: Directions around the disc of the three-dimensional case (periodic trapezoid rule).
_TURNS = 64
#: The outer integral of the two-dimensional case stops this many standard deviations out.
_TAIL_SD = 9.0


def _normal_cdf(z: FloatArray) -> FloatArray:
    """Phi(z) = erfc(-z / sqrt 2) / 2, point by point (numpy has no erfc; scipy's costs
    0.4 s to import for a few hundred values)."""
    flat = (z.reshape(-1) * -math.sqrt(0.5)).tolist()
    return 0.5 * np.fromiter(map(math.erfc, flat), np.float64, len(flat)).reshape(z.shape)


def _between(half_width: FloatArray, centre: FloatArray, sd: FloatArray) -> FloatArray:
    """P(|w| <= half_width) for w ~ N(centre, sd^2) (centre and sd broadcast against
    half_width; where sd is 0, whether the centre is within)."""
    spread = sd > 0.0
    safe = np.where(spread, sd, 1.0)
    inside = _normal_cdf((half_width - centre) / safe) - _normal_cdf((-half_width - centre) / safe)
    return np.where(spread, inside, (np.abs(centre) <= half_width).astype(np.float64))


def _gauss(w: FloatArray, centre: FloatArray, sd: FloatArray) -> FloatArray:
    return np.asarray(np.exp(-0.5 * ((w - centre) / sd) ** 2) / (sd * math.sqrt(2.0 * math.pi)))


#: Poses whose ring densities are summed at a time: their 96 x 64 points make arrays of
#: 1.5 MB, which stay in the cache (1000 poses: 50 ms in chunks of 16 to 64, 163 ms in
#: chunks of 250 the first time, 39 ms after, in a fresh process).
_RING_CHUNK = 32


def _ring_densities(
    rho: FloatArray, c: tuple[FloatArray, FloatArray], sd: tuple[FloatArray, FloatArray]
) -> FloatArray:
    """(L, len(rho)) the density of two independent normals N(c_i, sd_i^2) (each (L,))
    summed over the _TURNS points rho (cos phi, sin phi) of each circle.

    The exponent -(u1^2 + u2^2) / 2, u_i = (w_i - c_i) / sd_i, is a quadratic in rho
    whose coefficients depend on the direction only: rho^2 P + rho Q + R, so each of the
    L x len(rho) x _TURNS points costs two products, two sums and an exponential (the
    form with the differences took twice as long). Its rounding, below 1e-15 of the
    largest term (r^2 / sd^2), is far inside the quadrature's own error."""
    cos, sin = _turns()
    a1, a2 = 1.0 / (sd[0] * sd[0]), 1.0 / (sd[1] * sd[1])
    p = -0.5 * (np.outer(a1, cos * cos) + np.outer(a2, sin * sin))  # (L, T)
    q = np.outer(c[0] * a1, cos) + np.outer(c[1] * a2, sin)
    r = -0.5 * (c[0] * c[0] * a1 + c[1] * c[1] * a2)
    exponent = (rho * rho)[None, :, None] * p[:, None, :]
    exponent += rho[None, :, None] * q[:, None, :]
    exponent += r[:, None, None]
    np.exp(exponent, out=exponent)
    return np.asarray(exponent.sum(axis=2) / (2.0 * math.pi * sd[0] * sd[1])[:, None])


@functools.lru_cache(maxsize=1)
def _turns() -> tuple[FloatArray, FloatArray]:
    """cos phi and sin phi of the _TURNS directions around a circle."""
    phi = 2.0 * math.pi * np.arange(_TURNS) / _TURNS
    cos, sin = np.cos(phi), np.sin(phi)
    cos.setflags(write=False)
    sin.setflags(write=False)
    return cos, sin


@functools.lru_cache(maxsize=8)
def _disc(r: float) -> tuple[FloatArray, FloatArray]:
    """The nodes of the disc of radius r of the three-dimensional case: rho = r sin t over
    [0, r] (d rho = r cos t dt) and the half width r cos t of the ball along the narrowest
    axis there, 96 each (the directions around each circle: :func:`_turns`)."""
    t = 0.25 * math.pi * (1.0 + _gauss_legendre()[0])
    rho, half_width = r * np.sin(t), r * np.cos(t)
    for arr in (rho, half_width):
        arr.setflags(write=False)
    return rho, half_width


def ellipse_coverage(
    ellipse_cov: npt.ArrayLike, mean: npt.ArrayLike, cov: npt.ArrayLike, limit: float
) -> float:
    """P(e^T E^-1 e <= limit) for e ~ N(mean, cov) in 2 or 3 dimensions: how much of a
    normal distribution an ellipse (ellipsoid) centred on the origin holds.

    In coordinates where E is the identity and ``cov`` diagonal (variances mu_1 <= mu_2
    (<= mu_3), centre c) the ellipse is the ball of radius r = sqrt(limit), and the
    probability is the integral, over the ball's cross-section by the wider axes, of
    their normal density times P(|w_1| <= sqrt(r^2 - rho^2)) along the narrowest axis (a
    difference of normal distribution functions). With rho = r sin t the square root at
    the edge does not spoil Gauss-Legendre quadrature (96 nodes); in the plane the outer
    integral runs within 9 standard deviations of the centre, in space over the disc in
    polar coordinates (64 directions), or, for a distribution whose middle axis is below
    a quarter of the radius, over the box of 9 standard deviations around its centre cut
    by the disc (96 x 96 nodes: the disc's fixed nodes cannot follow a narrow peak, and
    gave probabilities above 1 at a hundredth of the radius). About 1e-10 for
    distributions of the ellipse's size; against 400 000 samples, within a few times
    their error down to a hundredth of the radius, and to about 5e-3 at a few
    thousandths (where the narrowest axis's probability is a step along a chord).

    Args:
        ellipse_cov: (d, d) E, positive definite, d = 2 or 3.
        mean: (d,) centre of the distribution.
        cov: (d, d) its covariance (positive semi-definite).
        limit: the squared radius, e.g. chi2_2(0.95) = 5.991.

    Returns:
        The probability, or NaN when E is not positive definite or a number is not finite
        (an overflowed propagation is reported by the caller's own finiteness check).
    """
    one = [np.asarray(a, dtype=np.float64)[None] for a in (ellipse_cov, mean, cov)]
    return float(ellipse_coverages(one[0], one[1], one[2], limit)[0])


def _cholesky(matrices: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Cholesky factors of a stack of matrices, and which have one (the others: NaN)."""
    try:
        factors = np.asarray(np.linalg.cholesky(matrices), dtype=np.float64)
        return factors, np.ones(matrices.shape[0], dtype=np.bool_)
    except np.linalg.LinAlgError:
        factors = np.full(matrices.shape, math.nan)
        ok = np.zeros(matrices.shape[0], dtype=bool)
        for i, m in enumerate(matrices):
            try:
                factors[i] = np.linalg.cholesky(m)
                ok[i] = True
            except np.linalg.LinAlgError:
                pass
        return factors, ok


def ellipse_coverages(
    ellipse_cov: FloatArray, mean: FloatArray, cov: FloatArray, limit: float
) -> FloatArray:
    """:func:`ellipse_coverage` of a stack: (L, d, d), (L, d), (L, d, d) -> (L,).

    Each is computed as alone (it is :func:`ellipse_coverage` that calls this one)."""
    e, m, c = (np.asarray(a, dtype=np.float64) for a in (ellipse_cov, mean, cov))
    dim = e.shape[-1]
    out = np.full(e.shape[0], math.nan)
    finite = np.isfinite(e).all(axis=(1, 2)) & np.isfinite(m).all(axis=1)
    finite &= np.isfinite(c).all(axis=(1, 2))
    chol, ok = _cholesky(e[finite])
    rows = np.flatnonzero(finite)[ok]
    if rows.size == 0:
        return out
    inverse = np.linalg.inv(chol[ok])  # L^-1 of 2x2 or 3x3 factors: one call, not solves
    centre = (inverse @ m[rows][:, :, None])[:, :, 0]
    whitened = inverse @ c[rows] @ inverse.transpose(0, 2, 1)  # L^-1 S L^-T
    mu, vectors = np.linalg.eigh(0.5 * (whitened + whitened.transpose(0, 2, 1)))
    sd = np.sqrt(np.maximum(mu, 0.0))
    cc = (vectors.transpose(0, 2, 1) @ centre[:, :, None])[:, :, 0]
    r = math.sqrt(limit)
    nodes, weights = _gauss_legendre()
    value = np.empty(rows.shape[0])
    still = sd[:, -1] == 0.0  # no spread at all: the centre is inside or not
    value[still] = ((cc[still] ** 2).sum(axis=1) <= limit).astype(np.float64)
    spread = ~still
    sd, cc = sd[spread], cc[spread]
    if dim == 2:
        lo = np.maximum(-r, cc[:, 1] - _TAIL_SD * sd[:, 1])
        hi = np.minimum(r, cc[:, 1] + _TAIL_SD * sd[:, 1])
        t_lo, t_hi = np.arcsin(np.clip(lo / r, -1.0, 1.0)), np.arcsin(np.clip(hi / r, -1.0, 1.0))
        t = (0.5 * (t_hi + t_lo))[:, None] + (0.5 * (t_hi - t_lo))[:, None] * nodes
        w, half_width = r * np.sin(t), r * np.cos(t)
        integrand = _gauss(w, cc[:, 1:2], sd[:, 1:2])
        integrand *= _between(half_width, cc[:, 0:1], sd[:, 0:1])
        integrand *= half_width
        inner = 0.5 * (t_hi - t_lo) * np.sum(weights * integrand, axis=1)
        value[spread] = np.where(lo >= hi, 0.0, inner)
    else:
        where = np.flatnonzero(spread)
        narrow = sd[:, 1] < _NARROW * r  # the narrower of the two axes of the disc
        if np.any(narrow):
            value[where[narrow]] = _ball_by_box(cc[narrow], sd[narrow], r)
            where, cc, sd = where[~narrow], cc[~narrow], sd[~narrow]
        value[where] = _ball_by_rings(cc, sd, r)
    out[rows] = value
    return out


def _ball_by_rings(cc: FloatArray, sd: FloatArray, r: float) -> FloatArray:
    """P(|w| <= r) for w ~ N(cc, diag(sd^2)) in space (each (L, 3), sd increasing): over
    the disc of the two wider axes in polar coordinates (:func:`_disc`, :func:`_turns`),
    times the exact P along the narrowest axis."""
    _, weights = _gauss_legendre()
    rho, half_width = _disc(r)
    sd_mid = np.maximum(sd[:, 1], 1e-3 * sd[:, 2])  # a flat distribution, as a very thin one
    density = np.empty((cc.shape[0], rho.shape[0]))
    for k in range(0, cc.shape[0], _RING_CHUNK):  # a chunk's points stay in the cache
        part = slice(k, k + _RING_CHUNK)
        middle = (cc[part, 1], cc[part, 2])
        density[part] = _ring_densities(rho, middle, (sd_mid[part], sd[part, 2]))
    ring = density * (2.0 * math.pi / _TURNS)  # integral over phi at each rho
    integrand = ring * _between(half_width, cc[:, 0:1], sd[:, 0:1]) * rho * half_width
    return np.asarray(0.25 * math.pi * np.sum(weights * integrand, axis=1))


#: Below this share of the ball's radius, the middle standard deviation of a distribution
#: in space (the narrower of the disc's two axes) makes it too narrow for the disc's fixed
#: nodes (at a tenth of the radius they are off by several times the error of 200 000
#: samples, at a hundredth they give probabilities above 1): :func:`_ball_by_box` takes it.
_NARROW = 0.25


def _ball_by_box(cc: FloatArray, sd: FloatArray, r: float) -> FloatArray:
    """P(|w| <= r) for w ~ N(cc, diag(sd^2)) in space (each (L, 3), sd increasing) for
    distributions much narrower than the ball: over the box of +-9 standard deviations
    of the two wider axes around the centre, cut by the disc, Gauss-Legendre in w1 = r
    sin t1 and, along each such chord, in w2 = rho sin t2 (rho = r cos t1, the square
    roots at the edges so smoothed), times the exact P along the narrowest axis."""
    nodes, weights = _gauss_legendre()
    c0, c1, c2 = cc[:, 0], cc[:, 1], cc[:, 2]
    s0, s1 = sd[:, 0], np.maximum(sd[:, 1], 1e-3 * sd[:, 2])
    s2 = sd[:, 2]
    lo1 = np.maximum(-r, c1 - _TAIL_SD * s1)
    hi1 = np.minimum(r, c1 + _TAIL_SD * s1)
    a_lo, a_hi = np.arcsin(np.clip(lo1 / r, -1.0, 1.0)), np.arcsin(np.clip(hi1 / r, -1.0, 1.0))
    t1 = (0.5 * (a_hi + a_lo))[:, None] + (0.5 * (a_hi - a_lo))[:, None] * nodes  # (L, n)
    w1, chord = r * np.sin(t1), r * np.cos(t1)  # the chord's half length at w1
    lo2 = np.maximum(-chord, (c2 - _TAIL_SD * s2)[:, None])
    hi2 = np.minimum(chord, (c2 + _TAIL_SD * s2)[:, None])
    safe = np.where(chord > 0.0, chord, 1.0)
    b_lo = np.arcsin(np.clip(lo2 / safe, -1.0, 1.0))
    b_hi = np.arcsin(np.clip(hi2 / safe, -1.0, 1.0))
    t2 = (0.5 * (b_hi + b_lo))[..., None] + (0.5 * (b_hi - b_lo))[..., None] * nodes
    w2, depth = chord[..., None] * np.sin(t2), chord[..., None] * np.cos(t2)  # (L, n, n)
    inner = _gauss(w2, c2[:, None, None], s2[:, None, None])
    inner *= _between(depth, c0[:, None, None], s0[:, None, None])
    inner *= depth  # d w2 = depth d t2
    along = 0.5 * (b_hi - b_lo) * np.sum(weights * inner, axis=2)
    along = np.where((lo2 < hi2) & (chord > 0.0), along, 0.0)
    outer = _gauss(w1, c1[:, None], s1[:, None]) * along * chord  # d w1 = chord d t1
    total = 0.5 * (a_hi - a_lo) * np.sum(weights * outer, axis=1)
    return np.asarray(np.where(lo1 < hi1, total, 0.0), dtype=np.float64)


@dataclass(frozen=True)
class Linearisation:
    """How far first order and the sigma points agree at one point of a run.

    Attributes:
        confidence: p of the ellipse compared.
        mean_shift: (3,) sigma-point mean - nominal pose [m, m, rad].
        first_order_coverage: the share of the sigma-point x-y distribution (mean and
            covariance, plus any reference covariance) that the first-order ellipse
            centred on the nominal pose holds; p when the two agree. NaN when the x-y
            covariance is singular.
        first_order_coverage_pose: the same for the full pose and its ellipsoid.
        semi_axis_ratio: (2,) first-order over sigma-point semi-axes (square roots of the
            generalised eigenvalues of the two x-y covariances, smaller first).
        heading_sigma_rad: the sigma-point heading standard uncertainty.
    """

    confidence: float
    mean_shift: FloatArray
    first_order_coverage: float
    first_order_coverage_pose: float
    semi_axis_ratio: FloatArray
    heading_sigma_rad: float

    @property
    def disagree(self) -> bool:
        """First order's ellipse or ellipsoid holds more or less than p +-
        COVERAGE_TOLERANCE of the sigma-point distribution."""
        return any(
            abs(v - self.confidence) > COVERAGE_TOLERANCE
            for v in (self.first_order_coverage, self.first_order_coverage_pose)
        )

    @property
    def heading_too_uncertain(self) -> bool:
        """The heading sigma exceeds HEADING_SIGMA_LIMIT_RAD: no ellipse summarises the pose."""
        return self.heading_sigma_rad > HEADING_SIGMA_LIMIT_RAD


@dataclass(frozen=True)
class Comparison:
    """First order and sigma points at one pose: what :func:`check_linearisation` compares.

    Attributes:
        first_order_cov: (3, 3) the exact method's C.
        sigma_cov: (3, 3) the sigma method's C.
        mean_shift: (3,) sigma-point mean - nominal pose.
    """

    first_order_cov: FloatArray
    sigma_cov: FloatArray
    mean_shift: FloatArray


def check_linearisation(
    pair: Comparison, *, extra_cov: npt.ArrayLike | None = None, confidence: float = 0.95
) -> Linearisation:
    """Compare first order and sigma points at one pose.

    Args:
        pair: the two answers.
        extra_cov: (3, 3) a covariance added to both (a reference fix's), or None.
        confidence: p of the ellipse.

    Returns:
        The comparison; its ``disagree`` and ``heading_too_uncertain`` say whether a
        report should warn.
    """
    extra = np.zeros((3, 3)) if extra_cov is None else np.asarray(extra_cov, dtype=np.float64)
    return check_linearisations([pair], extra[None], confidence=confidence)[0]


def check_linearisations(
    pairs: Sequence[Comparison], extra_covs: npt.ArrayLike, *, confidence: float = 0.95
) -> list[Linearisation]:
    """:func:`check_linearisation` of many poses at once (``extra_covs``: (L, 3, 3)), each
    as alone (it is check_linearisation that calls this one)."""
    extra = np.asarray(extra_covs, dtype=np.float64).reshape(-1, 3, 3)
    first = np.array([p.first_order_cov for p in pairs], dtype=np.float64).reshape(-1, 3, 3)
    second = np.array([p.sigma_cov for p in pairs], dtype=np.float64).reshape(-1, 3, 3)
    first, second = first + extra, second + extra
    shift = np.array([p.mean_shift for p in pairs], dtype=np.float64).reshape(-1, 3)
    coverage = ellipse_coverages(
        first[:, :2, :2], shift[:, :2], second[:, :2, :2], chi2_quantile(confidence, 2)
    )
    coverage_pose = ellipse_coverages(first, shift, second, chi2_quantile(confidence, 3))
    ratio = np.full((len(pairs), 2), math.nan)
    chol, ok = _cholesky(second[:, :2, :2])
    if np.any(ok):
        inner = np.linalg.solve(chol[ok], first[ok, :2, :2])
        whitened = np.linalg.solve(chol[ok], inner.transpose(0, 2, 1))
        values = np.linalg.eigvalsh(0.5 * (whitened + whitened.transpose(0, 2, 1)))
        ratio[ok] = np.sqrt(np.maximum(values, 0.0))
    heading = np.sqrt(np.maximum(second[:, 2, 2] - extra[:, 2, 2], 0.0))
    out = []
    for i in range(len(pairs)):
        r, m = ratio[i].copy(), shift[i].copy()
        r.setflags(write=False)
        m.setflags(write=False)
        out.append(
            Linearisation(
                confidence=confidence,
                mean_shift=m,
                first_order_coverage=float(coverage[i]),
                first_order_coverage_pose=float(coverage_pose[i]),
                semi_axis_ratio=r,
                heading_sigma_rad=float(heading[i]),
            )
        )
    return out
