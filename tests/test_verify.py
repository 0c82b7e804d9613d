"""odocov.verify: the test against reference fixes and the statistics over sets of runs.

Known answers first (hand-computed d2, interpolation at fix times, heading wrap),
then the set statistics against closed forms, then statistics on simulated runs
whose truth follows the declared model, with tolerances from the sample size.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
from scipy import stats

from odocov.errors import LogFormatError
from odocov.io import csvdir, read_log, spool
from odocov.io.csvdir import write_csv_log
from odocov.log import EncoderSamples, Fixes, Log, OdometryTrack, WheelStream, WheelUnit
from odocov.params import DEFAULT_EFFECTS, Effect, EffectName, ModelUncertainty, RobotParams
from odocov.propagation import DEFAULT_METHOD, Integration, Method, propagate
from odocov.propagation.kinematics import integrate
from odocov.replay import StartFrom, StartSpec
from odocov.simulate import parse_path, simulate_run
from odocov.verify import (
    Consistency,
    LogFailure,
    RunCheck,
    Verdict,
    check_run,
    log_fingerprint,
    mahalanobis_squared,
    set_statistics,
    summarize,
)
from odocov.wheels import encoder_counts
from tests.vehicles import SEED_VEHICLE, scaled

FloatArray = npt.NDArray[np.float64]

CHI2_2_95 = 5.991464547107979


@pytest.fixture
def params() -> RobotParams:
    """The paper's vehicle (Table I) with a small distance-proportional model term."""
    return SEED_VEHICLE


def fixes(t: list[float], poses: list[list[float]], sigma: float | None = None) -> Fixes:
    n = len(t)
    cov = np.zeros((n, 3, 3)) if sigma is None else np.broadcast_to(np.eye(3) * sigma**2, (n, 3, 3))
    return Fixes(np.array(t), np.array(poses), cov, np.full(n, sigma is not None))


def straight_log(params: RobotParams, fix_list: Fixes, seconds: float = 10.0) -> Log:
    """1 m/s straight along x, sampled at 1 Hz: counts grow linearly in time."""
    per_m = params.counts_per_revolution / (2 * math.pi * params.right_wheel_radius_m)
    t = np.arange(0.0, seconds + 0.5, 1.0)
    counts = t * per_m  # 1 m/s
    return Log("straight", EncoderSamples(t, counts, counts), fix_list)


def simulated_set(
    params: RobotParams,
    declared: RobotParams,
    runs: int,
    seed: int,
    path: str = "straight:1,spin:90,straight:1",
    method: Method = DEFAULT_METHOD,
    fix_interval_s: float | None = None,
    rate_hz: float = 10.0,
    model_noise: bool = True,
) -> list[RunCheck]:
    """``runs`` simulated runs of the true ``params`` checked with ``declared``.

    The simulated vehicle rolls on an exact arc within each step, as the default ``arc``
    integration has it; on straights and spins every scheme is exact.
    """
    rng = np.random.default_rng(seed)
    segments = parse_path(path)
    return [
        check_run(
            simulate_run(
                segments, params, rng, rate_hz=rate_hz, fix_interval_s=fix_interval_s,
                model_noise=model_noise,
            ).log,
            declared,
            method,
            index=i,
        )
        for i in range(runs)
    ]  # fmt: skip


# --- d2 known answers ---------------------------------------------------------------


def test_mahalanobis_known_values() -> None:
    e = np.array([[1.0, 2.0], [3.0, 0.0]])
    s = np.array([[[1.0, 0.0], [0.0, 4.0]], [[2.0, 1.0], [1.0, 2.0]]])
    # [1, 2] diag(1, 4)^-1 [1, 2] = 1 + 1; [3, 0] [[2,1],[1,2]]^-1 [3, 0] = 9 * 2/3
    np.testing.assert_allclose(mahalanobis_squared(e, s), [2.0, 6.0], rtol=1e-14)


def test_mahalanobis_singular_covariance() -> None:
    s = np.array([[[1.0, 0.0], [0.0, 0.0]]] * 3)
    e = np.array([[2.0, 0.0], [0.0, 1e-3], [0.0, 0.0]])
    d2 = mahalanobis_squared(e, s)
    assert d2[0] == pytest.approx(4.0)  # no component along the zero-variance direction
    assert d2[1] == math.inf
    assert d2[2] == 0.0


