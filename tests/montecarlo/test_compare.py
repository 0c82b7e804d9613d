"""The comparison measures, the normality tests and the envelope check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from odocov.montecarlo.compare import (
    _pearson,
    compare_covariance,
    envelope_check,
    mahalanobis_rank,
    marginal_normality,
    normal_quantile,
    normality_test,
)
from odocov.params import ModelUncertainty
from odocov.propagation import Integration, Method
from tests.propagation._paths import CURVE_90, counts_for
from tests.vehicles import SEED_VEHICLE

S = np.array([[4.0, 1.0, 0.5], [1.0, 2.0, 0.2], [0.5, 0.2, 1.0]]) * 1e-6
SE = np.full((3, 3), 1e-8)


def _rotation(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_identical_covariances_agree_exactly() -> None:
    c = compare_covariance(S, S, SE)
    assert (c.norm2_xy, c.norm2, c.frobenius_xy, c.frobenius, c.axis_angle_rad) == (0, 0, 0, 0, 0)
    np.testing.assert_allclose(c.eigenvalue_ratio, 1.0)
    np.testing.assert_allclose(c.sigma_ratio, 1.0)
    assert c.max_z == 0.0 and c.within_sampling_error


def test_a_doubled_covariance() -> None:
    c = compare_covariance(2.0 * S, S, SE)
    assert c.norm2_xy == pytest.approx(1.0) and c.norm2 == pytest.approx(1.0)
    assert c.frobenius_xy == pytest.approx(1.0) and c.frobenius == pytest.approx(1.0)
    np.testing.assert_allclose(c.eigenvalue_ratio, 2.0)
    np.testing.assert_allclose(c.sigma_ratio, math.sqrt(2.0))
    assert c.max_z == pytest.approx(4e-6 / 1e-8)
    assert not c.within_sampling_error


def test_the_seed_measure_is_the_difference_of_2_norms() -> None:
    # Seed eq. 7: the 2-norms of the diagonalised matrices, i.e. the largest eigenvalues.
    p = S.copy()
    p[0, 2] = p[2, 0] = 0.0
    p[1, 2] = p[2, 1] = 0.0
    c = compare_covariance(p, S, SE)
    expected = (np.linalg.eigvalsh(p)[-1] - np.linalg.eigvalsh(S)[-1]) / np.linalg.eigvalsh(S)[-1]
    assert c.norm2 == pytest.approx(expected, rel=1e-12)
    assert c.norm2_xy == 0.0


@pytest.mark.parametrize("angle", [0.1, -0.4, 1.2])
def test_the_angle_between_the_principal_axes(angle: float) -> None:
    r = _rotation(angle)
    c = compare_covariance(r @ S @ r.T, S, SE)
    assert c.axis_angle_rad == pytest.approx(angle, abs=1e-12)
    np.testing.assert_allclose(c.eigenvalue_ratio, 1.0, rtol=1e-12)


def test_the_sampling_error_limit_is_bonferroni_over_six_entries() -> None:
    c = compare_covariance(S, S, SE, alpha=0.01)
    two_sided = 2.0 * stats.norm.sf(c.z_limit)
    assert two_sided * 6 == pytest.approx(0.01, rel=1e-9)


def test_normal_quantile() -> None:
    for p in (1e-6, 0.01, 0.3, 0.5, 0.77, 0.999):
        assert normal_quantile(p) == pytest.approx(stats.norm.ppf(p), rel=1e-10, abs=1e-12)


def test_pearson_statistic_known_answer() -> None:
    # 400 values in 5 classes of equal probability, 80 expected in each: one moved from the
    # second class to the first gives X^2 = (81-80)^2/80 + (79-80)^2/80 = 0.025, 4 dof.
    edges = [float(stats.norm.ppf(j / 5)) for j in range(1, 5)]
    centres = [float(stats.norm.ppf((j + 0.5) / 5)) for j in range(5)]
    values = np.repeat(centres, [81, 79, 80, 80, 80])
    test = _pearson(values, edges, 1, 0.05)
    assert (test.bins, test.samples) == (5, 400)
    assert test.statistic == pytest.approx(0.025, rel=1e-12)
    assert test.p_value == pytest.approx(stats.chi2.sf(0.025, 4), rel=1e-9)


def test_normality_accepts_normal_runs_and_rejects_others() -> None:
    rng = np.random.default_rng(21)
    normal = rng.multivariate_normal(np.zeros(3), S, size=100_000)
    # each p-value is uniform here: above 0.001 but once in a thousand
    assert normality_test(normal).p_value > 0.001
    assert normality_test(normal[:, :2]).p_value > 0.001
    assert all(marginal_normality(normal[:, j]).p_value > 0.001 for j in range(3))
    # A uniform along a line (what a thermal effect alone gives) is clearly not normal.
    uniform = rng.uniform(-1.0, 1.0, (100_000, 1)) * [[1e-3, 2e-3, 5e-4]]
    line = normality_test(uniform)
    assert line.dof == 1 and line.p_value < 1e-10
    assert marginal_normality(uniform[:, 0]).p_value < 1e-10
    # A skewed marginal is found by the signed classes.
    assert not marginal_normality(rng.exponential(1.0, 100_000)).normal


def test_normality_p_values_are_uniform_under_normality() -> None:
    rng = np.random.default_rng(22)
    p = [normality_test(rng.standard_normal((2000, 2))).p_value for _ in range(300)]
    assert stats.kstest(p, "uniform").pvalue > 0.001


def test_directions_without_spread_are_left_out() -> None:
    rng = np.random.default_rng(23)
    z = rng.standard_normal((5000, 2))
    flat = np.column_stack((z[:, 0], z[:, 1], 2.0 * z[:, 0] - z[:, 1]))  # rank 2
    d2, rank = mahalanobis_rank(flat)
    assert rank == 2
    assert np.mean(d2) == pytest.approx(2.0 * 4999 / 5000, rel=1e-9)


@pytest.fixture
def curve() -> tuple[np.ndarray, np.ndarray]:
    return counts_for(SEED_VEHICLE, CURVE_90, 500)


def test_envelope_exact_method_is_tangent_for_every_parameter(
    curve: tuple[np.ndarray, np.ndarray],
) -> None:
    # Seed Figs. 2-3: the path with one parameter at +-2 sigma lies on the 2 sigma
    # ellipses of the nominal path (exact method: d2 = k^2 to 1 %).
    params = SEED_VEHICLE.with_uncertainty(model=ModelUncertainty())
    env = envelope_check(*curve, params, k=2.0, integration=Integration.ARC)
    summary = env.summary(Method.EXACT)
    assert np.all(np.isfinite(summary))
    np.testing.assert_allclose(summary, 1.0, atol=0.01)
    # Off the segment of the one parameter (rank one) only at second order: about half
    # the heading error the changed parameter makes, 0.02 rad here.
    assert np.nanmax(env.off_axis[Method.EXACT]) < 0.02


def test_envelope_paper_method_in_the_seed_scheme(curve: tuple[np.ndarray, np.ndarray]) -> None:
    # The paper's method (Euler) gets the wheelbase right but puts a radius' changed path
    # at d2 of about 2 k^2: it treats the radius' direct and heading effects as uncorrelated.
    params = SEED_VEHICLE.with_uncertainty(model=ModelUncertainty())
    env = envelope_check(*curve, params, k=2.0, integration=Integration.EULER)
    paper = env.summary(Method.PAPER)
    np.testing.assert_allclose(paper[2, :, 1], 1.0, atol=0.01)
    assert np.all((paper[:2, :, 1] > 1.3) & (paper[:2, :, 1] < 1.5))


def test_envelope_needs_a_positive_k(curve: tuple[np.ndarray, np.ndarray]) -> None:
    with pytest.raises(ValueError, match="positive"):
        envelope_check(*curve, SEED_VEHICLE, k=0.0, integration=Integration.ARC)
