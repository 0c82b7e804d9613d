"""The properties the paper states (sec. III-IV) and the weaknesses of its method."""

from __future__ import annotations

import math

import numpy as np
import pytest

from odocov.params import ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import Integration, Method, default_integration, propagate
from odocov.propagation.kinematics import endpoints, integrate
from tests.propagation._paths import ARC_90, CURVE_90, counts_for


@pytest.mark.parametrize("method", list(Method))
@pytest.mark.parametrize("cov0_scale", [0.0, 1e-6])
def test_forward_and_back_returns_to_start(
    seed_params: RobotParams, method: Method, cov0_scale: float
) -> None:
    # Seed sec. IV: with C_xi = 0 a straight forward-backward run brings C back to C_0.
    # With a step along the mid-step heading (midpoint, arc) the first-order and sigma
    # methods do so exactly: the way back retraces the way out. Seed eq. 1 (Euler), and
    # the paper's recursion in any scheme, keep a residue in the y terms: the y error keeps
    # O(1/steps) of its peak, its variance O(1/steps^2), vanishing as the step shrinks
    # (Monte Carlo on the same counts shows the same residue). x, theta and x-theta
    # return exactly to first order.
    cov0 = cov0_scale * np.diag([1.0, 2.0, 0.5])
    for scheme in Integration:
        residue = {}
        for steps in (1000, 4000):
            nr, nl = counts_for(seed_params, [(8.0, 0.0), (-8.0, 0.0)], steps)
            track = propagate(
                nr, nl, seed_params, method=method, integration=scheme, cov0=cov0,
                at=np.arange(2 * steps + 1),
            )  # fmt: skip
            peak = np.abs(track.cov - cov0).max()
            assert peak > 1e-5  # it did grow on the way out
            end = track.cov[-1] - cov0
            if method is not Method.SIGMA:
                np.testing.assert_allclose(end[[0, 0, 2], [0, 2, 2]], 0.0, atol=1e-12 * peak)
            residue[steps] = np.abs(end).max() / peak
            np.testing.assert_allclose(track.pose[-1], [0.0, 0.0, 0.0], atol=1e-12)
        if method is Method.PAPER or scheme is Integration.EULER:
            assert residue[1000] < 10.0 / 1000**2
            assert residue[1000] / residue[4000] == pytest.approx(16.0, rel=0.05)
        else:
            assert residue[1000] < 1e-12 and residue[4000] < 1e-12


def test_forward_and_back_with_model_noise_grows_again(seed_params: RobotParams) -> None:
    # Seed Fig. 10: with C_xi the ellipse shrinks on the way back, then grows again.
    model = ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6)
    p = seed_params.with_uncertainty(model=model)
    nr, nl = counts_for(p, [(8.0, 0.0), (-8.0, 0.0)], 1000)
    trace = np.trace(propagate(nr, nl, p, at=np.arange(2001)).cov, axis1=1, axis2=2)
    turn = int(np.argmin(trace[1000:])) + 1000
    assert 1000 < turn < 2000
    assert trace[-1] > trace[turn] > 0.0


def _envelope_d2(params: RobotParams, which: int, k: float, method: Method) -> np.ndarray:
    """d^2 of the path re-integrated with parameter ``which`` at +k sigma, measured
    against the x-y covariance of the nominal path with that parameter's uncertainty alone."""
    nr, nl = counts_for(params, CURVE_90, 500)
    sigma = np.zeros(3)
    sigma[which] = params.sigma[which]
    alone = params.with_uncertainty(sigma=sigma)
    n = nr.shape[0]
    track = propagate(nr, nl, alone, method=method, at=np.arange(n + 1))
    changed_nominal = params.nominal.copy()
    changed_nominal[which] += k * params.sigma[which]
    n0, scheme = params.counts_per_revolution, default_integration(method)
    changed = integrate(nr, nl, changed_nominal, n0, integration=scheme)
    d2 = []
    scale = np.abs(track.cov[:, :2, :2]).max()
    for j in range(25, n + 1, 25):
        c = track.cov[j, :2, :2]
        if np.abs(c).max() < 1e-6 * scale:  # b has no effect on the first straight
            continue
        e = changed[j, :2] - track.pose[j, :2]
        d2.append(e @ np.linalg.pinv(c, rcond=1e-9, hermitian=True) @ e)
    return np.array(d2)


@pytest.mark.parametrize("which", [0, 1, 2], ids=["RR", "RL", "b"])
@pytest.mark.parametrize("k", [2.0, -2.0])
def test_changed_path_is_the_envelope_of_the_ellipses_exact(
    seed_params: RobotParams, which: int, k: float
) -> None:
    # Seed Figs. 2-3: the path with one parameter at +-k sigma lies on the k-sigma
    # ellipses of the nominal path; for the exact method d^2 = k^2 to 1 %, all along.
    d2 = _envelope_d2(seed_params, which, k, Method.EXACT)
    assert d2.size > 30
    np.testing.assert_allclose(d2, k * k, rtol=0.01)