def test_d2_by_hand_when_the_robot_stands_still(params: RobotParams) -> None:
    # No motion: C_odo = C_0 (the start fix's covariance), so S = C_0 + C_fix.
    t = np.arange(0.0, 5.0)
    enc = EncoderSamples(t, np.zeros(5), np.zeros(5))
    c0 = np.diag([1e-6, 4e-6, 1e-6])
    c1 = np.diag([3e-6, 4e-6, 3e-6])
    fx = Fixes(
        np.array([0.0, 4.0]),
        np.array([[1.0, 2.0, 0.1], [1.002, 2.0004, 0.103]]),
        np.stack([c0, c1]),
        np.array([True, True]),
    )
    run = check_run(Log("still", enc, fx), params)
    end = run.endpoint
    e = np.array([0.002, 0.0004, 0.003])
    np.testing.assert_allclose(end.innovation, e, atol=1e-12)
    np.testing.assert_allclose(end.cov_odo, c0, atol=1e-18)
    assert end.d2 == pytest.approx(0.002**2 / 4e-6 + 0.0004**2 / 8e-6, rel=1e-9)
    assert end.d2_pose == pytest.approx(end.d2 + 0.003**2 / 4e-6, rel=1e-9)
    assert end.inside is bool(end.d2 <= CHI2_2_95)
    assert end.inside_pose is bool(end.d2_pose <= stats.chi2.ppf(0.95, 3))
    assert run.start.t_s == 0.0
    np.testing.assert_array_equal(run.start.cov, c0)


def test_inside_is_the_chi2_quantile_at_the_confidence(params: RobotParams) -> None:
    t = np.arange(0.0, 3.0)
    enc = EncoderSamples(t, np.zeros(3), np.zeros(3))
    # S_xy = diag(1e-6, 1e-6) + 0; choose |e|^2 / 1e-6 = 5.0: inside at 95 %, outside at 90 %.
    fx = Fixes(
        np.array([0.0, 2.0]),
        np.array([[0.0, 0.0, 0.0], [math.sqrt(5.0) * 1e-3, 0.0, 0.0]]),
        np.stack([np.eye(3) * 1e-6, np.zeros((3, 3))]),
        np.array([True, False]),
    )
    log = Log("still", enc, fx)
    assert check_run(log, params, confidence=0.95).inside
    assert not check_run(log, params, confidence=0.90).inside
    assert check_run(log, params).d2 == pytest.approx(5.0)


# --- pose at fix times -----------------------------------------------------------------


def test_pose_at_fix_times_between_samples_is_interpolated(params: RobotParams) -> None:
    # Fixes at 2.5 s and 7.25 s fall between the 1 Hz samples; at 1 m/s along x the
    # odometry there is 2.5 m and 7.25 m exactly (linear interpolation of counts).
    fx = fixes([0.0, 2.5, 7.25], [[0, 0, 0], [2.5, 0, 0], [7.25, 0, 0]], sigma=1e-3)
    run = check_run(straight_log(params, fx), params, Method.EXACT)
    np.testing.assert_allclose(run.fixes.t_s, [2.5, 7.25])
    np.testing.assert_allclose(run.fixes.odometry[:, 0], [2.5, 7.25], rtol=1e-12)
    np.testing.assert_allclose(run.fixes.odometry[:, 1:], 0.0, atol=1e-12)

    # The same as a log with encoder samples exactly at those times.
    per_m = params.counts_per_revolution / (2 * math.pi * params.right_wheel_radius_m)
    t = np.sort(np.concatenate((np.arange(0.0, 10.5, 1.0), [2.5, 7.25])))
    dense = Log("dense", EncoderSamples(t, t * per_m, t * per_m), fx)
    other = check_run(dense, params, Method.EXACT)
    np.testing.assert_allclose(other.fixes.cov_odo, run.fixes.cov_odo, rtol=1e-10, atol=1e-20)
    np.testing.assert_allclose(other.fixes.d2, run.fixes.d2, rtol=1e-9)

    # And the covariance is the propagation of the interpolated counts up to 7.25 s
    # (with the step at 2.5 s split as well: the model term depends on the steps).
    n = np.diff(np.array([0, 1, 2, 2.5, 3, 4, 5, 6, 7, 7.25]) * per_m)
    direct = propagate(n, n, params, cov0=fx.cov[0])
    np.testing.assert_allclose(run.endpoint.cov_odo, direct.cov[0], rtol=1e-10)


def test_heading_is_wrapped_near_pi(params: RobotParams) -> None:
    # Start at heading pi - 0.01 and spin +0.02 rad on the spot: the odometry says
    # pi + 0.01 (unwrapped), the reference says -pi + 0.01. Both are the same heading.
    b = params.wheelbase_m
    per_m = params.counts_per_revolution / (2 * math.pi * params.right_wheel_radius_m)
    wheel = 0.5 * b * 0.02 * per_m
    t = np.array([0.0, 1.0, 2.0])
    enc = EncoderSamples(t, np.array([0.0, -wheel / 2, -wheel]), np.array([0.0, wheel / 2, wheel]))
    start = math.pi - 0.01
    fx = fixes([0.0, 2.0], [[0, 0, start], [0, 0, -math.pi + 0.01 + 1e-4]], sigma=1e-3)
    run = check_run(Log("spin", enc, fx), params, Method.EXACT)  # no second-order shift
    end = run.endpoint
    assert end.innovation[2] == pytest.approx(1e-4, abs=1e-9)
    assert end.odometry[2] == pytest.approx(-math.pi + 0.01, abs=1e-9)  # reported wrapped
    assert end.d2_pose is not None and end.d2_pose < 1.0
    assert end.inside_pose is True


