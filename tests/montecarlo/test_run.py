"""The paper's findings (sec. III-B, eq. 7, Figs. 4-10) as tests of ``montecarlo``."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import pytest

from odocov.log import EncoderSamples, Log
from odocov.montecarlo import montecarlo
from odocov.params import (
    Effect,
    EffectName,
    ModelForm,
    ModelUncertainty,
    with_effects,
)
from odocov.propagation import Integration, Method, propagate
from odocov.simulate import random_path, simulate_run
from tests.propagation._paths import ARC_90, CURVE_90, counts_for
from tests.vehicles import SEED_VEHICLE

FloatArray = npt.NDArray[np.float64]

#: The paper's vehicle without model uncertainty (its Monte Carlo leaves that out).
SEED = SEED_VEHICLE.with_uncertainty(model=ModelUncertainty())
SAMPLES = 20_000


def counts_log(n_right: FloatArray, n_left: FloatArray, rate_hz: float = 50.0) -> Log:
    """A log of these steps' counts, starting at zero without fixes."""
    t = np.arange(n_right.shape[0] + 1) / rate_hz
    left = np.concatenate(([0.0], np.cumsum(n_left)))
    right = np.concatenate(([0.0], np.cumsum(n_right)))
    return Log("counts", EncoderSamples(t, left, right))


@pytest.mark.parametrize("scheme", [Integration.EULER, Integration.ARC])
def test_seed_eq7_on_the_90_degree_curve(scheme: Integration) -> None:
    # Seed sec. III-B: on the 90 degree curve the paper method's x-y block agrees with
    # Monte Carlo within a few per cent while its x-theta and y-theta terms are far off
    # (eq. 7: 1 % against 27 % on the 2-norm); the exact method agrees on every entry
    # within sampling error (standard errors from M and the runs' own fourth moments).
    log = counts_log(*counts_for(SEED, CURVE_90, 300))
    run = montecarlo(log, SEED, rng=np.random.default_rng(71), samples=SAMPLES, integration=scheme)
    end = run.endpoint
    paper, exact = end.comparison[Method.PAPER], end.comparison[Method.EXACT]
    assert abs(paper.norm2_xy) < 0.05
    assert abs(paper.norm2) > 0.10
    p = end.propagated[Method.PAPER][1]
    for i in (0, 1):
        assert abs(p[i, 2] - end.cov[i, 2]) > 0.5 * abs(end.cov[i, 2])
    assert exact.within_sampling_error
    assert abs(exact.norm2_xy) < 5 * math.sqrt(2.0 / SAMPLES)  # a relative error of S
    assert run.integration is scheme and run.samples == SAMPLES
    # the runs are normal in x-y (the paper's chi-square test)
    assert end.normality_xy.p_value > 0.001


def test_the_bare_arc_puts_the_paper_method_further_off() -> None:
    # DESIGN's numbers against the exact method: about 9 % (x-y) and 30 % (3x3).
    log = counts_log(*counts_for(SEED, ARC_90, 300))
    run = montecarlo(log, SEED, rng=np.random.default_rng(72), samples=SAMPLES)
    paper = run.endpoint.comparison[Method.PAPER]
    assert paper.norm2_xy == pytest.approx(0.09, abs=0.03)
    assert paper.norm2 == pytest.approx(-0.30, abs=0.05)
    assert run.endpoint.comparison[Method.EXACT].within_sampling_error


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_exact_agrees_with_monte_carlo_on_random_paths(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sim = simulate_run(random_path(rng, 6), SEED, rng, model_noise=False, rate_hz=20.0)
    run = montecarlo(sim.log, SEED, rng=np.random.default_rng(seed), samples=SAMPLES)
    for point in run.points:
        assert point.comparison[Method.EXACT].within_sampling_error
        assert point.comparison[Method.SIGMA].within_sampling_error


def test_forward_and_back_without_model_noise_returns_to_the_start() -> None:
    # Seed sec. IV: with C_xi = 0 every run comes back to where it started (the counts of
    # the way back undo those of the way out): no spread at the end, the largest at the
    # turning point.
    n_right, n_left = counts_for(SEED, [(4.0, 0.0), (-4.0, 0.0)], 400)
    log = counts_log(n_right, n_left)
    run = montecarlo(log, SEED, rng=np.random.default_rng(73), samples=5000, at_times=[8.0])
    end, turn = run.points
    assert end.no_spread and not turn.no_spread
    assert turn.spread_m > 1e-3
    np.testing.assert_allclose(end.propagated[Method.EXACT][1][:2, :2], 0.0, atol=1e-20)


def test_with_model_noise_the_runs_match_the_full_exact_covariance() -> None:
    params = SEED.with_uncertainty(
        model=ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6)
    )
    n_right, n_left = counts_for(params, [(4.0, 0.0), (-4.0, 0.0)], 200)
    run = montecarlo(
        counts_log(n_right, n_left),
        params,
        rng=np.random.default_rng(74),
        samples=SAMPLES,
        model_noise=True,
    )
    end = run.endpoint
    assert not end.no_spread  # the model noise does not come back
    assert end.comparison[Method.EXACT].within_sampling_error