@pytest.mark.parametrize("k", [2.0, -2.0])
def test_envelope_paper_method(seed_params: RobotParams, k: float) -> None:
    # The paper method gets the wheelbase right...
    np.testing.assert_allclose(_envelope_d2(seed_params, 2, k, Method.PAPER), k * k, rtol=0.01)
    # ...but splits a radius' effect into a direct and a heading column it treats as
    # uncorrelated, so the changed path lies at d^2 of about 2 k^2.
    for radius in (0, 1):
        d2 = _envelope_d2(seed_params, radius, k, Method.PAPER)
        assert np.all(d2 > 1.5 * k * k)
        assert np.all(d2 < 2.5 * k * k)


def _rel_2norm(a: np.ndarray, b: np.ndarray) -> float:
    return float(abs(np.linalg.norm(a, 2) - np.linalg.norm(b, 2)) / np.linalg.norm(b, 2))


@pytest.mark.parametrize(
    ("path", "xy_expected", "full_expected"),
    [(CURVE_90, 0.03, 0.14), (ARC_90, 0.09, 0.30)],
    ids=["straight-arc-straight", "bare-arc"],
)
def test_paper_against_exact_on_the_seed_paths(
    seed_params: RobotParams, path: list[tuple[float, float]], xy_expected: float,
    full_expected: float,
) -> None:  # fmt: skip
    # Paper vs exact: about 3 % (x-y) and 14 % (3x3) for 2 m + 90 deg arc of 1 m + 2 m;
    # about 9 % and 30 % for the bare arc.
    nr, nl = counts_for(seed_params, path, 1000)
    exact = propagate(nr, nl, seed_params, method=Method.EXACT).cov[0]
    paper = propagate(nr, nl, seed_params, method=Method.PAPER).cov[0]
    assert _rel_2norm(paper[:2, :2], exact[:2, :2]) == pytest.approx(xy_expected, abs=0.01)
    assert _rel_2norm(paper, exact) == pytest.approx(full_expected, abs=0.01)


def _mc_covariance(
    params: RobotParams, nr: np.ndarray, nl: np.ndarray, samples: int, seed: int
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    draws = rng.multivariate_normal(params.nominal, params.cov_params, size=samples)
    ends = endpoints(nr, nl, draws, params.counts_per_revolution)
    return np.asarray(np.cov(ends.T))


def test_seed_eq7_finding_and_exact_agreement_with_monte_carlo(seed_params: RobotParams) -> None:
    # Seed eq. 7 on the 90 degree curve: the paper method's x-y block agrees with Monte
    # Carlo, its x-theta and y-theta terms are underestimated; the exact method agrees
    # on all nine entries within sampling error.
    samples = 100_000
    nr, nl = counts_for(seed_params, CURVE_90, 200)
    mc = _mc_covariance(seed_params, nr, nl, samples, seed=7)
    exact = propagate(nr, nl, seed_params, method=Method.EXACT).cov[0]
    paper = propagate(nr, nl, seed_params, method=Method.PAPER).cov[0]

    assert _rel_2norm(paper[:2, :2], mc[:2, :2]) < 0.05
    for i in (0, 1):
        assert abs(paper[i, 2] - mc[i, 2]) > 0.5 * abs(mc[i, 2])
    assert _rel_2norm(paper, mc) > 0.10

    # Standard error of a sample covariance entry of a normal vector:
    # var(S_ij) = (C_ii C_jj + C_ij^2) / (M - 1). Five standard errors, nine entries.
    se = np.sqrt((np.outer(np.diag(exact), np.diag(exact)) + exact**2) / (samples - 1))
    assert np.all(np.abs(mc - exact) < 5.0 * se)


@pytest.mark.parametrize(
    "r",
    [
        [[1.0, 0.9, 0.3], [0.9, 1.0, 0.3], [0.3, 0.3, 1.0]],
        [[1.0, -0.9, 0.0], [-0.9, 1.0, 0.2], [0.0, 0.2, 1.0]],
    ],
    ids=["radii-together", "radii-opposed"],
)
def test_exact_with_correlated_parameters_matches_monte_carlo(
    seed_params: RobotParams, r: list[list[float]]
) -> None:
    # Load and temperature correlate the radii (the paper's sec. III); exact takes C_p whole.
    p = seed_params.with_uncertainty(correlation=r)
    nr, nl = counts_for(p, [(2.0, 0.0), (math.pi, -math.pi), (1.0, 0.0)], 200)
    samples = 50_000
    mc = _mc_covariance(p, nr, nl, samples, seed=11)
    exact = propagate(nr, nl, p).cov[0]
    se = np.sqrt((np.outer(np.diag(exact), np.diag(exact)) + exact**2) / (samples - 1))
    assert np.all(np.abs(mc - exact) < 5.0 * se)