def test_intermediate_fixes_are_all_tested(params: RobotParams) -> None:
    rng = np.random.default_rng(5)
    sim = simulate_run(parse_path("straight:2"), params, rng, rate_hz=10, fix_interval_s=1.0)
    run = check_run(sim.log, params)
    assert len(run.fixes) == len(sim.log.fixes) - 1
    np.testing.assert_array_equal(run.fixes.t_s, sim.log.fixes.t_s[1:])
    assert run.endpoint.t_s == sim.log.fixes.t_s[-1]
    # C_odo grows along the straight (lateral variance from the wheelbase and radii).
    assert np.all(np.diff(run.fixes.cov_odo[:, 1, 1]) > 0)


def test_track_for_plots(params: RobotParams) -> None:
    rng = np.random.default_rng(1)
    sim = simulate_run(parse_path("fb:1"), params, rng, rate_hz=50)
    run = check_run(sim.log, params, track_points=20)
    assert 15 <= run.track_pose.shape[0] <= 25
    assert run.track_cov.shape == (run.track_pose.shape[0], 3, 3)
    assert check_run(sim.log, params).track_pose.shape == (0, 3)


# --- bad input -----------------------------------------------------------------------


def test_a_log_without_fixes_cannot_be_verified(params: RobotParams) -> None:
    log = straight_log(params, Fixes.empty())
    with pytest.raises(LogFormatError, match="no reference fixes"):
        check_run(log, params)


def test_a_single_fix_cannot_be_verified(params: RobotParams) -> None:
    log = straight_log(params, fixes([0.0], [[0, 0, 0]]))
    with pytest.raises(LogFormatError, match="at least one later fix"):
        check_run(log, params)


def test_fixes_after_the_encoder_log_are_left_out_with_a_note(params: RobotParams) -> None:
    fx = fixes([0.0, 5.0, 12.0], [[0, 0, 0], [5, 0, 0], [12, 0, 0]], sigma=1e-3)
    run = check_run(straight_log(params, fx), params)
    assert run.endpoint.t_s == 5.0
    assert any("not compared" in note for note in run.notes)


def test_first_fix_outside_the_encoder_log(params: RobotParams) -> None:
    fx = fixes([-1.0, 5.0], [[0, 0, 0], [5, 0, 0]], sigma=1e-3)
    with pytest.raises(LogFormatError, match="outside the encoder"):
        check_run(straight_log(params, fx), params)


@pytest.mark.parametrize("confidence", [0.0, 1.0, -0.5, math.nan])
def test_confidence_must_be_a_probability(params: RobotParams, confidence: float) -> None:
    fx = fixes([0.0, 5.0], [[0, 0, 0], [5, 0, 0]], sigma=1e-3)
    with pytest.raises(ValueError, match="confidence"):
        check_run(straight_log(params, fx), params, confidence=confidence)


# --- set statistics against closed forms ----------------------------------------------


def test_single_run_passes_iff_inside() -> None:
    assert set_statistics([5.9]).verdict is Verdict.PASS
    s = set_statistics([6.0])
    assert s.verdict is Verdict.FAIL
    assert s.p_value == pytest.approx(0.05)  # P(X >= 1 | 1, 0.05), not < alpha: the rule decides
    assert s.inside_rate == 0.0


def test_binomial_p_value_closed_form() -> None:
    # 1 of 20 outside: P(X >= 1) = 1 - 0.95^20 = 0.6415 -> pass.
    s = set_statistics([1.0] * 19 + [10.0])
    assert s.outside == 1
    assert s.p_value == pytest.approx(1 - 0.95**20, rel=1e-12)
    assert s.verdict is Verdict.PASS
    # 4 of 20 outside: P(X >= 4) = 0.0159 < 0.05 -> fail.
    s = set_statistics([1.0] * 16 + [10.0] * 4)
    expected = 1 - sum(math.comb(20, k) * 0.05**k * 0.95 ** (20 - k) for k in range(4))
    assert s.p_value == pytest.approx(expected, rel=1e-10)
    assert s.verdict is Verdict.FAIL
    assert "4 of 20" in s.reasons[0]
    # At alpha = 0.01 the same set passes.
    assert set_statistics([1.0] * 16 + [10.0] * 4, alpha=0.01).verdict is Verdict.PASS


