"""The sigma method: its points, known answers, Monte Carlo, and the linearisation check."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from odocov.params import ModelUncertainty, RobotParams
from odocov.propagation import Integration, Method, kinematics, make_propagator, propagate
from odocov.propagation.kinematics import BlockReckoning, dead_reckon, endpoints
from odocov.propagation.sigma import (
    SIGMA_STEP,
    Comparison,
    SigmaPropagator,
    check_linearisation,
    check_linearisations,
    ellipse_coverage,
    ellipse_coverages,
    sigma_moments,
    sigma_points,
)
from odocov.stats import chi2_cdf, chi2_quantile
from tests.propagation._paths import CURVE_90, counts_for

FloatArray = npt.NDArray[np.float64]

#: The paper's 2 m square with a quarter spin at each corner (counter-clockwise).
SQUARE = [(2.0, 0.0), (0.0, math.pi / 2)] * 4


def test_sigma_points_of_a_diagonal_covariance() -> None:
    # +-h sigma_i along each parameter, then h (sigma_i e_i + sigma_j e_j), h = sqrt(3).
    sigma = np.array([2e-4, 3e-4, 5e-4])
    points = sigma_points(np.diag(sigma**2))
    h = SIGMA_STEP
    axes = h * np.diag(sigma)
    expected = np.concatenate(
        (axes, -axes, [axes[0] + axes[1], axes[0] + axes[2], axes[1] + axes[2]])
    )
    np.testing.assert_allclose(points, expected, rtol=1e-12, atol=1e-20)


def test_sigma_points_of_a_correlated_and_a_singular_covariance() -> None:
    # The axis points span C_p: sum over the +- pairs of eps eps^T / (2 h^2) = C_p.
    corr = np.array([[1.0, 0.8, -0.3], [0.8, 1.0, 0.1], [-0.3, 0.1, 1.0]])
    sigma = np.array([2e-4, 2e-4, 5e-4])
    for cov in (corr * np.outer(sigma, sigma), np.diag([4e-8, 0.0, 0.0])):
        points = sigma_points(cov)
        back = points[:6].T @ points[:6] / (2 * SIGMA_STEP**2)
        np.testing.assert_allclose(back, cov, rtol=1e-12, atol=1e-24)
    assert np.all(sigma_points(np.zeros((3, 3))) == 0.0)


def test_a_heading_linear_in_the_parameters_is_exact() -> None:
    # With the wheelbase known exactly the heading theta_0 + (RR aR_cum - RL aL_cum) / b is
    # linear in the radii: no mean shift, variance (sRR^2 aR^2 + sRL^2 aL^2) / b^2.
    params = RobotParams(4000, 0.09, 0.089, 0.75, 2e-4, 3e-4, 0.0)
    nr, nl = counts_for(params, CURVE_90, 300)
    result = propagate(nr, nl, params, method=Method.SIGMA, at=[0, 300, 900])
    assert result.mean_shift is not None
    turn_r, turn_l = 2 * math.pi * nr.sum() / 4000, 2 * math.pi * nl.sum() / 4000
    var = ((2e-4 * turn_r) ** 2 + (3e-4 * turn_l) ** 2) / 0.75**2
    assert result.cov[2, 2, 2] == pytest.approx(var, rel=1e-12)
    assert np.abs(result.mean_shift[:, 2]).max() < 1e-15
    np.testing.assert_array_equal(result.cov[0], 0.0)  # X_0 has no uncertainty here


def test_small_uncertainty_gives_first_order() -> None:
    # As C_p shrinks the second-order terms vanish faster than the first-order ones:
    # the sigma covariance tends to A C_p A^T, the mean shift to zero relative to sigma.
    nr, nl = counts_for(RobotParams(4000, 0.09, 0.09, 0.75), CURVE_90, 200)
    gaps = []
    for scale in (1e-4, 1e-5):
        p = RobotParams(4000, 0.09, 0.09, 0.75, 2 * scale, 2 * scale, 5 * scale)
        sigma = propagate(nr, nl, p, method=Method.SIGMA)
        assert sigma.first_order_cov is not None and sigma.mean_shift is not None
        first = sigma.first_order_cov[0]
        gaps.append(np.abs(sigma.cov[0] - first).max() / np.abs(first).max())
        assert np.abs(sigma.mean_shift[0, :2]).max() < 0.05 * math.sqrt(first[1, 1])
    assert gaps[0] / gaps[1] == pytest.approx(100.0, rel=0.2)  # O(sigma^2)


def _monte_carlo(
    params: RobotParams, nr: FloatArray, nl: FloatArray, samples: int, seed: int
) -> FloatArray:
    """End-pose deviations from the nominal dead reckoning for draws of the parameters."""
    rng = np.random.default_rng(seed)
    draws = rng.multivariate_normal(params.nominal, params.cov_params, size=samples)
    n0 = params.counts_per_revolution
    return np.asarray(endpoints(nr, nl, draws, n0) - endpoints(nr, nl, params.nominal, n0)[0])


def test_closed_square_against_monte_carlo() -> None:
    # On the closed square the first-order terms cancel across the ellipse's minor axis and
    # the second-order effect is all that is left there: a shift of about 0.9 mm and a
    # skewed spread. The sigma points' mean and variance along the minor axis match 10^5
    # parameter draws within their standard errors; first order says "no shift".
    params = RobotParams(4000, 0.0898, 0.0898, 0.7543, 2e-4, 2e-4, 5e-4)
    nr, nl = counts_for(params, SQUARE, 400)
    samples = 100_000
    d = _monte_carlo(params, nr, nl, samples, seed=3)[:, :2]
    moments = sigma_moments(nr, nl, params, integration=Integration.ARC)
    first = propagate(nr, nl, params).cov[0, :2, :2]
    minor = np.linalg.eigh(first)[1][:, 0]
    along = d @ minor
    shift = float(moments.shift[0, :2] @ minor)
    assert abs(shift) > 0.8e-3  # about 0.9 mm: many standard deviations of first order
    assert abs(shift) > 1.5 * math.sqrt(float(minor @ first @ minor))
    assert shift == pytest.approx(along.mean(), abs=5 * along.std() / math.sqrt(samples))
    var = float(minor @ moments.cov[0, :2, :2] @ minor)
    var_se = math.sqrt((np.mean((along - along.mean()) ** 4) - along.var() ** 2) / samples)
    assert var == pytest.approx(along.var(), abs=5 * var_se)
    # ...and along the major axis first order and sigma points both hold.
    major = np.linalg.eigh(first)[1][:, 1]
    assert float(major @ moments.cov[0, :2, :2] @ major) == pytest.approx(
        float(major @ first @ major), rel=0.01
    )


def test_loadings_carry_the_covariance_between_steps() -> None:
    # C_eps = U U^T at every step, and the parameter parts at two steps covary by
    # U_k U_l^T: on the closed square, where the second-order part is what is left across
    # the minor axes, 2 x 10^4 parameter draws agree within their standard error, and
    # first order (A_k C_p A_l^T) does not.
    params = RobotParams(4000, 0.0898, 0.0898, 0.7543, 2e-4, 2e-4, 5e-4)
    nr, nl = counts_for(params, SQUARE, 400)
    n = nr.shape[0]
    at = [3 * n // 4, n]
    moments = sigma_moments(nr, nl, params, integration=Integration.ARC, at=at)
    u = moments.loadings
    assert u.shape == (2, 3, 9)
    scale = np.abs(moments.cov).max()
    np.testing.assert_allclose(u @ np.swapaxes(u, 1, 2), moments.cov, rtol=0, atol=1e-12 * scale)
    prop = propagate(nr, nl, params, method=Method.SIGMA, at=at)
    assert prop.loadings is not None and prop.sensitivity is not None
    np.testing.assert_array_equal(prop.loadings, u)
    assert propagate(nr, nl, params, method=Method.EXACT).loadings is None
    rng = np.random.default_rng(4)
    samples = 20_000
    draws = rng.multivariate_normal(params.nominal, params.cov_params, size=samples)
    d = dead_reckon(nr, nl, draws, 4000, at=at, relative_to=params.nominal)  # (M, 2, 3)
    first = prop.first_order_cov
    assert first is not None
    minor = [np.linalg.eigh(first[k, :2, :2])[1][:, 0] for k in range(2)]
    x, y = d[:, 0, :2] @ minor[0], d[:, 1, :2] @ minor[1]
    product = (x - x.mean()) * (y - y.mean())
    se = float(product.std()) / math.sqrt(samples)
    sampled = float(product.mean())
    predicted = float(minor[0] @ (u[0] @ u[1].T)[:2, :2] @ minor[1])
    a = prop.sensitivity
    linear = float(minor[0] @ (a[0] @ params.cov_params @ a[1].T)[:2, :2] @ minor[1])
    assert predicted == pytest.approx(sampled, abs=4 * se)
    assert abs(linear - sampled) > 10 * se


def _differences_long_double(
    nr: FloatArray,
    nl: FloatArray,
    rows: FloatArray,
    heading0: float,
    scheme: Integration,
    at: npt.NDArray[np.intp],
) -> npt.NDArray[np.longdouble]:
    """The x-y differences of rows 1.. from row 0 at the steps ``at``, each row dead-reckoned
    on its own in long double (64-bit mantissa on x86-64) with the module's formulas
    (4000 counts a revolution)."""
    ld = np.longdouble
    scale = 2 * np.pi * ld(1) / ld(4000)
    cum_r = np.concatenate(([ld(0)], np.cumsum(nr.astype(ld))))
    cum_l = np.concatenate(([ld(0)], np.cumsum(nl.astype(ld))))
    rr, rl, b = (rows[:, j : j + 1].astype(ld) for j in range(3))
    s_r, s_l = rr * scale * nr.astype(ld), rl * scale * nl.astype(ld)
    ds, dtheta = (s_r + s_l) / 2, (s_r - s_l) / b
    direction = ld(heading0) + (rr * scale * cum_r[:-1] - rl * scale * cum_l[:-1]) / b
    length = ds
    if scheme is not Integration.EULER:
        direction = direction + dtheta / 2
    if scheme is Integration.ARC:
        u = dtheta / 2
        length = ds * np.where(u == 0, ld(1), np.sin(u) / np.where(u == 0, ld(1), u))
    moves = [length * np.cos(direction), length * np.sin(direction)]
    start = np.zeros((rows.shape[0], 1), ld)
    upto = [np.concatenate((start, np.cumsum(m, axis=1)), axis=1) for m in moves]
    return np.stack([(c[1:] - c[0])[:, at] for c in upto], axis=-1)


@pytest.mark.parametrize("spread", [1.0, 3.0, 300.0])
@pytest.mark.parametrize("scheme", list(Integration))
def test_sigma_reckonings_keep_their_digits(scheme: Integration, spread: float) -> None:
    # The sigma points' differences from the nominal reckoning, taken with one sine and
    # cosine per step (the nominal's) and Taylor series of the rest within a block,
    # against each point reckoned on its own in long double: within 1e-13 of the
    # largest difference, over 197 000 steps (31 blocks; the heading turns through 363
    # rad in all), with kept poses repeated, at a block's start and at the end (the last,
    # short block is reckoned row by row). With deviations 3 times the paper's the
    # series need up to eight terms (e^2 up to 0.2 in a block); with 300 times they do
    # not reach in any block, and the closed forms take over.
    if np.finfo(np.longdouble).eps > 1e-18:
        pytest.skip("long double is not extended precision here")  # (not x86-64)
    params = RobotParams(4000, 0.0898, 0.0897, 0.7543, 2e-4, 2e-4, 5e-4)
    rng = np.random.default_rng(7)
    n = 197_000  # 30 blocks of 6553 steps and one of 410
    k = np.arange(n)
    nr = np.floor(20 * (1 + 0.6 * np.sin(k / 9000.0)) + rng.random(n))
    nl = np.floor(20 * (1 + 0.6 * np.cos(k / 5000.0)) + rng.random(n))
    rows = np.vstack((params.nominal, params.nominal + spread * sigma_points(params.cov_params)))
    at = np.array([0, 1, 6553, 6553, 50_000, 131_073, n - 1, n])
    assert (n % 6553) < kinematics.ANCHORED_FROM_STEPS  # the last block: row by row
    reckoning = BlockReckoning(rows, 4000, scheme, 0.4, relative=True)
    reckoning.add(nr, nl, at[:-1])
    index, got = reckoning.finish(at[-1:])
    np.testing.assert_array_equal(index, at)
    want = _differences_long_double(nr, nl, rows, 0.4, scheme, at)
    error = np.abs(got[:, :, :2] - want.astype(np.float64)).max()
    assert error <= 1e-13 * np.abs(want).max().astype(np.float64)
    # (the differences are metres: the parameters' share of the pose, not rounding)
    assert np.abs(want).max() > 1e-3


def test_streaming_sigma_equals_batch() -> None:
    params = RobotParams(
        4000, 0.0898, 0.0897, 0.7543, 2e-4, 2e-4, 5e-4,
        correlation=np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 1.0]]),
        model=ModelUncertainty(xy=1e-6, heading=1e-6),
    )  # fmt: skip
    nr, nl = counts_for(params, SQUARE, 50)
    for scheme in Integration:
        batch = propagate(nr, nl, params, method=Method.SIGMA, integration=scheme)
        stream = make_propagator(params, Method.SIGMA, integration=scheme)
        assert isinstance(stream, SigmaPropagator)
        for n_r, n_l in zip(nr, nl, strict=True):
            stream.step(n_r, n_l)
        scale = np.abs(batch.cov[0]).max()
        np.testing.assert_allclose(stream.cov, batch.cov[0], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(stream.mean, batch.mean[0], rtol=0, atol=1e-12)
        assert batch.first_order_cov is not None
        np.testing.assert_allclose(
            stream.first_order_cov, batch.first_order_cov[0], rtol=0, atol=1e-12 * scale
        )


# --- the coverage of an ellipse, and the linearisation check -------------------------------


def test_ellipse_coverage_known_answers() -> None:
    q = chi2_quantile(0.95, 2)
    e = np.array([[4e-6, 1e-6], [1e-6, 1e-6]])
    # The ellipse's own distribution: p.
    assert ellipse_coverage(e, [0.0, 0.0], e, q) == pytest.approx(0.95, abs=1e-9)
    # The same distribution scaled by c: P(chi2_2 <= q / c) = 1 - exp(-q / 2c).
    for c in (0.5, 2.0):
        expected = 1.0 - math.exp(-q / (2 * c))
        assert ellipse_coverage(e, [0.0, 0.0], c * e, q) == pytest.approx(expected, abs=1e-9)
    # Shifted by m: a non-central chi-square, a Poisson mixture of central ones.
    m = np.array([1.5e-3, 0.2e-3])
    lam = float(m @ np.linalg.solve(e, m))
    mix = sum(
        math.exp(-lam / 2) * (lam / 2) ** j / math.factorial(j) * chi2_cdf(q, 2 + 2 * j)
        for j in range(60)
    )
    assert ellipse_coverage(e, m, e, q) == pytest.approx(mix, abs=1e-7)
    assert math.isnan(ellipse_coverage(np.zeros((2, 2)), m, e, q))


def test_ellipsoid_coverage_known_answers() -> None:
    q = chi2_quantile(0.95, 3)
    e = np.array([[4.0, 1.0, 0.5], [1.0, 2.0, 0.3], [0.5, 0.3, 1.0]])
    assert ellipse_coverage(e, np.zeros(3), e, q) == pytest.approx(0.95, abs=1e-10)
    for c in (0.5, 2.0):
        expected = chi2_cdf(q / c, 3)
        assert ellipse_coverage(e, np.zeros(3), c * e, q) == pytest.approx(expected, abs=1e-10)
    m = np.array([1.0, -0.5, 0.7])
    lam = float(m @ np.linalg.solve(e, m))
    mix = sum(
        math.exp(-lam / 2) * (lam / 2) ** j / math.factorial(j) * chi2_cdf(q, 3 + 2 * j)
        for j in range(80)
    )
    assert ellipse_coverage(e, m, e, q) == pytest.approx(mix, abs=1e-10)


def test_ellipse_coverage_against_monte_carlo() -> None:
    # A narrow distribution, tilted against the ellipse and shifted across it.
    rng = np.random.default_rng(1)
    e = np.array([[2.0, 0.3], [0.3, 0.5]])
    cov = np.array([[0.3, -0.2], [-0.2, 0.4]])
    m = np.array([0.6, -0.9])
    z = rng.multivariate_normal(m, cov, size=400_000)
    d2 = np.einsum("ni,ij,nj->n", z, np.linalg.inv(e), z)
    q = chi2_quantile(0.9, 2)
    share = float(np.mean(d2 <= q))
    se = math.sqrt(share * (1 - share) / z.shape[0])
    assert ellipse_coverage(e, m, cov, q) == pytest.approx(share, abs=5 * se)
    # ...and in space.
    e3 = np.array([[4.0, 1.0, 0.5], [1.0, 2.0, 0.3], [0.5, 0.3, 1.0]])
    cov3 = np.array([[1.0, 0.2, 0.1], [0.2, 0.3, 0.0], [0.1, 0.0, 0.05]])
    m3 = np.array([1.0, -0.5, 0.7])
    z3 = rng.multivariate_normal(m3, cov3, size=400_000)
    q3 = chi2_quantile(0.95, 3)
    share = float(np.mean(np.einsum("ni,ij,nj->n", z3, np.linalg.inv(e3), z3) <= q3))
    se = math.sqrt(share * (1 - share) / z3.shape[0])
    assert ellipse_coverage(e3, m3, cov3, q3) == pytest.approx(share, abs=5 * se + 1e-6)


@pytest.mark.parametrize("width", [0.2, 0.05, 0.01, 0.004])
def test_ellipsoid_coverage_of_narrow_distributions(width: float) -> None:
    """A distribution in space much narrower than the ellipsoid (its widest axis, or its
    two narrower ones beside a wide one, a given share of the radius), tilted, its
    centre inside, on the surface and outside: the share of 400 000 samples, within 5
    standard errors (the fixed polar nodes gave 3.44 at a hundredth of the radius)."""
    rng = np.random.default_rng(int(width * 1e4))
    q = chi2_quantile(0.95, 3)
    r = math.sqrt(q)
    e = np.diag([1.0, 2.0, 0.5])  # whitened inside: the ball of radius r
    root = np.linalg.cholesky(e)
    for place, ridge in ((0.5, False), (1.0, False), (1.0, True), (1.02, False), (0.3, True)):
        a = rng.normal(size=(3, 3))
        c = a @ a.T
        c *= (width * r) ** 2 / np.max(np.linalg.eigvalsh(c))  # in the ball's units
        if ridge:  # one axis as wide as the ball, two narrow
            axis = np.linalg.qr(a)[0][:, 0]
            c += 0.8 * r * r * np.outer(axis, axis)
        direction = rng.normal(size=3)
        m = direction / np.linalg.norm(direction) * place * r
        mean, cov = root @ m, root @ c @ root.T  # back to the ellipsoid's coordinates
        z = rng.multivariate_normal(mean, cov, size=400_000)
        share = float(np.mean(np.einsum("ni,ij,nj->n", z, np.linalg.inv(e), z) <= q))
        se = math.sqrt(max(share * (1.0 - share), 1e-6) / z.shape[0])
        got = ellipse_coverage(e, mean, cov, q)
        assert 0.0 <= got <= 1.0 + 1e-12
        own = 5e-3 if width < 0.01 else 0.0  # the quadrature's own error (its docstring)
        assert got == pytest.approx(share, abs=5 * se + own)


def test_check_linearisation_flags() -> None:
    cov = np.diag([4e-4, 1e-6, 1e-4])
    same = check_linearisation(Comparison(cov, cov, np.zeros(3)))
    assert same.first_order_coverage == pytest.approx(0.95, abs=1e-9)
    assert same.first_order_coverage_pose == pytest.approx(0.95, abs=1e-9)
    np.testing.assert_allclose(same.semi_axis_ratio, [1.0, 1.0], rtol=1e-12)
    assert not same.disagree and not same.heading_too_uncertain
    # The square's case: a shift of 0.9 mm across a minor axis of sigma 1 mm.
    shifted = check_linearisation(Comparison(cov, cov, np.array([0.0, 0.9e-3, 0.0])))
    assert shifted.disagree and 0.8 < shifted.first_order_coverage < 0.9
    # ...which the covariance of a reference fix can hide.
    fix = np.diag([1e-5, 1e-5, 1e-8])
    covered = check_linearisation(Comparison(cov, cov, np.array([0.0, 0.9e-3, 0.0])), extra_cov=fix)
    assert not covered.disagree
    # A first-order ellipse a third too small in one direction.
    small = check_linearisation(Comparison(np.diag([4e-4, 0.5e-6, 1e-4]), cov, np.zeros(3)))
    assert small.disagree
    np.testing.assert_allclose(small.semi_axis_ratio, [math.sqrt(0.5), 1.0], rtol=1e-12)
    # A full-pose ellipsoid too small along the heading only (variance 0.6 of the sigma
    # points'): the x-y ellipse is fine, the ellipsoid holds
    # P(z1^2 + z2^2 + k z3^2 <= q) = E[1 - exp(-(q - k z3^2) / 2)] over k z3^2 <= q, k = 1/0.6.
    thin = check_linearisation(Comparison(np.diag([4e-4, 1e-6, 0.6e-4]), cov, np.zeros(3)))
    assert thin.first_order_coverage == pytest.approx(0.95, abs=1e-9)
    q, k = chi2_quantile(0.95, 3), 1 / 0.6
    z = np.linspace(-math.sqrt(q / k), math.sqrt(q / k), 200_001)
    f = np.exp(-0.5 * z * z) / math.sqrt(2 * math.pi) * (1 - np.exp(-0.5 * (q - k * z * z)))
    expected = float(np.sum((f[1:] + f[:-1]) / 2 * np.diff(z)))
    assert thin.first_order_coverage_pose == pytest.approx(expected, abs=1e-8)
    assert thin.disagree
    # A heading sigma of 46 degrees (a cheap robot's): no ellipse summarises that pose.
    wide = check_linearisation(Comparison(cov, np.diag([4e-4, 1e-6, math.radians(46) ** 2]),
                                          np.zeros(3)))  # fmt: skip
    assert wide.heading_too_uncertain
    assert wide.heading_sigma_rad == pytest.approx(math.radians(46), rel=1e-12)


def test_coverages_of_a_stack_are_those_alone() -> None:
    """ellipse_coverages and check_linearisations give each pose what it gets alone, bit
    for bit, with poses that have no answer (a singular or non-finite ellipse, no spread,
    a shift far outside) among them."""
    rng = np.random.default_rng(2)
    for dim, q in ((2, chi2_quantile(0.95, 2)), (3, chi2_quantile(0.95, 3))):
        es, ms, cs = [], [], []
        for i in range(60):
            a = rng.normal(size=(dim, dim))
            e = a @ a.T + 0.05 * np.eye(dim)
            b = rng.normal(size=(dim, dim)) * float(rng.choice([0.01, 0.3, 1.0, 3.0]))
            c = b @ b.T
            m = rng.normal(size=dim) * float(rng.choice([0.0, 0.3, 2.0, 40.0]))
            if i % 7 == 1:
                e = np.zeros((dim, dim))  # not positive definite: NaN
            if i % 11 == 2:
                c = np.zeros((dim, dim))  # no spread: inside or not
            if i % 13 == 3:
                m[0] = math.nan
            es.append(e)
            ms.append(m)
            cs.append(c)
        stacked = ellipse_coverages(np.array(es), np.array(ms), np.array(cs), q)
        alone = [ellipse_coverage(e, m, c, q) for e, m, c in zip(es, ms, cs, strict=True)]
        assert np.array(alone).tobytes() == stacked.tobytes()
        assert np.isnan(stacked).sum() == sum(1 for i in range(60) if i % 7 == 1 or i % 13 == 3)
        assert set(stacked[[i for i in range(60) if i % 11 == 2 and i % 7 != 1]]) <= {0.0, 1.0}
    pairs, extras = [], []
    for i in range(30):
        a, b = rng.normal(size=(3, 3)) * 1e-2, rng.normal(size=(3, 3)) * 1e-2
        first, second = a @ a.T, b @ b.T
        if i % 9 == 4:
            second[:2, :2] = 0.0  # no sigma-point spread in x-y: no axis ratio
        extra = np.diag(rng.uniform(0.0, 1e-4, 3))
        if i % 9 == 4:
            extra[:2, :2] = 0.0
        pairs.append(Comparison(first, second, rng.normal(size=3) * 1e-2))
        extras.append(extra)
    together = check_linearisations(pairs, np.array(extras), confidence=0.9)
    for pair, extra, got in zip(pairs, extras, together, strict=True):
        want = check_linearisation(pair, extra_cov=extra, confidence=0.9)
        for name in ("first_order_coverage", "first_order_coverage_pose", "heading_sigma_rad"):
            assert np.array(getattr(got, name)).tobytes() == np.array(getattr(want, name)).tobytes()
        assert got.semi_axis_ratio.tobytes() == want.semi_axis_ratio.tobytes()
        assert got.mean_shift.tobytes() == want.mean_shift.tobytes()
    assert np.isnan(together[4].semi_axis_ratio).all()
