"""``verify --method montecarlo``: p-values from sampled runs, known answers and coverage."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import pytest
from scipy import stats

from odocov.log import Fixes
from odocov.montecarlo.endpoint import Sampled, Sampling, sampled_fix_tests
from odocov.montecarlo.sampling import Samples
from odocov.params import EffectName, ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import Integration, Method
from odocov.simulate import parse_path, simulate_run
from odocov.verify import check_run, set_statistics, summarize
from tests.vehicles import SEED_VEHICLE

FloatArray = npt.NDArray[np.float64]


def _samples(runs: FloatArray, step: int = 10) -> Samples:
    """Samples holding these runs' poses (minus a zero nominal pose) at one step."""
    cov = np.cov(runs.T)
    return Samples(
        integration=Integration.ARC, effects=(EffectName.NORMAL,), model_noise=True,
        count=runs.shape[0], index=np.array([step]), nominal=np.zeros((1, 3)),
        mean=runs.mean(axis=0)[None], cov=cov[None], kept=runs[None],
        kept_index=np.array([step]),
    )  # fmt: skip


def test_a_fix_at_the_runs_mean_and_one_beyond_them_all() -> None:
    rng = np.random.default_rng(1)
    runs = rng.normal(0.0, 1.0, (999, 3)) * [1e-2, 2e-2, 1e-2]
    s = _samples(runs)
    no_noise = np.zeros((2, 3, 3))
    tests = sampled_fix_tests(s, [10, 10], [runs.mean(axis=0), [1.0, 1.0, 1.0]], no_noise, rng)
    # at the mean every run is farther: p = (1 + 999) / 1000
    assert tests.p_value[0] == pytest.approx(1.0) and tests.d2[0] == pytest.approx(0.0, abs=1e-12)
    # beyond every run: p = 1 / (M + 1), d2 = 2 ln(M + 1)
    assert tests.p_value[1] == pytest.approx(1e-3) and tests.p_value_pose[1] == pytest.approx(1e-3)
    assert tests.d2[1] == pytest.approx(2.0 * math.log(1000.0), rel=1e-12)
    assert tests.d2_pose[1] == pytest.approx(stats.chi2.ppf(1.0 - 1e-3, 3), rel=1e-9)
    assert tests.samples == tests.tested == 999


def test_the_d2_follow_the_p_values() -> None:
    rng = np.random.default_rng(2)
    runs = rng.normal(0.0, 1.0, (2000, 3)) * 1e-2
    refs = rng.normal(0.0, 1.0, (5, 3)) * 2e-2
    tests = sampled_fix_tests(_samples(runs), [10] * 5, refs, np.zeros((5, 3, 3)), rng)
    np.testing.assert_allclose(tests.d2, -2.0 * np.log(tests.p_value), rtol=1e-12)
    np.testing.assert_allclose(tests.d2_pose, stats.chi2.isf(tests.p_value_pose, 3), rtol=1e-9)
    # for normal runs the sample d2 is about the chi-square d2 of the same p
    np.testing.assert_allclose(stats.chi2.sf(tests.d2_sample, 2), tests.p_value, atol=0.03)


def test_p_values_are_uniform_when_the_fix_is_one_of_the_runs() -> None:
    # A fix drawn like the runs (a bent, non-normal distribution here) is exchangeable
    # with them: its p-value is uniform, whatever the shape.
    rng = np.random.default_rng(3)

    def bent(n: int) -> FloatArray:
        theta = rng.normal(0.0, 0.6, n)  # a heading sigma of 34 degrees
        return np.column_stack((np.sin(theta), 1.0 - np.cos(theta), theta)) + rng.normal(
            0.0, 0.01, (n, 3)
        )

    p = []
    for _ in range(300):
        tests = sampled_fix_tests(_samples(bent(500)), [10], bent(1), np.zeros((1, 3, 3)), rng)
        p.append(tests.p_value[0])
    assert stats.kstest(p, "uniform").pvalue > 0.001


def test_the_fix_noise_is_drawn_onto_the_runs() -> None:
    rng = np.random.default_rng(4)
    runs = np.zeros((4000, 3))
    runs[:, 0] = rng.normal(0.0, 1e-3, 4000)
    runs[:, 1] = rng.normal(0.0, 1e-3, 4000)
    c_fix = np.diag([9e-6, 9e-6, 1e-6])[None]  # 3 mm: far more than the runs' 1 mm
    tests = sampled_fix_tests(_samples(runs), [10], [[6e-3, 0.0, 0.0]], c_fix, rng)
    # 6 mm against sqrt(1 + 9) mm in x: d2 = 3.6, p = exp(-1.8) = 0.165
    assert tests.p_value[0] == pytest.approx(math.exp(-1.8), abs=0.02)


CHEAP = RobotParams(
    4000, 0.05, 0.05, 0.3, 1e-3, 1e-3, 2e-3,
    model=ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
)  # fmt: skip