def test_strict_fails_on_any_run_outside() -> None:
    d2 = [1.0] * 19 + [10.0]
    assert set_statistics(d2).verdict is Verdict.PASS
    s = set_statistics(d2, strict=True)
    assert s.verdict is Verdict.FAIL
    assert "strict" in s.reasons[0]
    assert set_statistics([1.0] * 20, strict=True).verdict is Verdict.PASS


def test_anees_bounds_and_flags() -> None:
    n = 10
    s = set_statistics([2.0] * n)
    assert s.anees == pytest.approx(2.0)
    lo, hi = s.anees_bounds
    assert lo == pytest.approx(stats.chi2.ppf(0.025, 2 * n) / n)
    assert hi == pytest.approx(stats.chi2.ppf(0.975, 2 * n) / n)
    assert s.consistency is Consistency.CONSISTENT
    assert set_statistics([0.2] * n).consistency is Consistency.CONSERVATIVE
    assert set_statistics([0.2] * n).verdict is Verdict.PASS  # conservative is a finding
    assert set_statistics([5.0] * n).consistency is Consistency.OVERCONFIDENT


def test_infinite_d2_is_outside_and_overconfident() -> None:
    s = set_statistics([1.0, math.inf])
    assert s.outside == 1
    assert s.consistency is Consistency.OVERCONFIDENT


def test_set_statistics_rejects_nonsense() -> None:
    with pytest.raises(ValueError):
        set_statistics([])
    with pytest.raises(ValueError):
        set_statistics([math.nan])
    with pytest.raises(ValueError, match="alpha"):
        set_statistics([1.0], alpha=1.0)


def test_summarize_orders_by_input_index(params: RobotParams) -> None:
    runs = simulated_set(params, params, 3, seed=2, path="straight:1")
    failures = [LogFailure("bad", "bad: broken", 1)]
    runs = [dataclasses.replace(r, index=i) for r, i in zip(runs, (3, 0, 2), strict=True)]
    result = summarize(list(reversed(runs)), failures)
    assert [r.index for r in result.runs] == [0, 2, 3]
    assert result.statistics is not None and result.statistics.runs == 3
    assert summarize([], failures).verdict is Verdict.NONE  # nothing to pass or fail
    with pytest.raises(ValueError):
        summarize(runs, confidence=0.9)


def test_a_run_whose_d2_is_nan_is_a_failure_not_a_broken_set(params: RobotParams) -> None:
    runs = simulated_set(params, params, 3, seed=2, path="straight:1")
    d2 = np.array(runs[1].fixes.d2)
    d2[-1] = math.nan
    broken = dataclasses.replace(runs[1], fixes=dataclasses.replace(runs[1].fixes, d2=d2))
    result = summarize([runs[0], broken, runs[2]])
    assert [r.index for r in result.runs] == [runs[0].index, runs[2].index]
    assert result.failures == (
        LogFailure(broken.source, f"{broken.source}: the endpoint d2 is not a number", 1),
    )
    assert result.statistics == summarize([runs[0], runs[2]]).statistics


# --- statistics on simulated sets -------------------------------------------------------


@pytest.mark.parametrize("method", [Method.SIGMA, Method.EXACT])
def test_first_order_and_sigma_points_cover_95_percent_within_binomial_bounds(
    params: RobotParams, method: Method
) -> None:
    n = 200
    runs = simulated_set(params, params, n, seed=20240, method=method)
    result = summarize(runs, method=method)
    s = result.statistics
    assert s is not None
    lo, hi = stats.binom.interval(0.999, n, 0.95)
    assert lo <= s.inside <= hi, f"{s.inside} of {n} inside, 99.9 % interval [{lo}, {hi}]"
    assert result.verdict is Verdict.PASS
    a_lo = stats.chi2.ppf(0.0005, 2 * n) / n
    a_hi = stats.chi2.ppf(0.9995, 2 * n) / n
    assert a_lo <= s.anees <= a_hi
    # The full-pose test: chi2 with 3 dof.
    pose_inside = summarize(runs, method=method).pose_inside
    assert lo <= pose_inside <= hi


def test_declared_uncertainty_too_small_fails(params: RobotParams) -> None:
    runs = simulated_set(params, scaled(params, 0.2), 60, seed=7)
    s = summarize(runs).statistics
    assert s is not None
    assert s.verdict is Verdict.FAIL
    assert s.consistency is Consistency.OVERCONFIDENT
    assert s.p_value < 1e-6


def test_declared_uncertainty_too_large_is_flagged_conservative(params: RobotParams) -> None:
    runs = simulated_set(params, scaled(params, 5.0), 60, seed=8)
    s = summarize(runs).statistics
    assert s is not None
    assert s.verdict is Verdict.PASS
    assert s.inside == s.runs
    assert s.consistency is Consistency.CONSERVATIVE