@pytest.mark.parametrize(
    "effects",
    [
        [EffectName.THERMAL],
        [EffectName.LOAD],
        [EffectName.NORMAL, EffectName.THERMAL, EffectName.LOAD],
    ],
    ids=["thermal", "load", "all"],
)
def test_thermal_and_load_clouds_match_the_analytic_correlated_covariance(
    effects: list[EffectName],
) -> None:
    # Seed Figs. 8-9: the correlated effects. The exact method with their covariance as C_p
    # agrees with the runs; the paper method, which only has standard uncertainties, not.
    params = dataclasses.replace(
        SEED,
        thermal=Effect(10.0, np.array([2e-4, 2e-4, 8e-4])),
        load=Effect(10.0, np.array([-4e-4, -2e-4, 0.0])),
    )
    log = counts_log(*counts_for(params, CURVE_90, 300))
    run = montecarlo(log, params, rng=np.random.default_rng(75), samples=SAMPLES, effects=effects)
    end = run.endpoint
    assert end.comparison[Method.EXACT].within_sampling_error
    assert not end.comparison[Method.PAPER].within_sampling_error
    assert run.declared is not None  # the declared C_p's ellipse, for the figure
    np.testing.assert_allclose(run.params.cov_params, with_effects(params, effects).cov_params)
    if EffectName.NORMAL not in effects:  # one uniform draw: a line, not a normal cloud
        assert end.normality.p_value < 1e-6


def test_reproducible_with_a_seed() -> None:
    log = counts_log(*counts_for(SEED, CURVE_90, 100))
    one, two = (montecarlo(log, SEED, rng=np.random.default_rng(9), samples=2000) for _ in range(2))
    np.testing.assert_array_equal(one.endpoint.cov, two.endpoint.cov)
    np.testing.assert_array_equal(one.cloud, two.cloud)


def test_track_and_envelope_when_asked() -> None:
    log = counts_log(*counts_for(SEED, CURVE_90, 100))
    bare = montecarlo(log, SEED, rng=np.random.default_rng(1), samples=500)
    assert bare.track is None and bare.envelope is None and bare.declared is None
    full = montecarlo(log, SEED, rng=np.random.default_rng(1), samples=500, track_points=50,
                      envelope_k=2.0)  # fmt: skip
    assert full.track is not None and full.envelope is not None
    # the runs at the track's Monte Carlo points agree with the exact method there
    exact = propagate(*counts_for(SEED, CURVE_90, 100), SEED, at=np.arange(301))
    t = full.track
    steps = np.round(t.mc_t_s * 50.0).astype(int)
    sd_mc = np.sqrt(np.diagonal(t.mc_cov, axis1=1, axis2=2))
    sd_exact = np.sqrt(np.diagonal(exact.cov[steps], axis1=1, axis2=2))
    np.testing.assert_allclose(sd_mc, sd_exact, rtol=0.2)  # 500 runs: sd to about 3 %
    # the same draws: the track's cuts into blocks change the endpoint by rounding only
    np.testing.assert_allclose(full.endpoint.cov, bare.endpoint.cov, rtol=1e-12)


def test_too_few_samples_are_refused() -> None:
    log = counts_log(*counts_for(SEED, CURVE_90, 10))
    with pytest.raises(ValueError, match="at least 10"):
        montecarlo(log, SEED, rng=np.random.default_rng(1), samples=9)
