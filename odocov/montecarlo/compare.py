"""How a propagated covariance compares with Monte Carlo, and the paper's other checks.

- :func:`compare_covariance`: the paper's measure (relative difference of 2-norms of the
  x-y block and of the 3x3, eq. 7), the relative Frobenius distance, the angle between
  the x-y principal axes, the ratios of their eigenvalues and of the standard deviations,
  and each entry's difference in standard errors of the sample covariance;
- :func:`normality_test`: Pearson's chi-square goodness of fit of the runs' squared
  Mahalanobis distances against the chi-square distribution they have when the runs are
  normal (the paper's normality test, sec. III-B);
- :func:`envelope_check`: the paper's deterministic check (sec. III-A, Figs. 2-3): the
  path re-integrated with one parameter at +-k sigma against the k sigma ellipses of the
  nominal path computed with that parameter's uncertainty alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.params import PARAMETER_KEYS, ModelUncertainty, RobotParams
from odocov.propagation import Method, propagate
from odocov.propagation.kinematics import Integration, dead_reckon
from odocov.stats import chi2_cdf, chi2_quantile

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

__all__ = [
    "SAMPLING_ALPHA",
    "CovarianceComparison",
    "Envelope",
    "Normality",
    "compare_covariance",
    "envelope_check",
    "marginal_normality",
    "normal_quantile",
    "normality_test",
]

#: Family-wise level at which a covariance is said to differ from Monte Carlo by more
#: than sampling error (over the six distinct entries, Bonferroni).
SAMPLING_ALPHA = 0.01
#: Level of the normality test (the paper's 95 % confidence).
NORMALITY_ALPHA = 0.05
#: Eigenvalues of the sample correlation matrix below this, relative to the largest,
#: are a direction the runs do not spread in (e.g. no wheelbase uncertainty).
RANK_TOLERANCE = 1e-10


def _wrap_half_turn(angle: float) -> float:
    """An angle between two axes (not directions), wrapped to (-pi/2, pi/2]."""
    wrapped = math.remainder(angle, math.pi)
    return wrapped if wrapped > -math.pi / 2 else wrapped + math.pi


def _major_axis(cov_xy: FloatArray) -> tuple[float, FloatArray]:
    """Orientation of the major axis [rad] and the eigenvalues (larger first)."""
    values, vectors = np.linalg.eigh(0.5 * (cov_xy + cov_xy.T))
    major = vectors[:, 1]
    return math.atan2(float(major[1]), float(major[0])), values[::-1].copy()


def _relative(a: float, b: float) -> float:
    """(a - b) / b (0 when both are 0, inf when only b is)."""
    return (a - b) / b if b > 0.0 else (0.0 if a == b else math.inf)


def _norm2(c: FloatArray) -> float:
    """The 2-norm of a symmetric matrix: its largest absolute eigenvalue."""
    return float(np.linalg.norm(c, 2))


def _distance(p: FloatArray, s: FloatArray) -> float:
    """|p - s|_F / |s|_F (0 when both are 0, inf when only s is)."""
    size = float(np.linalg.norm(s))
    gap = float(np.linalg.norm(p - s))
    return gap / size if size > 0.0 else (0.0 if gap == 0.0 else math.inf)


def _safe_ratio(a: FloatArray, b: FloatArray) -> FloatArray:
    """a / b element-wise, NaN where b is not positive."""
    positive = b > 0.0
    return np.where(positive, a / np.where(positive, b, 1.0), np.nan)


@dataclass(frozen=True)
class CovarianceComparison:
    """A propagated covariance P against the Monte Carlo sample covariance S at one point.

    Attributes:
        norm2_xy: (|P_xy|_2 - |S_xy|_2) / |S_xy|_2, the paper's measure on the x-y block
            (signed: negative when P is smaller).
        norm2: the same on the 3x3 (metres and radians mixed, as in the paper's eq. 7).
        frobenius_xy: |P_xy - S_xy|_F / |S_xy|_F.
        frobenius: the same on the 3x3.
        axis_angle_rad: P_xy's major axis minus S_xy's, wrapped to (-pi/2, pi/2].
        eigenvalue_ratio: (2,) P_xy's eigenvalues over S_xy's, the larger first.
        sigma_ratio: (3,) sqrt(P_ii / S_ii) for x, y, theta.
        z: (3, 3) (P - S) / se(S), se from the runs' fourth moments.
        z_limit: |z| beyond which an entry differs by more than sampling error
            (two-sided, SAMPLING_ALPHA over the six distinct entries).
    """

    norm2_xy: float
    norm2: float
    frobenius_xy: float
    frobenius: float
    axis_angle_rad: float
    eigenvalue_ratio: FloatArray
    sigma_ratio: FloatArray
    z: FloatArray
    z_limit: float

    @property
    def max_z(self) -> float:
        """The largest |z| over the entries."""
        finite = np.abs(self.z[np.isfinite(self.z)])
        return float(finite.max()) if finite.size else math.nan

    @property
    def within_sampling_error(self) -> bool:
        """Every entry agrees with Monte Carlo within sampling error."""
        return bool(np.all(np.abs(self.z) <= self.z_limit))


def compare_covariance(
    propagated: npt.ArrayLike,
    sample: npt.ArrayLike,
    standard_errors: npt.ArrayLike,
    alpha: float = SAMPLING_ALPHA,
) -> CovarianceComparison:
    """Compare a propagated covariance with a Monte Carlo one.

    Args:
        propagated: (3, 3) P.
        sample: (3, 3) S, the runs' sample covariance.
        standard_errors: (3, 3) the standard errors of S's entries.
        alpha: family-wise level of the sampling-error verdict.
    """
    p = np.asarray(propagated, dtype=np.float64)
    s = np.asarray(sample, dtype=np.float64)
    se = np.asarray(standard_errors, dtype=np.float64)
    p, s = 0.5 * (p + p.T), 0.5 * (s + s.T)
    p_angle, p_values = _major_axis(p[:2, :2])
    s_angle, s_values = _major_axis(s[:2, :2])
    # an entry the runs do not spread in (se 0) agrees exactly or not at all
    exact = np.where(p == s, 0.0, np.inf)
    z = np.where(se > 0.0, (p - s) / np.where(se > 0.0, se, 1.0), exact)
    entries = 6
    limit = math.sqrt(chi2_quantile(1.0 - alpha / entries, 1))
    return CovarianceComparison(
        norm2_xy=_relative(_norm2(p[:2, :2]), _norm2(s[:2, :2])),
        norm2=_relative(_norm2(p), _norm2(s)),
        frobenius_xy=_distance(p[:2, :2], s[:2, :2]),
        frobenius=_distance(p, s),
        axis_angle_rad=_wrap_half_turn(p_angle - s_angle),
        eigenvalue_ratio=_safe_ratio(p_values, s_values),
        sigma_ratio=np.sqrt(_safe_ratio(np.maximum(np.diag(p), 0.0), np.diag(s))),
        z=z,
        z_limit=limit,
    )


@dataclass(frozen=True)
class Normality:
    """Pearson's chi-square test that the runs are normal, on their Mahalanobis distances.

    If the runs are normal, d2_i = (X_i - m)^T S^+ (X_i - m) follows the chi-square
    distribution with r degrees of freedom (r the rank of S). The d2 are counted in
    ``bins`` classes of equal probability under it; X^2 = sum (O - E)^2 / E then follows
    chi-square with bins - 1 degrees of freedom.

    Attributes:
        dof: r, the dimensions the runs spread in.
        bins: the number of classes.
        samples: the runs tested.
        statistic: X^2.
        p_value: P(chi2_{bins-1} >= X^2).
        alpha: the level of the test.
    """

    dof: int
    bins: int
    samples: int
    statistic: float
    p_value: float
    alpha: float

    @property
    def normal(self) -> bool:
        """Normality is not rejected at ``alpha``."""
        return self.p_value >= self.alpha


def normal_bins(samples: int) -> int:
    """Classes for the test: about n^0.4 (5 to 100), so each expects 5 runs or more."""
    return int(min(100, max(5, round(samples**0.4), 1)))


def mahalanobis_rank(
    deviations: npt.ArrayLike, tolerance: float = RANK_TOLERANCE
) -> tuple[FloatArray, int]:
    """The runs' squared Mahalanobis distances from their mean, and the rank they use.

    Directions in which the runs do not spread (relative eigenvalue of their correlation
    matrix below ``tolerance``) are left out.

    Args:
        deviations: (m, d) the runs (any common offset).

    Returns:
        ((m,) d2, rank).
    """
    d = np.asarray(deviations, dtype=np.float64)
    centred = d - d.mean(axis=0)
    cov = centred.T @ centred / max(d.shape[0] - 1, 1)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    spread = sd > 0.0
    if not np.any(spread):
        return np.zeros(d.shape[0]), 0
    scaled = centred[:, spread] / sd[spread]
    values, vectors = np.linalg.eigh(
        np.corrcoef(scaled, rowvar=False).reshape(int(spread.sum()), int(spread.sum()))
    )
    keep = values > tolerance * float(values[-1])
    z = scaled @ vectors[:, keep]
    return np.asarray(np.sum(z * z / values[keep], axis=1)), int(keep.sum())


def normality_test(
    deviations: npt.ArrayLike, alpha: float = NORMALITY_ALPHA, bins: int | None = None
) -> Normality:
    """Pearson's chi-square goodness of fit of the runs' Mahalanobis distances.

    Args:
        deviations: (m, d) the runs' poses (or any blocks of them), m >= 10.
        alpha: level of the test.
        bins: classes; default :func:`normal_bins`.

    Raises:
        ValueError: fewer than 10 runs.
    """
    d = np.asarray(deviations, dtype=np.float64)
    n = d.shape[0]
    if n < 10:
        raise ValueError(f"a normality test needs at least 10 runs, got {n}")
    d2, rank = mahalanobis_rank(d)
    if rank == 0:
        return Normality(0, 0, n, math.nan, math.nan, alpha)
    k = normal_bins(n) if bins is None else bins
    return _pearson(d2, [chi2_quantile(j / k, rank) for j in range(1, k)], rank, alpha)


def normal_quantile(p: float) -> float:
    """The standard normal quantile, from chi-square with 1 dof (z^2 ~ chi2_1)."""
    if p == 0.5:
        return 0.0
    magnitude = math.sqrt(chi2_quantile(abs(2.0 * p - 1.0), 1))
    return magnitude if p > 0.5 else -magnitude


def _pearson(values: FloatArray, edges: list[float], dof: int, alpha: float) -> Normality:
    """Pearson's X^2 of values counted between ``edges`` (classes of equal probability)."""
    n, k = values.shape[0], len(edges) + 1
    observed = np.bincount(np.searchsorted(edges, values, side="right"), minlength=k)
    expected = n / k
    statistic = float(np.sum((observed - expected) ** 2) / expected)
    return Normality(dof, k, n, statistic, max(0.0, 1.0 - chi2_cdf(statistic, k - 1)), alpha)


def marginal_normality(
    values: npt.ArrayLike, alpha: float = NORMALITY_ALPHA, bins: int | None = None
) -> Normality:
    """Pearson's chi-square test that one coordinate of the runs is normal.

    The values are standardised with their own mean and standard deviation and counted
    in classes of equal standard normal probability (so a skewed distribution shows).
    ``dof`` of the result is 1.

    Raises:
        ValueError: fewer than 10 runs.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.shape[0] < 10:
        raise ValueError(f"a normality test needs at least 10 runs, got {v.shape[0]}")
    sd = float(np.std(v, ddof=1))
    if sd == 0.0:
        return Normality(0, 0, v.shape[0], math.nan, math.nan, alpha)
    k = normal_bins(v.shape[0]) if bins is None else bins
    edges = [normal_quantile(j / k) for j in range(1, k)]
    return _pearson((v - v.mean()) / sd, edges, 1, alpha)


@dataclass(frozen=True)
class Envelope:
    """The paper's deterministic check (sec. III-A): changed paths against k sigma ellipses.

    For each parameter j and sign s the counts are re-integrated with p_j = p_hat_j +
    s k sigma_j (the others nominal); the nominal path's covariance with sigma_j alone
    gives, at each point, d2 = e^T C_xy^+ e of the changed path's offset e. On the
    envelope of the k sigma ellipses d2 = k^2: ``ratio`` = sqrt(d2) / k is 1 there.

    Attributes:
        k: the coverage factor.
        integration: the scheme of the re-integration and the propagations.
        index: (T,) step indices of the points.
        nominal: (T, 3) the nominal path.
        changed: (3, 2, T, 3) the changed paths [parameter][+k, -k].
        cov: {method: (3, T, 3, 3)} the nominal path's covariance with each parameter's
            uncertainty alone, for the exact and the paper method.
        ratio: {method: (3, 2, T)} sqrt(d2) / k, NaN where the covariance is negligible
            (below 1e-6 of its largest over the path, e.g. b on a straight start).
        off_axis: {method: (3, 2, T)} the share of |e| outside the range of C_xy (the
            exact method's covariance of one parameter is rank one: a segment).
    """

    k: float
    integration: Integration
    index: IndexArray
    nominal: FloatArray
    changed: FloatArray
    cov: dict[Method, FloatArray]
    ratio: dict[Method, FloatArray]
    off_axis: dict[Method, FloatArray]

    def summary(self, method: Method) -> FloatArray:
        """(3, 2, 3) min, median and max of ``ratio`` [parameter][sign] (NaN: no point)."""
        r = self.ratio[method]
        out = np.full((3, 2, 3), math.nan)
        for j in range(3):
            for s in range(2):
                v = r[j, s][np.isfinite(r[j, s])]
                if v.size:
                    out[j, s] = (v.min(), np.median(v), v.max())
        return out


#: The methods the envelope is checked for.
ENVELOPE_METHODS = (Method.EXACT, Method.PAPER)


def envelope_check(
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    params: RobotParams,
    *,
    k: float,
    integration: Integration,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    points: int = 200,
) -> Envelope:
    """The paper's deterministic check of the propagation (sec. III-A, Figs. 2-3).

    Args:
        n_right, n_left: (N,) counts per step.
        params: nominal parameters and their standard uncertainties.
        k: the coverage factor (the paper's Figs. use 2).
        integration: the scheme of the re-integration and of both propagations.
        pose0: X_0.
        points: about this many points along the path.

    Raises:
        ValueError: k not positive.
    """
    if not (math.isfinite(k) and k > 0.0):
        raise ValueError(f"k must be a positive number, got {k!r}")
    nr = np.asarray(n_right, dtype=np.float64).reshape(-1)
    nl = np.asarray(n_left, dtype=np.float64).reshape(-1)
    n = nr.shape[0]
    index = np.unique(np.round(np.linspace(0, n, max(2, points) + 1)).astype(np.intp))
    nominal = params.nominal
    sigma = params.sigma
    rows = []
    for j in range(3):
        for s in (1.0, -1.0):
            row = nominal.copy()
            row[j] += s * k * sigma[j]
            rows.append(row)
    n0 = params.counts_per_revolution
    paths = dead_reckon(nr, nl, np.array(rows), n0, integration=integration, pose0=pose0, at=index)
    changed = paths.reshape(3, 2, index.shape[0], 3)
    base = dead_reckon(nr, nl, nominal, n0, integration=integration, pose0=pose0, at=index)[0]
    covs: dict[Method, FloatArray] = {}
    ratios: dict[Method, FloatArray] = {}
    off: dict[Method, FloatArray] = {}
    for method in ENVELOPE_METHODS:
        c = np.empty((3, index.shape[0], 3, 3))
        for j in range(3):
            alone = np.zeros(3)
            alone[j] = sigma[j]
            one = params.with_uncertainty(
                sigma=alone, correlation=np.eye(3), model=ModelUncertainty()
            )
            c[j] = propagate(
                nr, nl, one, method=method, integration=integration, pose0=pose0, at=index
            ).cov
        covs[method] = c
        ratios[method], off[method] = _envelope_ratios(changed, base, c, k)
    return Envelope(k, integration, index, base, changed, covs, ratios, off)


def _envelope_ratios(
    changed: FloatArray, base: FloatArray, cov: FloatArray, k: float
) -> tuple[FloatArray, FloatArray]:
    """sqrt(d2) / k and the off-axis share of each changed path's offset (NaN: skipped)."""
    ratio = np.full(changed.shape[:3], math.nan)
    off = np.full(changed.shape[:3], math.nan)
    for j in range(3):
        c_xy = cov[j, :, :2, :2]
        scale = float(np.abs(c_xy).max()) if c_xy.size else 0.0
        for t in range(base.shape[0]):
            c = c_xy[t]
            if scale == 0.0 or np.abs(c).max() < 1e-6 * scale:
                continue
            pinv = np.linalg.pinv(c, rcond=1e-9, hermitian=True)
            for s in range(2):
                e = changed[j, s, t, :2] - base[t, :2]
                norm = float(np.hypot(*e))
                ratio[j, s, t] = math.sqrt(max(float(e @ pinv @ e), 0.0)) / k
                inside = c @ (pinv @ e)
                off[j, s, t] = float(np.hypot(*(e - inside))) / norm if norm > 0 else 0.0
    return ratio, off


#: The parameters by name, in the order of :class:`Envelope`'s first axis.
ENVELOPE_PARAMETERS = PARAMETER_KEYS