@pytest.mark.slow
@pytest.mark.parametrize("path", ["straight:2,spin:-135,straight:1", "square:1:ccw", "fb:3"])
def test_coverage_over_many_runs_and_every_fix(params: RobotParams, path: str) -> None:
    # 1500 runs with a fix every 2 s: endpoint and intermediate fixes both cover 95 %.
    n = 1500
    runs = simulated_set(params, params, n, seed=11, path=path, fix_interval_s=2.0)
    s = summarize(runs).statistics
    assert s is not None
    lo, hi = stats.binom.interval(0.999, n, 0.95)
    assert lo <= s.inside <= hi
    assert stats.chi2.ppf(0.0005, 2 * n) / n <= s.anees <= stats.chi2.ppf(0.9995, 2 * n) / n
    # Every compared fix is marginally chi2_2 (fixes of one run are correlated, so only
    # the mean is checked, with a loose bound).
    all_d2 = np.concatenate([r.fixes.d2 for r in runs])
    assert abs(np.mean(all_d2) - 2.0) < 0.15
    pose = summarize(runs).pose_inside
    assert lo <= pose <= hi


# --- integration schemes and sigma points on simulated truth ------------------------------


def _inside_counts(runs: list[RunCheck]) -> tuple[int, int]:
    return sum(r.endpoint.inside for r in runs), sum(bool(r.endpoint.inside_pose) for r in runs)


@pytest.mark.parametrize("rate_hz", [10.0, 200.0])
@pytest.mark.parametrize("method", [Method.EXACT, Method.SIGMA])
def test_arcs_are_covered_at_any_rate(params: RobotParams, method: Method, rate_hz: float) -> None:
    # The truth rolls on arcs within each step; with the arc scheme (the default) the 95 %
    # ellipse and ellipsoid hold it in the binomial band at 10 Hz as at 200 Hz. (Seed eq. 1
    # misses by about L dtheta / 2: at 10 Hz its full-pose rate on this arc is near zero.)
    n = 300
    runs = simulated_set(params, params, n, seed=31, path="arc:1:90", method=method,
                         rate_hz=rate_hz)  # fmt: skip
    lo, hi = stats.binom.interval(0.999, n, 0.95)
    inside, inside_pose = _inside_counts(runs)
    assert lo <= inside <= hi and lo <= inside_pose <= hi, (inside, inside_pose, lo, hi)


def test_euler_misses_arcs_at_low_rates(params: RobotParams) -> None:
    rng = np.random.default_rng(32)
    segments = parse_path("arc:1:90")
    logs = [simulate_run(segments, params, rng, rate_hz=10.0).log for _ in range(100)]
    euler = [check_run(log, params, integration=Integration.EULER) for log in logs]
    assert summarize(euler, integration=Integration.EULER).pose_inside < 20


def test_sigma_points_cover_the_closed_square(params: RobotParams) -> None:
    # Without model noise the square's first-order parameter terms cancel across the
    # ellipse's minor axis, whose width is then the reference noise, and the second-order
    # shift of about 0.9 mm pushes a quarter of the truth out of the first-order ellipse;
    # the sigma points hold it (1000 runs in benchmarks/coverage.py: 0.76 and 0.94).
    n = 300
    none = params.with_uncertainty(model=ModelUncertainty())

    def checked(method: Method) -> list[RunCheck]:
        return simulated_set(
            none, none, n, seed=33, path="square:2:ccw", method=method, rate_hz=50.0,
            model_noise=False,
        )  # fmt: skip

    lo, hi = stats.binom.interval(0.999, n, 0.95)
    inside, inside_pose = _inside_counts(checked(Method.SIGMA))
    assert lo <= inside <= hi and lo <= inside_pose <= hi, (inside, inside_pose, lo, hi)
    first = checked(Method.EXACT)
    assert _inside_counts(first)[0] < lo
    # ...and the check says so on (nearly) every run, with the first-order share near 0.76.
    assert sum(r.linearisation.disagree for r in first) > 0.9 * n
    assert np.median([r.linearisation.first_order_coverage for r in first]) < 0.85


@pytest.mark.slow
def test_the_default_covers_random_paths_where_first_order_does_not(params: RobotParams) -> None:
    # Random paths of straights, arcs and spins at 50 Hz without model noise (a row of
    # benchmarks/coverage.py, other draws): the default sigma points hold 95 % in x-y and
    # in full pose, first order does not -- why sigma is the default.
    n = 1000
    none = params.with_uncertainty(model=ModelUncertainty())
    flags = np.zeros((n, 2, 2), dtype=bool)
    for i in range(n):
        rng = np.random.default_rng([41, i])
        log = simulate_run(parse_path("random:6", rng), none, rng, rate_hz=50.0).log
        for j, method in enumerate((DEFAULT_METHOD, Method.EXACT)):
            end = check_run(log, none, method).endpoint
            flags[i, j] = end.inside, bool(end.inside_pose)
    lo, hi = stats.binom.interval(0.999, n, 0.95)
    inside = flags.sum(axis=0)  # (method, x-y / pose)
    assert DEFAULT_METHOD is Method.SIGMA
    assert lo <= inside[0, 0] <= hi and lo <= inside[0, 1] <= hi, (inside, lo, hi)
    assert inside[1, 0] < lo and inside[1, 1] < lo, (inside, lo)