def test_montecarlo_stays_honest_where_no_ellipse_can() -> None:
    # A cheap robot (2 % on its radii, 0.7 % on its wheelbase) on a U-turn: its heading
    # sigma is about 76 degrees at the end, and the pose distribution is a bent banana.
    # The first-order ellipse holds a fraction of the truth; the Monte Carlo test puts
    # 95 % inside (200 simulated runs: 3 standard deviations of a binomial rate).
    rng = np.random.default_rng(5)
    segments = parse_path("straight:6,arc:0.6:180,straight:6")
    sampling = Sampling(samples=400, seed=6, threads=1)
    mc, exact = [], []
    for i in range(200):
        log = simulate_run(segments, CHEAP, rng, rate_hz=10, speed_mps=1.0, turn_rate_radps=2.0).log
        mc.append(check_run(log, CHEAP, Sampled.MONTECARLO, sampling=sampling, index=i))
        exact.append(check_run(log, CHEAP, Method.EXACT, index=i).inside)
    heading_sd = math.degrees(math.sqrt(mc[0].fixes.cov_odo[-1][2, 2]))
    assert heading_sd > 45.0
    rate = np.mean([r.inside for r in mc])
    assert abs(rate - 0.95) < 3.0 * math.sqrt(0.95 * 0.05 / 200)
    assert np.mean(exact) < 0.5
    # the calibrated d2 behave like chi2_2 over the set
    stats_mc = set_statistics([r.d2 for r in mc])
    assert stats_mc.anees_bounds[0] < stats_mc.anees < stats_mc.anees_bounds[1]
    assert summarize(mc, method=Sampled.MONTECARLO).method is Sampled.MONTECARLO


def test_check_run_with_montecarlo_on_the_seed_vehicle() -> None:
    # Where first order holds, the Monte Carlo test and the exact method's agree: the
    # runs' covariance is C_odo within sampling error and the p-values are close.
    rng = np.random.default_rng(7)
    sim = simulate_run(parse_path("straight:2,arc:1:90,straight:2"), SEED_VEHICLE, rng,
                       fix_interval_s=5.0)  # fmt: skip
    run = check_run(sim.log, SEED_VEHICLE, Sampled.MONTECARLO, sampling=Sampling(4000, seed=8))
    exact = check_run(sim.log, SEED_VEHICLE, Method.EXACT)
    assert run.method is Sampled.MONTECARLO and run.integration is Integration.ARC
    assert run.sampled is not None and run.sampled.samples == 4000
    assert len(run.fixes) == len(exact.fixes) > 1
    for c_mc, c in zip(run.fixes.cov_odo, exact.fixes.cov_odo, strict=True):
        se = np.sqrt((np.outer(np.diag(c), np.diag(c)) + c * c) / 4000)  # normal runs
        assert np.all(np.abs(c_mc - c) < 5.0 * se)
    p_exact = stats.chi2.sf(exact.fixes.d2, 2)
    np.testing.assert_allclose(run.sampled.p_value, p_exact, atol=0.05)
    np.testing.assert_allclose(run.fixes.d2, -2.0 * np.log(run.sampled.p_value))
    # reproducible: the seed and the log's place in the input choose the draws
    again = check_run(sim.log, SEED_VEHICLE, Sampled.MONTECARLO, sampling=Sampling(4000, seed=8))
    np.testing.assert_array_equal(again.fixes.d2, run.fixes.d2)
    other = check_run(sim.log, SEED_VEHICLE, Sampled.MONTECARLO, sampling=Sampling(4000, seed=8),
                      index=1)  # fmt: skip
    assert not np.array_equal(other.fixes.d2, run.fixes.d2)


def test_montecarlo_on_fixes_without_heading_tests_xy_only() -> None:
    # Fixes that do not know their heading (GPS, many laser fixes): the Monte Carlo x-y
    # test is the one made with headings, draw for draw (the fix noise in x-y does not
    # depend on the heading's, the simulator's fix covariances being diagonal), and the
    # full pose is not tested where the heading is unknown.
    rng = np.random.default_rng(43)
    sim = simulate_run(parse_path("straight:1,arc:1:60"), SEED_VEHICLE, rng, rate_hz=20,
                       fix_interval_s=1.0)  # fmt: skip
    fx = sim.log.fixes
    assert np.all(fx.cov[:, :2, 2] == 0)
    known = np.ones((len(fx), 3), dtype=bool)
    known[2:4, 2] = False  # two compared fixes without heading
    some = dataclasses.replace(sim.log, fixes=Fixes(fx.t_s, fx.pose, fx.cov, fx.has_cov, known))
    sampling = Sampling(2000, seed=44)
    full = check_run(sim.log, SEED_VEHICLE, Sampled.MONTECARLO, sampling=sampling)
    mixed = check_run(some, SEED_VEHICLE, Sampled.MONTECARLO, sampling=sampling)
    np.testing.assert_array_equal(mixed.fixes.pose_tested, known[1:, 2])
    np.testing.assert_allclose(mixed.fixes.d2, full.fixes.d2, rtol=1e-12)
    tested = mixed.fixes.pose_tested
    assert np.all(np.isnan(mixed.fixes.d2_pose[~tested]))
    assert mixed.sampled is not None and np.all(np.isnan(mixed.sampled.p_value_pose[~tested]))
    np.testing.assert_allclose(mixed.fixes.d2_pose[tested], full.fixes.d2_pose[tested], rtol=1e-12)
    assert np.all(np.isfinite(mixed.fixes.d2))
