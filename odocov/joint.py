"""One vehicle, many runs: the stacked model of their innovations and its chi-square test.

The set statistics of :mod:`odocov.verify` treat runs as independent, which holds for
a fleet (every vehicle has its own parameter error). The runs of *one* vehicle share
one parameter error eps = p - p_hat (p = [RR, RL, b], covariance C_p), so their
innovations are correlated. To first order (the exact method, the paper's eq. 3 extended to
constant parameter errors), the innovation of run i at its fix k is::

    e_ik = A_ik eps + w_ik + r_ik

with A_ik the sensitivity d X / d p at the fix, w_ik the random part of the odometry
error (model noise and the start fix's error, covariance P_ik) and r_ik the fix's own
error (C_fix). Stacking every chosen fix of every run::

    Cov(e_ik, e_jl) = A_ik C_p A_jl^T                      (i != j: only the shared eps)
    Cov(e_ik, e_il) = A_ik C_p A_il^T + Phi(l, k) P_ik      (k <= l in time, same run)
    Cov(e_ik, e_ik) = C_odo,ik + C_fix,ik

where Phi(l, k) = F_{l-1} ... F_k = I + [-(y_l - y_k), x_l - x_k, 0]^T e3^T carries the
random error at fix k on to fix l (every F_j = I + v_j e3^T with e3^T v_j = 0, so the
product sums the v_j). Written as Sigma = blockdiag(V_i) + A C_p A^T, the stacked
statistic d2 = e^T Sigma^-1 e is chi-square with N degrees of freedom (N the number of
stacked innovations) when the declared uncertainty is right; the same Gaussian is the
likelihood that calibration maximises (:mod:`odocov.calibrate`). Both are evaluated
run by run with the Woodbury identity, never building the N x N matrix unless a run's
own block V_i is singular::

    Sigma^-1 = V^-1 - V^-1 A L K^-1 L^T A^T V^-1,    K = I + L^T A^T V^-1 A L
    log det Sigma = sum_i log det V_i + log det K

with C_p = L L^T (L of full column rank: parameters with zero uncertainty drop out).

The sigma method (:mod:`odocov.propagation.sigma`) carries the parameter error beyond
first order, e_ik = g_ik z + z^T H_ik z / 2 + w_ik + r_ik with eps = S z (S S^T = C_p,
symmetric) and g, H the sigma points' derivatives. Both parts are shared by the runs, and
they are uncorrelated, so Cov(e_ik, e_jl) takes U_ik U_jl^T in place of A C_p A^T, with U
the sigma points' loadings (:attr:`odocov.propagation.sigma.SigmaMoments.loadings`,
C_eps = U U^T): Sigma = blockdiag(V_i) + U U^T, the same identity with nine columns
(:func:`shared_part`), and one run's endpoint alone is tested as its own ellipse tests
it. V_i holds only what is a run's own (the random part and C_fix), so it is positive
semi-definite however many fixes a run has.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.propagation.sigma import symmetric_root
from odocov.stats import chi2_quantile, chi2_sf

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

__all__ = [
    "RunBlock",
    "StackedTest",
    "Woodbury",
    "batches",
    "cov_root",
    "fix_cross_covariance",
    "group_sizes",
    "known_rows",
    "run_block",
    "shared_part",
    "stacked_chi2",
    "stacked_test",
    "transition",
    "woodbury",
]


def transition(xy_from: npt.ArrayLike, xy_to: npt.ArrayLike) -> FloatArray:
    """Phi(l, k): how an error of the pose at one fix carries on to a later one.

    Args:
        xy_from: (2,) odometric position [x, y] at fix k [m].
        xy_to: (2,) odometric position at fix l >= k [m].

    Returns:
        (3, 3) I + [-(y_l - y_k), x_l - x_k, 0]^T e3^T.
    """
    d = np.asarray(xy_to, dtype=np.float64) - np.asarray(xy_from, dtype=np.float64)
    phi = np.eye(3)
    phi[0, 2], phi[1, 2] = -d[1], d[0]
    return phi


def fix_cross_covariance(xy: npt.ArrayLike, random_cov: npt.ArrayLike) -> FloatArray:
    """Covariance of the random parts w_k of one run at K fix times, stacked.

    Block (l, k) is Cov(w_l, w_k) = Phi(l, k) P_k for k <= l (and its transpose above
    the diagonal): what was random at fix k is carried on by the motion in between,
    and what is added after k is independent of it.

    Args:
        xy: (K, 2) odometric positions at the fixes, in time order [m].
        random_cov: (K, 3, 3) P_k, the random part of the covariance at each fix
            (:attr:`odocov.propagation.Propagation.random_cov`).

    Returns:
        (3K, 3K) symmetric; row 3k + a is axis a (x, y, theta) of fix k.
    """
    pos = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    p = np.asarray(random_cov, dtype=np.float64).reshape(-1, 3, 3)
    k = pos.shape[0]
    d = pos[:, None, :] - pos[None, :, :]  # d[l, k] = xy_l - xy_k
    v = np.stack((-d[..., 1], d[..., 0], np.zeros((k, k))), axis=-1)  # (K, K, 3)
    # Phi(l, k) P_k = P_k + v_lk (e3^T P_k): the heading row of P_k, scaled by v.
    below = p[None, :, :, :] + v[:, :, :, None] * p[None, :, 2, None, :]  # (l, k, 3, 3)
    lower = np.arange(k)[:, None] >= np.arange(k)[None, :]
    blocks = np.where(lower[:, :, None, None], below, np.swapaxes(below, 0, 1).swapaxes(2, 3))
    w = blocks.transpose(0, 2, 1, 3).reshape(3 * k, 3 * k)
    return np.asarray(0.5 * (w + w.T), dtype=np.float64)


def known_rows(known: npt.ArrayLike) -> IndexArray:
    """The stacked rows (3k + axis) of the axes the fixes know, in order.

    Args:
        known: (K, 3) True where fix k knows x, y, theta.
    """
    return np.flatnonzero(np.asarray(known, dtype=bool).reshape(-1)).astype(np.intp)


@dataclass(frozen=True)
class RunBlock:
    """One run's part of the stacked model.

    Attributes:
        residual: (n,) the stacked innovations (fix - odometry) of the chosen fixes and axes.
        sensitivity: (n, 3) the matching rows of A_k = d X_k / d [RR, RL, b].
        cov: (n, n) V_i, their covariance apart from the shared parameter error: the
            random part across fixes and the fixes' own covariance.
        loadings: (n, 9) the matching rows of U_k, the sigma points' loadings of the
            parameter error (in place of A_k L); None for the first-order methods.
    """

    residual: FloatArray
    sensitivity: FloatArray
    cov: FloatArray
    loadings: FloatArray | None = None

    @property
    def size(self) -> int:
        """n, the number of stacked innovations."""
        return int(self.residual.shape[0])


def run_block(
    xy: npt.ArrayLike,
    innovation: npt.ArrayLike,
    sensitivity: npt.ArrayLike,
    random_cov: npt.ArrayLike,
    own_cov: npt.ArrayLike,
    known: npt.ArrayLike,
    loadings: npt.ArrayLike | None = None,
) -> RunBlock:
    """One run's block from its K fixes: the known axes, in time order.

    Args:
        xy: (K, 2) odometric positions at the fixes [m].
        innovation: (K, 3) fix - odometry (heading wrapped); unknown axes may be NaN.
        sensitivity: (K, 3, 3) A_k at the fixes.
        random_cov: (K, 3, 3) P_k, carried between fixes by :func:`fix_cross_covariance`.
        own_cov: (K, 3, 3) added to each fix's own block only: its covariance C_fix (and
            whatever else belongs to that fix alone).
        known: (K, 3) True where the fix knows the axis.
        loadings: (K, 3, 9) U_k at the fixes (sigma points), or None.

    Returns:
        The block with V_i = the cross covariance of P plus blockdiag(own_cov), restricted
        to the known axes.
    """
    e = np.asarray(innovation, dtype=np.float64).reshape(-1, 3)
    k = e.shape[0]
    own = np.asarray(own_cov, dtype=np.float64).reshape(k, 3, 3)
    v = fix_cross_covariance(xy, random_cov)
    for i in range(k):
        v[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] += 0.5 * (own[i] + own[i].T)
    rows = known_rows(known)
    a = np.asarray(sensitivity, dtype=np.float64).reshape(3 * k, 3)
    u = None
    if loadings is not None:
        u = np.asarray(loadings, dtype=np.float64).reshape(3 * k, -1)[rows]
    return RunBlock(e.reshape(-1)[rows], a[rows], v[np.ix_(rows, rows)], u)


def shared_part(
    blocks: Sequence[RunBlock], cov_params: npt.ArrayLike
) -> tuple[list[RunBlock], FloatArray]:
    """The blocks with the whole of their shared part in ``sensitivity``, and its root.

    First order: the blocks as they are and L (:func:`cov_root`), Sigma's shared part
    A L L^T A^T. With sigma points: blocks whose sensitivity is U_i and the identity as
    root, the shared part U U^T; a first-order block among them takes [A_i S, 0], the
    first order in the same coordinates z (S the symmetric root of C_p, as the sigma
    points use).

    Args:
        blocks: the runs' blocks.
        cov_params: (3, 3) C_p of the shared parameter error [m^2].

    Returns:
        The blocks and the root that :func:`woodbury` takes.
    """
    width = max((b.loadings.shape[1] for b in blocks if b.loadings is not None), default=0)
    if width == 0:
        return list(blocks), cov_root(cov_params)
    s = symmetric_root(cov_params)
    out = []
    for b in blocks:
        u = b.loadings
        if u is None:
            u = np.zeros((b.size, width))
            u[:, :3] = b.sensitivity @ s
        out.append(RunBlock(b.residual, u, b.cov))
    return out, np.eye(width)


def cov_root(cov_params: npt.ArrayLike) -> FloatArray:
    """L with C_p = L L^T and full column rank (directions of zero variance dropped).

    Args:
        cov_params: (3, 3) symmetric positive semi-definite C_p [m^2].

    Returns:
        (3, q), q = rank of C_p (0 to 3).
    """
    c = np.asarray(cov_params, dtype=np.float64).reshape(3, 3)
    values, vectors = np.linalg.eigh(0.5 * (c + c.T))
    keep = values > 1e-12 * max(float(values[-1]), 0.0)
    if float(values[-1]) <= 0.0:
        keep[:] = False
    return np.asarray(vectors[:, keep] * np.sqrt(values[keep]), dtype=np.float64)


@dataclass(frozen=True)
class Woodbury:
    """The pieces of Sigma^-1 and log det Sigma that the test and calibration share.

    Runs come in groups of equal size n (:func:`group_sizes`); each group's arrays hold
    its runs along axis 0.

    Attributes:
        v: per group (G, n, n) V_i (:attr:`v_inv` is made from them when asked for).
        v_inv_r: per group (G, n) V_i^-1 r_i.
        u: per group (G, n, q) V_i^-1 A_i L.
        k: (q, q) K = I + L^T A^T V^-1 A L.
        c: (q,) L^T A^T V^-1 r.
        quad: sum_i r_i^T V_i^-1 r_i.
        logdet_v: sum_i log det V_i.
    """

    v: tuple[FloatArray, ...]
    v_inv_r: tuple[FloatArray, ...]
    u: tuple[FloatArray, ...]
    k: FloatArray
    c: FloatArray
    quad: float
    logdet_v: float

    @functools.cached_property
    def v_inv(self) -> tuple[FloatArray, ...]:
        """Per group (G, n, n) V_i^-1, made on first use (only the score needs them; the
        log-likelihood and d2 take V_i^-1 r_i and V_i^-1 A_i L from one solve)."""
        inverses: list[FloatArray] = []
        for v in self.v:
            inv = np.linalg.inv(v)
            inverses.append(np.asarray(0.5 * (inv + np.swapaxes(inv, 1, 2))))  # as V_i is
        return tuple(inverses)

    @property
    def d2(self) -> float:
        """e^T Sigma^-1 e = sum r^T V^-1 r - c^T K^-1 c."""
        if self.c.shape[0] == 0:
            return self.quad
        return self.quad - float(self.c @ np.linalg.solve(self.k, self.c))

    @property
    def logdet(self) -> float:
        """log det Sigma = sum log det V_i + log det K."""
        if self.c.shape[0] == 0:
            return self.logdet_v
        return self.logdet_v + float(np.linalg.slogdet(self.k)[1])

    def alpha(self) -> tuple[FloatArray, ...]:
        """Sigma^-1 e per group, (G, n): V_i^-1 r_i - V_i^-1 A_i L K^-1 c."""
        if self.c.shape[0] == 0:
            return self.v_inv_r
        kc = np.linalg.solve(self.k, self.c)
        return tuple(vr - u @ kc for vr, u in zip(self.v_inv_r, self.u, strict=True))


def group_sizes(sizes: Sequence[int]) -> tuple[IndexArray, ...]:
    """Runs grouped by their number of innovations, so that each group is one batch.

    Args:
        sizes: n_i of each run.

    Returns:
        For each distinct size (ascending), the indices of its runs in the order given.
    """
    order: dict[int, list[int]] = {}
    for i, n in enumerate(sizes):
        order.setdefault(n, []).append(i)
    return tuple(np.array(v, dtype=np.intp) for _, v in sorted(order.items()))


def woodbury(
    groups: Sequence[tuple[FloatArray, FloatArray, FloatArray]], root: FloatArray
) -> Woodbury | None:
    """The Woodbury pieces of Sigma = blockdiag(V_i) + A L L^T A^T, a batch of runs at a time.

    Args:
        groups: per group of runs of one size n, (r (G, n), A (G, n, p), V (G, n, n)):
            residuals, sensitivities (p = 3, or the sigma points' loadings of
            :func:`shared_part`) and symmetric covariances V_i.
        root: (p, q) L (:func:`cov_root`, or the identity of :func:`shared_part`).

    Returns:
        The pieces, or None when some V_i is not positive definite (Cholesky fails).
    """
    q = root.shape[1]
    k = np.eye(q)
    c = np.zeros(q)
    quad = 0.0
    logdet_v = 0.0
    vs: list[FloatArray] = []
    v_inv_rs: list[FloatArray] = []
    us: list[FloatArray] = []
    for r, sens, v in groups:
        try:
            chol = np.linalg.cholesky(v)  # V_i positive definite, and its log det
        except np.linalg.LinAlgError:
            return None
        a = sens @ root  # (G, n, q)
        # V_i^-1 [r_i, A_i L] in one solve (2/3 n^3 a run), not V_i^-1 first (4 n^3).
        solved = np.linalg.solve(v, np.concatenate((r[:, :, None], a), axis=2))
        v_inv_r, u = np.asarray(solved[:, :, 0]), np.asarray(solved[:, :, 1:])
        k += np.einsum("gni,gnj->ij", a, u)
        c += np.einsum("gni,gn->i", u, r)
        quad += float(np.einsum("gi,gi->", r, v_inv_r))
        logdet_v += 2.0 * float(np.sum(np.log(np.diagonal(chol, axis1=1, axis2=2))))
        vs.append(v)
        v_inv_rs.append(v_inv_r)
        us.append(u)
    return Woodbury(tuple(vs), tuple(v_inv_rs), tuple(us), 0.5 * (k + k.T), c, quad, logdet_v)


def batches(blocks: Sequence[RunBlock]) -> list[tuple[FloatArray, FloatArray, FloatArray]]:
    """The blocks as the groups :func:`woodbury` takes (runs of one size stacked)."""
    return [
        (
            np.stack([blocks[i].residual for i in index]),
            np.stack([blocks[i].sensitivity for i in index]),
            np.stack([blocks[i].cov for i in index]),
        )
        for index in group_sizes([b.size for b in blocks])
    ]


def _dense_chi2(blocks: Sequence[RunBlock], root: FloatArray) -> tuple[float, int]:
    """d2 and the rank of Sigma from the whole stacked matrix (some V_i singular).

    A component of e along a direction of zero variance gives an infinite d2; the
    degrees of freedom are the rank of Sigma.
    """
    n = sum(b.size for b in blocks)
    sigma = np.zeros((n, n))
    a = np.concatenate([b.sensitivity for b in blocks]) @ root
    e = np.concatenate([b.residual for b in blocks])
    at = 0
    for b in blocks:
        sigma[at : at + b.size, at : at + b.size] = b.cov
        at += b.size
    sigma += a @ a.T
    values, vectors = np.linalg.eigh(0.5 * (sigma + sigma.T))
    tol = 1e-12 * max(float(values[-1]), 0.0)
    null = values <= tol
    proj = vectors.T @ e
    if np.any(np.abs(proj[null]) > 1e-12 * max(float(np.max(np.abs(e), initial=0.0)), 1.0)):
        return math.inf, int(np.count_nonzero(~null))
    return float(np.sum(proj[~null] ** 2 / values[~null])), int(np.count_nonzero(~null))


def stacked_chi2(blocks: Sequence[RunBlock], cov_params: npt.ArrayLike) -> tuple[float, int]:
    """The stacked statistic e^T Sigma^-1 e and its degrees of freedom.

    Args:
        blocks: one per run (a run without innovations may be left out).
        cov_params: (3, 3) C_p of the shared parameter error [m^2].

    Returns:
        (d2, dof): dof is the number of stacked innovations when every V_i is positive
        definite, else the rank of Sigma (d2 infinite when e has a component where
        Sigma has none).
    """
    kept = [b for b in blocks if b.size]
    if not kept:
        raise ValueError("the stacked test needs at least one innovation")
    kept, root = shared_part(kept, cov_params)
    w = woodbury(batches(kept), root)
    if w is None:
        return _dense_chi2(kept, root)
    return max(w.d2, 0.0), sum(b.size for b in kept)


@dataclass(frozen=True)
class StackedTest:
    """The stacked chi-square test of one vehicle's runs.

    Attributes:
        d2: e^T Sigma^-1 e over every stacked innovation.
        dof: its degrees of freedom (the number of innovations, or the rank of Sigma).
        runs: how many runs were stacked.
        alpha: significance level.
        p_value: P(chi2_dof >= d2): small when the declared uncertainty is too small.
        lower: chi2_dof(alpha / 2); below it the declared uncertainty is too large.
        upper: chi2_dof(1 - alpha / 2).
    """

    d2: float
    dof: int
    runs: int
    alpha: float
    p_value: float
    lower: float
    upper: float

    @property
    def rejected(self) -> bool:
        """Whether the test rejects "the declared uncertainty holds" at alpha (one-sided)."""
        return self.p_value < self.alpha


def stacked_test(
    blocks: Sequence[RunBlock], cov_params: npt.ArrayLike, alpha: float = 0.05
) -> StackedTest:
    """:func:`stacked_chi2` with its p-value and two-sided bounds at ``alpha``."""
    d2, dof = stacked_chi2(blocks, cov_params)
    return StackedTest(
        d2=d2,
        dof=dof,
        runs=sum(1 for b in blocks if b.size),
        alpha=alpha,
        p_value=chi2_sf(d2, dof),
        lower=chi2_quantile(alpha / 2.0, dof),
        upper=chi2_quantile(1.0 - alpha / 2.0, dof),
    )