def test_intermediate_fixes_do_not_move_the_endpoint(params: RobotParams) -> None:
    # verify cuts the steps at fix times (counts interpolated in time): the arc scheme's
    # endpoint, and without model noise its covariance, do not depend on those cuts;
    # Euler's moves by a fraction of a millimetre at 4 Hz, midpoint's by much less.
    none = params.with_uncertainty(model=ModelUncertainty())
    sim = simulate_run(
        parse_path("straight:1,arc:0.5:120,arc:1:-90"), none, np.random.default_rng(3),
        rate_hz=4.0, fix_interval_s=0.37, model_noise=False,
    )  # fmt: skip
    fx = sim.log.fixes
    ends_only = dataclasses.replace(
        sim.log,
        fixes=Fixes(fx.t_s[[0, -1]], fx.pose[[0, -1]], fx.cov[[0, -1]], fx.has_cov[[0, -1]]),
    )
    moved = {}
    for integration in Integration:
        every = check_run(sim.log, none, integration=integration).endpoint
        two = check_run(ends_only, none, integration=integration).endpoint
        moved[integration] = np.abs(every.odometry[:2] - two.odometry[:2]).max()
        if integration is Integration.ARC:
            np.testing.assert_allclose(every.cov_odo, two.cov_odo, rtol=1e-9, atol=1e-18)
            assert every.d2 == pytest.approx(two.d2, rel=1e-9)
    assert moved[Integration.ARC] < 1e-12
    assert moved[Integration.EULER] > 1e-4
    assert moved[Integration.MIDPOINT] < 0.1 * moved[Integration.EULER]


# --- fixes that do not know every axis --------------------------------------------------


def without_heading(fx: Fixes, which: npt.ArrayLike | None = None) -> Fixes:
    """The fixes with the heading of the fixes in ``which`` (default: all) unknown."""
    known = np.ones((len(fx), 3), dtype=bool)
    known[np.arange(len(fx)) if which is None else np.asarray(which), 2] = False
    return Fixes(fx.t_s, fx.pose, fx.cov, fx.has_cov, known=known)


def test_a_fix_without_heading_keeps_its_xy_test(params: RobotParams) -> None:
    # The still robot of test_d2_by_hand..., its fixes without heading: the x-y test is
    # the same by hand (the fix's x-y covariance is kept), the full-pose test is not made.
    t = np.arange(0.0, 5.0)
    enc = EncoderSamples(t, np.zeros(5), np.zeros(5))
    c0 = np.array([[1e-6, 5e-7, 2e-8], [5e-7, 4e-6, 3e-8], [2e-8, 3e-8, 1e-6]])
    c1 = np.array([[3e-6, -1e-6, 4e-8], [-1e-6, 4e-6, 1e-8], [4e-8, 1e-8, 3e-6]])
    fx = Fixes(
        np.array([0.0, 4.0]),
        np.array([[1.0, 2.0, 0.1], [1.002, 2.0004, 0.103]]),
        np.stack([c0, c1]),
        np.array([True, True]),
    )
    run = check_run(Log("still", enc, without_heading(fx)), params, start=StartSpec(heading=0.1))
    end = run.endpoint
    e = np.array([0.002, 0.0004])
    s_xy = c0[:2, :2] + c1[:2, :2]
    assert end.d2 == pytest.approx(float(e @ np.linalg.solve(s_xy, e)), rel=1e-9)
    assert end.d2_pose is None and end.inside_pose is None and not end.pose_tested
    assert math.isnan(end.innovation[2]) and math.isnan(end.reference[2])
    np.testing.assert_allclose(end.innovation[:2], e, atol=1e-12)
    assert math.isnan(run.fixes.d2_pose[0])
    assert not run.fixes.inside_pose(0.95)[0]
    assert any("tested in x-y only" in note for note in run.notes)
    assert any("start heading" in note and "taken as exact" in note for note in run.notes)


