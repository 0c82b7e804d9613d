"""The draws and the sample statistics: known answers, reproducibility, then statistics."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from odocov.errors import ParamsError
from odocov.montecarlo import sampling
from odocov.montecarlo.sampling import Samples, draw_parameters, sample_runs
from odocov.params import (
    Effect,
    EffectName,
    ModelForm,
    ModelUncertainty,
    RobotParams,
    with_effects,
)
from odocov.propagation import Integration, Method, propagate
from odocov.propagation.kinematics import dead_reckon
from tests.montecarlo._paths import wandering_counts
from tests.vehicles import SEED_VEHICLE

THERMAL = Effect(10.0, np.array([2.07e-5, 2.07e-5, 9.05e-5]))
LOAD = Effect(10.0, np.array([-5e-5, -4e-5, 0.0]))
CORRELATED = SEED_VEHICLE.with_uncertainty(
    correlation=[[1.0, 0.8, 0.3], [0.8, 1.0, 0.3], [0.3, 0.3, 1.0]], model=ModelUncertainty()
)


def _with_effects(params: RobotParams) -> RobotParams:
    return dataclasses.replace(params, thermal=THERMAL, load=LOAD)


def test_normal_draws_have_the_declared_correlation() -> None:
    m = 200_000
    rows = draw_parameters(CORRELATED, [EffectName.NORMAL], m, np.random.default_rng(1))
    c = CORRELATED.cov_params
    se = np.sqrt((np.outer(np.diag(c), np.diag(c)) + c**2) / (m - 1))
    assert np.all(np.abs(np.cov(rows.T) - c) < 5.0 * se)
    assert np.all(np.abs(rows.mean(axis=0) - CORRELATED.nominal) < 5.0 * np.sqrt(np.diag(c) / m))


def test_thermal_draws_move_the_parameters_together() -> None:
    # Seed eq. 8: p_i = p_hat + v dT_i / dT_max with dT uniform: on a line, |u| <= 1.
    params = _with_effects(CORRELATED)
    rows = draw_parameters(params, [EffectName.THERMAL], 50_000, np.random.default_rng(2))
    u = (rows - params.nominal) / THERMAL.variation
    np.testing.assert_allclose(u, u[:, :1].repeat(3, axis=1), rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(u) <= 1.0)
    assert np.mean(u[:, 0] ** 2) == pytest.approx(1.0 / 3.0, abs=5.0 * math.sqrt(4 / 45 / 50_000))


def test_effects_add_up() -> None:
    params = _with_effects(SEED_VEHICLE)
    effects = [EffectName.NORMAL, EffectName.THERMAL, EffectName.LOAD]
    m = 200_000
    rows = draw_parameters(params, effects, m, np.random.default_rng(3))
    c = params.cov_params + THERMAL.cov + LOAD.cov
    spread = np.sqrt(np.diag(c))
    # a uniform's fourth moment differs from a normal's: a generous 6 standard errors
    assert np.all(np.abs(np.cov(rows.T) - c) < 6.0 * np.outer(spread, spread) * math.sqrt(2 / m))


def test_an_effect_without_its_section_is_refused() -> None:
    with pytest.raises(ParamsError, match=r"no \[load\] section"):
        draw_parameters(SEED_VEHICLE, [EffectName.LOAD], 10, np.random.default_rng(0))


def _counts() -> tuple[np.ndarray, np.ndarray]:
    return wandering_counts(300, 11)


@pytest.mark.parametrize("scheme", list(Integration))
def test_statistics_are_those_of_the_runs_dead_reckoned_one_by_one(
    monkeypatch: pytest.MonkeyPatch, scheme: Integration
) -> None:
    # Four streams of 16 runs and one of 6: the draws come from the streams in order and
    # the chunks' statistics combine to those of all runs.
    monkeypatch.setattr(sampling, "STREAM_RUNS", 16)
    nr, nl = _counts()
    pose0 = (1.0, 2.0, 0.5)
    got = sample_runs(
        nr, nl, CORRELATED, rng=np.random.default_rng(5), samples=70, integration=scheme,
        pose0=pose0, at=[300, 100],
    )  # fmt: skip
    children = np.random.default_rng(5).spawn(5)
    rows = np.concatenate([
        draw_parameters(CORRELATED, [EffectName.NORMAL], size, child)
        for child, size in zip(children, [16, 16, 16, 16, 6], strict=True)
    ])  # fmt: skip
    # rows of ``got`` in the order asked for: step 300, then step 100
    n0 = CORRELATED.counts_per_revolution
    poses = dead_reckon(nr, nl, rows, n0, integration=scheme, pose0=pose0, at=[100, 300])[:, ::-1]
    scale = 10.0  # metres travelled, about
    np.testing.assert_allclose(got.mean, poses.mean(axis=0), rtol=0, atol=1e-13 * scale)
    for k in range(2):
        np.testing.assert_allclose(got.cov[k], np.cov(poses[:, k].T), rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(got.kept_at(100), poses[:, 1] - got.nominal[1], atol=1e-13 * scale)
    assert got.count == 70


def test_reproducible_with_a_seed_and_independent_of_threads() -> None:
    nr, nl = _counts()

    def run(seed: int, threads: int, samples: int = 20_000) -> Samples:
        return sample_runs(
            nr, nl, CORRELATED, rng=np.random.default_rng(seed), samples=samples,
            integration=Integration.ARC, threads=threads,
        )  # fmt: skip

    one = run(7, 1)
    np.testing.assert_array_equal(run(7, 2).cov, one.cov)
    np.testing.assert_array_equal(run(7, 1).kept, one.kept)
    assert not np.array_equal(run(8, 1).cov, one.cov)
    # The first runs of a larger set are the runs of a smaller one.
    np.testing.assert_array_equal(run(7, 2, 30_000).kept[:, :20_000], one.kept)


def test_memory_stays_bounded_by_keep() -> None:
    nr, nl = _counts()
    got = sample_runs(nr, nl, CORRELATED, rng=np.random.default_rng(1), samples=5000,
                      integration=Integration.ARC, keep=1234)  # fmt: skip
    assert got.kept.shape == (1, 1234, 3)


def test_fewer_than_two_runs_or_steps_outside_are_refused() -> None:
    nr, nl = _counts()
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="at least 2"):
        sample_runs(nr, nl, CORRELATED, rng=rng, samples=1, integration=Integration.ARC)
    with pytest.raises(ValueError, match=r"0\.\.300"):
        sample_runs(nr, nl, CORRELATED, rng=rng, samples=5, integration=Integration.ARC, at=[301])


@pytest.mark.parametrize(
    "model",
    [
        ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=4e-6),
        ModelUncertainty(ModelForm.INCREMENT_SQUARED, xy=2e-4, heading=4e-4),
        ModelUncertainty(ModelForm.WHEEL, right=2e-6, left=1e-6),
    ],
    ids=["increment", "increment_squared", "wheel"],
)
def test_model_noise_and_start_samples_match_the_exact_covariance(
    model: ModelUncertainty,
) -> None:
    # With the model noise and the start pose drawn, the runs sample everything the exact
    # method's C_k = A C_p A^T + P_k describes (P_0 = C_0); entries agree within sampling
    # error (five standard errors from the runs' own fourth moments, nine entries).
    params = CORRELATED.with_uncertainty(model=model)
    nr, nl = wandering_counts(400, 12, turn=25.0)
    cov0 = np.diag([1e-6, 4e-6, 1e-4])
    m = 20_000
    got = sample_runs(
        nr, nl, params, rng=np.random.default_rng(13), samples=m, integration=Integration.ARC,
        cov0=cov0, model_noise=True, at=[200, 400],
    )  # fmt: skip
    exact = propagate(nr, nl, params, method=Method.EXACT, cov0=cov0, at=[200, 400])
    for k, step in enumerate((200, 400)):
        se = got.standard_errors(step)
        assert np.all(np.abs(got.cov[k] - exact.cov[k]) < 5.0 * se)
    # the model noise is there: without it the covariance is smaller
    alone = propagate(nr, nl, CORRELATED, method=Method.EXACT, at=[400]).cov[0]
    assert np.trace(exact.cov[1]) > 1.05 * np.trace(alone)


def test_effects_sampled_match_the_analytic_correlated_covariance() -> None:
    # Thermal and load draws are uniform, not normal: the exact method with their
    # covariance as C_p gets the mean and covariance of the runs right all the same.
    params = _with_effects(SEED_VEHICLE.with_uncertainty(model=ModelUncertainty()))
    nr, nl = wandering_counts(600, 14)
    for effects in ([EffectName.THERMAL], [EffectName.LOAD],
                    [EffectName.NORMAL, EffectName.THERMAL, EffectName.LOAD]):  # fmt: skip
        got = sample_runs(nr, nl, params, rng=np.random.default_rng(15), samples=20_000,
                          integration=Integration.ARC, effects=effects)  # fmt: skip
        exact = propagate(nr, nl, with_effects(params, effects), method=Method.EXACT).cov[0]
        assert np.all(np.abs(got.cov[0] - exact) < 5.0 * got.standard_errors(600)), effects