def test_dropping_the_heading_changes_no_xy_test(params: RobotParams) -> None:
    # A simulated run with a fix every second: without headings (the start heading given
    # as the first fix had it, with its variance) every x-y d2 is the same to rounding.
    rng = np.random.default_rng(41)
    sim = simulate_run(parse_path("straight:1,arc:1:60"), params, rng, rate_hz=20,
                       fix_interval_s=1.0)  # fmt: skip
    fx = sim.log.fixes
    full = check_run(sim.log, params)
    spec = StartSpec(heading=float(fx.pose[0, 2]), variances=(0.0, 0.0, float(fx.cov[0, 2, 2])))
    # Only the start fix's x-theta and y-theta terms are lost; the simulator has none.
    assert np.all(fx.cov[0, :2, 2] == 0)
    xy = check_run(dataclasses.replace(sim.log, fixes=without_heading(fx)), params, start=spec)
    np.testing.assert_allclose(xy.fixes.d2, full.fixes.d2, rtol=1e-9)
    np.testing.assert_allclose(xy.fixes.cov_odo, full.fixes.cov_odo, rtol=1e-9, atol=1e-20)
    assert np.all(np.isnan(xy.fixes.d2_pose)) and np.all(np.isfinite(full.fixes.d2_pose))
    # Some fixes with a heading, some without: the full pose is tested at the first only.
    some = without_heading(fx, [0, 2, 3])
    mixed = check_run(dataclasses.replace(sim.log, fixes=some), params, start=spec)
    np.testing.assert_array_equal(mixed.fixes.pose_tested, some.known[1:, 2])
    tested = mixed.fixes.pose_tested
    np.testing.assert_allclose(mixed.fixes.d2_pose[tested], full.fixes.d2_pose[tested], rtol=1e-9)
    assert np.all(np.isnan(mixed.fixes.d2_pose[~tested]))


def test_a_fix_that_does_not_know_x_and_y_is_not_compared(params: RobotParams) -> None:
    fx = fixes([0.0, 3.0, 5.0, 7.0], [[0, 0, 0], [3, 0, 0], [5, 0, 0], [7, 0, 0]], sigma=1e-3)
    known = np.ones((4, 3), dtype=bool)
    known[1, 1] = False  # knows x and heading only
    known[3, 0] = False  # the last fix knows y and heading only
    partial = Fixes(fx.t_s, fx.pose, fx.cov, fx.has_cov, known=known)
    run = check_run(straight_log(params, partial), params)
    np.testing.assert_array_equal(run.fixes.t_s, [5.0])
    assert run.endpoint.t_s == 5.0  # the last fix compared
    assert any("2 reference fix(es) that do not know both x and y" in n for n in run.notes)
    known[1:, 0] = False
    nothing = Fixes(fx.t_s, fx.pose, fx.cov, fx.has_cov, known=known)
    with pytest.raises(LogFormatError, match="no reference fix after the first one that knows x"):
        check_run(straight_log(params, nothing), params)


def test_a_given_start_compares_every_fix(params: RobotParams) -> None:
    fx = fixes([0.0, 5.0], [[0, 0, 0], [5, 0, 0]], sigma=1e-3)
    spec = StartSpec(pose=(0.0, 0.0, 0.0), start_from=StartFrom.GIVEN)
    run = check_run(straight_log(params, fx), params, start=spec)
    np.testing.assert_array_equal(run.fixes.t_s, [0.0, 5.0])
    assert run.fixes.d2[0] == pytest.approx(0.0, abs=1e-12)  # the start is the first fix
    assert run.start.source.value == "given start pose"


def test_without_heading_the_xy_test_covers_95_percent(params: RobotParams) -> None:
    # 200 simulated runs whose fixes give x and y only, started at the true heading (0,
    # exact): the x-y ellipse holds the truth at the rate it promises.
    n = 200
    rng = np.random.default_rng(42)
    segments = parse_path("straight:1,spin:90,straight:1")
    spec = StartSpec(heading=0.0)
    inside = 0
    for _ in range(n):
        log = simulate_run(segments, params, rng, rate_hz=10.0).log
        run = check_run(dataclasses.replace(log, fixes=without_heading(log.fixes)), params,
                        start=spec)  # fmt: skip
        inside += run.inside
        assert run.endpoint.d2_pose is None
    lo, hi = stats.binom.interval(0.999, n, 0.95)
    assert lo <= inside <= hi, (inside, lo, hi)


# --- the same log twice ---------------------------------------------------------------------


def _counts_log(params: RobotParams) -> Log:
    """A simulated run with its counts as int64, as a CSV reader gives them."""
    rng = np.random.default_rng(43)
    log = simulate_run(parse_path("straight:1,arc:0.5:90"), params, rng, rate_hz=20).log
    enc = log.wheels
    assert isinstance(enc, EncoderSamples)
    ints = EncoderSamples(enc.t_s, enc.left.astype(np.int64), enc.right.astype(np.int64))
    return dataclasses.replace(log, wheels=ints)


def test_the_fingerprint_is_the_counts_and_fixes_in_any_form(params: RobotParams) -> None:
    log = _counts_log(params)
    enc = log.wheels
    assert isinstance(enc, EncoderSamples) and enc.left.dtype == np.int64
    base = log_fingerprint(log, params)
    # The same run as wheel angles in float64 (a JointState), seconds since the epoch,
    # a counter that does not start at zero, headings wrapped differently.
    per_rad = params.counts_per_revolution / (2 * math.pi)
    angles = EncoderSamples(
        enc.t_s + 1.7e9, (enc.left + 1000) / per_rad, enc.right / per_rad, unit=WheelUnit.RADIANS
    )
    fx = log.fixes
    pose = np.array(fx.pose)
    pose[:, 2] += 2 * math.pi
    moved = Fixes(fx.t_s + 1.7e9, pose, fx.cov, fx.has_cov)
    assert log_fingerprint(Log("copy", angles, moved), params) == base
    # One count more anywhere, a fix moved by a millimetre, another covariance: other runs.
    right = np.array(enc.right)
    right[len(right) // 2 :] += 1
    one_more = dataclasses.replace(enc, right=right)
    assert log_fingerprint(dataclasses.replace(log, wheels=one_more), params) != base
    pose = np.array(fx.pose)
    pose[-1, 0] += 1e-3
    other = Fixes(fx.t_s, pose, fx.cov, fx.has_cov)
    assert log_fingerprint(dataclasses.replace(log, fixes=other), params) != base
    other = Fixes(fx.t_s, fx.pose, fx.cov * 1.01, fx.has_cov)
    assert log_fingerprint(dataclasses.replace(log, fixes=other), params) != base
    assert log_fingerprint(dataclasses.replace(log, fixes=without_heading(fx)), params) != base


@pytest.mark.parametrize("form", ["counts", "track", "stream", "late", "thermal"])
def test_the_fingerprint_from_the_replays_reading_is_the_one_read_alone(
    params: RobotParams, form: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # check_run digests the count blocks its replay reads (no second reading): the same
    # digest as log_fingerprint reading the log alone, for counts held whole, an odometry
    # track (rebuilt into counts), a log read in many blocks and spooled (and one whose
    # run starts at a fix 2 s in, after several blocks), and params with another C_p
    # (the effects: the counts are the declared params').
    log, used = _counts_log(params), params
    if form == "late":
        fx = log.fixes
        log = dataclasses.replace(
            log, fixes=Fixes(fx.t_s + [2.0, 0.0], fx.pose, fx.cov, fx.has_cov)
        )
    if form == "track":
        counts = encoder_counts(log.wheels, params)
        poses = integrate(np.diff(counts.right), np.diff(counts.left), params.nominal,
                          params.counts_per_revolution)  # fmt: skip
        log = dataclasses.replace(log, wheels=OdometryTrack(counts.t_s, poses))
    if form in ("stream", "late"):
        monkeypatch.setattr(csvdir, "BLOCK_BYTES", 400)
        monkeypatch.setattr(spool, "HOLD_SAMPLES", 30)
        enc = log.wheels
        assert isinstance(enc, EncoderSamples)
        write_csv_log(tmp_path / "run", enc.t_s, enc.left, enc.right, log.fixes)
        log = read_log(tmp_path / "run")
        assert isinstance(log.wheels, WheelStream)
    elif form == "thermal":
        used = dataclasses.replace(params, thermal=Effect(10.0, np.array([2e-5, 2e-5, 8e-5])))
    effects = (EffectName.NORMAL, EffectName.THERMAL) if form == "thermal" else DEFAULT_EFFECTS
    run = check_run(log, used, effects=effects)
    assert run.fingerprint == log_fingerprint(log, used, run.integration)
    assert run.start.t_s == (2.0 if form == "late" else 0.0)
    if form not in ("track", "late"):  # a track's counts are rebuilt: the same to rounding
        assert run.fingerprint == log_fingerprint(_counts_log(params), params)


def test_copies_are_reported_and_counted_once(params: RobotParams) -> None:
    runs = simulated_set(params, params, 3, seed=44, path="straight:1")
    logs_again = [dataclasses.replace(runs[1], source="again", index=3),
                  dataclasses.replace(runs[0], source="twice", index=4)]  # fmt: skip
    result = summarize([*runs, *logs_again])
    assert [r.index for r in result.runs] == [0, 1, 2]
    assert [(c.source, c.index, c.same_as, c.same_as_index) for c in result.copies] == [
        ("again", 3, runs[1].source, 1),
        ("twice", 4, runs[0].source, 0),
    ]
    assert result.statistics == summarize(runs).statistics
    assert result.logs == 5 and result.verified == 5
    # The first in input order is the one counted, whatever order the runs come in.
    swapped = [dataclasses.replace(runs[1], index=5), dataclasses.replace(runs[1], index=1)]
    assert [c.index for c in summarize(swapped).copies] == [5]
    # A run without a fingerprint is never a copy.
    blank = [dataclasses.replace(r, fingerprint="") for r in (runs[0], runs[0])]
    assert summarize(blank).copies == ()
