"""odocov.joint and the same-robot test of odocov.verify: one vehicle's runs stacked.

Known answers first (the transition Phi(l, k) against a numerical derivative of dead
reckoning, the block layout, the Woodbury identity against the dense matrix), then the
stacked statistic on simulated runs: chi-square with the right degrees of freedom when
the within-run and cross-run covariances are right, and visibly not when they are left
out; tolerances from the number of runs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import pytest
from scipy import stats

from odocov.joint import (
    RunBlock,
    cov_root,
    fix_cross_covariance,
    known_rows,
    run_block,
    stacked_chi2,
    stacked_test,
    transition,
)
from odocov.log import Fixes, Log
from odocov.params import ModelUncertainty, RobotParams
from odocov.propagation import Integration, Method, propagate
from odocov.propagation.kinematics import dead_reckon
from odocov.simulate import parse_path, simulate_run
from odocov.stats import chi2_sf
from odocov.verify import (
    Consistency,
    RunCheck,
    Verdict,
    check_run,
    same_robot_statistics,
    summarize,
    with_same_robot,
)
from tests.vehicles import SEED_VEHICLE

FloatArray = npt.NDArray[np.float64]


def _random_spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> FloatArray:
    a = rng.standard_normal((n, n))
    return np.asarray(scale * (a @ a.T + n * np.eye(n)), dtype=np.float64)


# --- the transition and the cross covariance: known answers ------------------------------


def test_transition_is_the_derivative_of_dead_reckoning_by_the_earlier_pose() -> None:
    # Phi(l, k) = d X_l / d X_k along the same counts (every F_j = I + v_j e3^T).
    params = SEED_VEHICLE
    rng = np.random.default_rng(3)
    n_r = rng.uniform(20.0, 60.0, 300)
    n_l = rng.uniform(20.0, 60.0, 300)
    k, end = 100, 260
    nominal = params.nominal
    n0 = params.counts_per_revolution
    poses = dead_reckon(n_r, n_l, nominal, n0, at=np.arange(301))[0]
    h = 1e-6
    numeric = np.empty((3, 3))
    for axis in range(3):
        step = np.zeros(3)
        step[axis] = h
        ends = [
            dead_reckon(n_r[k:end], n_l[k:end], nominal, n0, pose0=poses[k] + sign * step)[0, 0]
            for sign in (1.0, -1.0)
        ]
        numeric[:, axis] = (ends[0] - ends[1]) / (2 * h)
    phi = transition(poses[k, :2], poses[end, :2])
    np.testing.assert_allclose(numeric, phi, atol=1e-6)
    assert phi[2, 2] == 1.0 and phi[0, 0] == 1.0 and phi[0, 1] == 0.0


def test_cross_covariance_blocks_are_phi_p_below_and_transposed_above() -> None:
    rng = np.random.default_rng(4)
    xy = rng.standard_normal((4, 2))
    p = np.stack([_random_spd(rng, 3) for _ in range(4)])
    w = fix_cross_covariance(xy, p)
    np.testing.assert_array_equal(w, w.T)
    for row in range(4):
        for col in range(4):
            block = w[3 * row : 3 * row + 3, 3 * col : 3 * col + 3]
            if row >= col:
                expected = transition(xy[col], xy[row]) @ p[col]
            else:
                expected = (transition(xy[row], xy[col]) @ p[row]).T
            np.testing.assert_allclose(block, expected, rtol=1e-14, atol=1e-14)


def test_cross_covariance_of_model_noise_against_propagation() -> None:
    # The random part at fix l is Phi(l, k) P_k Phi(l, k)^T plus what is added after k:
    # propagate from fix k with C_0 = P_k and no model term gives Phi P_k Phi^T, and
    # Cov(w_l, w_k) = Phi(l, k) P_k is the same product without the right factor.
    params = SEED_VEHICLE
    rng = np.random.default_rng(5)
    n_r, n_l = rng.uniform(10.0, 50.0, 200), rng.uniform(10.0, 50.0, 200)
    at = propagate(n_r, n_l, params, at=[80, 200])
    assert at.random_cov is not None
    quiet = params.with_uncertainty(sigma=np.zeros(3), model=type(params.model)(params.model.form))
    carried = propagate(n_r[80:], n_l[80:], quiet, pose0=at.pose[0], cov0=at.random_cov[0])
    assert carried.random_cov is not None
    phi = transition(at.pose[0, :2], at.pose[1, :2])
    np.testing.assert_allclose(
        carried.random_cov[0], phi @ at.random_cov[0] @ phi.T, rtol=1e-9, atol=1e-18
    )


def test_run_block_keeps_the_known_axes_in_order() -> None:
    rng = np.random.default_rng(6)
    xy = rng.standard_normal((2, 2))
    p = np.stack([_random_spd(rng, 3) for _ in range(2)])
    own = np.stack([np.eye(3) * 1e-3, np.eye(3) * 2e-3])
    a = rng.standard_normal((2, 3, 3))
    e = rng.standard_normal((2, 3))
    known = np.array([[True, True, True], [True, True, False]])
    e[1, 2] = math.nan  # an unknown heading is NaN and must not matter
    block = run_block(xy, e, a, p, own, known)
    rows = known_rows(known)
    np.testing.assert_array_equal(rows, [0, 1, 2, 3, 4])
    full = fix_cross_covariance(xy, p) + np.kron(np.diag([1e-3, 2e-3]), np.eye(3))
    np.testing.assert_allclose(block.cov, full[np.ix_(rows, rows)], rtol=1e-14)
    np.testing.assert_array_equal(block.residual, e.reshape(-1)[rows])
    np.testing.assert_array_equal(block.sensitivity, a.reshape(6, 3)[rows])


# --- the stacked statistic: known answers ------------------------------------------------


def _dense(blocks: list[RunBlock], cov: FloatArray) -> tuple[float, float]:
    n = sum(b.size for b in blocks)
    sigma = np.zeros((n, n))
    at = 0
    for b in blocks:
        sigma[at : at + b.size, at : at + b.size] = b.cov
        at += b.size
    a = np.concatenate([b.sensitivity for b in blocks])
    sigma += a @ cov @ a.T
    e = np.concatenate([b.residual for b in blocks])
    return float(e @ np.linalg.solve(sigma, e)), float(np.linalg.slogdet(sigma)[1])


@pytest.mark.parametrize("rank", [3, 2, 0])
def test_woodbury_equals_the_dense_stacked_matrix(rank: int) -> None:
    rng = np.random.default_rng(7 + rank)
    blocks = [
        RunBlock(rng.standard_normal(n), rng.standard_normal((n, 3)), _random_spd(rng, n))
        for n in (2, 3, 2, 6, 3)
    ]
    g = rng.standard_normal((3, rank))
    cov = g @ g.T  # rank 0: no shared error at all
    d2, dof = stacked_chi2(blocks, cov)
    expected, _ = _dense(blocks, cov)
    assert dof == 16
    assert d2 == pytest.approx(expected, rel=1e-10)
    from odocov.joint import batches, woodbury

    w = woodbury(batches(blocks), cov_root(cov))
    assert w is not None
    assert w.logdet == pytest.approx(_dense(blocks, cov)[1], rel=1e-10)
    # The pieces of each run against its own block; V_i^-1 made only when asked for.
    assert "v_inv" not in vars(w)
    groups = batches(blocks)
    for (r, sens, v), v_inv, v_inv_r, u in zip(groups, w.v_inv, w.v_inv_r, w.u, strict=True):
        np.testing.assert_allclose(v_inv, np.linalg.inv(v), rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(v_inv, np.swapaxes(v_inv, 1, 2))
        np.testing.assert_allclose(v_inv_r, np.linalg.solve(v, r[..., None])[..., 0], rtol=1e-9)
        np.testing.assert_allclose(
            u, np.linalg.inv(v) @ sens @ cov_root(cov), rtol=1e-8, atol=1e-12
        )
    assert w.v_inv is w.v_inv  # made once


def test_sigma_loadings_take_the_place_of_the_first_order_shared_part() -> None:
    # Sigma = blockdiag(V_i) + U U^T with the sigma points' nine loadings U_i; a first-order
    # block among them brings A_i S (S the symmetric root of C_p), zeros for the rest.
    rng = np.random.default_rng(10)
    g = rng.standard_normal((3, 3))
    cov = g @ g.T
    values, vectors = np.linalg.eigh(cov)
    root = (vectors * np.sqrt(values)) @ vectors.T
    blocks = [
        RunBlock(rng.standard_normal(n), rng.standard_normal((n, 3)), _random_spd(rng, n),
                 rng.standard_normal((n, 9)))
        for n in (2, 3, 2, 6)
    ]  # fmt: skip
    first = RunBlock(rng.standard_normal(3), rng.standard_normal((3, 3)), _random_spd(rng, 3))
    blocks.append(first)
    u = np.concatenate(
        [b.loadings for b in blocks[:-1]]
        + [np.hstack((first.sensitivity @ root, np.zeros((3, 6))))]
    )
    n = u.shape[0]
    sigma = u @ u.T
    at = 0
    for b in blocks:
        sigma[at : at + b.size, at : at + b.size] += b.cov
        at += b.size
    e = np.concatenate([b.residual for b in blocks])
    d2, dof = stacked_chi2(blocks, cov)
    assert dof == n
    assert d2 == pytest.approx(float(e @ np.linalg.solve(sigma, e)), rel=1e-10)
    # the sensitivities of the loaded blocks play no part
    moved = [RunBlock(b.residual, 5.0 * b.sensitivity, b.cov, b.loadings) for b in blocks[:-1]]
    assert stacked_chi2([*moved, first], cov)[0] == pytest.approx(d2, rel=1e-12)


def test_one_run_is_its_own_test() -> None:
    rng = np.random.default_rng(9)
    v = _random_spd(rng, 2, 1e-6)
    a = rng.standard_normal((2, 3)) * 1e-2
    cov = np.diag([4e-8, 4e-8, 2.5e-7])
    e = rng.standard_normal(2) * 1e-3
    d2, dof = stacked_chi2([RunBlock(e, a, v)], cov)
    assert dof == 2
    assert d2 == pytest.approx(float(e @ np.linalg.solve(v + a @ cov @ a.T, e)), rel=1e-12)


def test_a_singular_block_uses_the_rank_of_the_stacked_matrix() -> None:
    # A run whose own covariance is zero: only the shared error spans its innovations.
    a = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    cov = np.diag([1.0, 0.0, 0.0])
    inside = [RunBlock(np.array([2.0, 0.0]), a, np.zeros((2, 2)))]
    d2, dof = stacked_chi2(inside, cov)
    assert d2 == pytest.approx(4.0)
    assert dof == 1
    outside = [RunBlock(np.array([2.0, 1e-3]), a, np.zeros((2, 2)))]
    assert stacked_chi2(outside, cov)[0] == math.inf


def test_stacked_test_p_value_and_bounds() -> None:
    block = RunBlock(np.array([3.0, 0.0]), np.zeros((2, 3)), np.eye(2))
    test = stacked_test([block], np.zeros((3, 3)), alpha=0.05)
    assert test.d2 == pytest.approx(9.0)
    assert (test.dof, test.runs) == (2, 1)
    assert test.p_value == pytest.approx(math.exp(-4.5), rel=1e-12)
    assert test.rejected
    assert test.lower == pytest.approx(stats.chi2.ppf(0.025, 2), rel=1e-10)
    assert test.upper == pytest.approx(stats.chi2.ppf(0.975, 2), rel=1e-10)


def test_chi2_sf_keeps_the_far_tail() -> None:
    for dof in (1, 2, 7, 60, 2000):
        for x in (0.5 * dof, dof, 3.0 * dof + 40.0):
            assert chi2_sf(x, dof) == pytest.approx(stats.chi2.sf(x, dof), rel=1e-10)
    assert chi2_sf(400.0, 2) == pytest.approx(math.exp(-200.0), rel=1e-10)  # 1 - cdf is 0
    assert chi2_sf(0.0, 3) == 1.0 and chi2_sf(math.inf, 3) == 0.0


# --- the stacked statistic on simulated runs ---------------------------------------------


def _vehicle_logs(
    params: RobotParams,
    rng: np.random.Generator,
    runs: int,
    path: str,
    fix_interval_s: float | None = None,
) -> list[Log]:
    """``runs`` logs of one vehicle whose true parameters are drawn once from the prior."""
    truth = rng.multivariate_normal(params.nominal, params.cov_params)
    segments = parse_path(path)
    return [
        simulate_run(
            segments, params, rng, rate_hz=10.0, true_parameters=truth,
            fix_interval_s=fix_interval_s,
        ).log
        for _ in range(runs)
    ]  # fmt: skip


def _one_vehicle(
    params: RobotParams,
    rng: np.random.Generator,
    runs: int,
    path: str,
    fix_interval_s: float | None = None,
) -> list[RunCheck]:
    """The runs of :func:`_vehicle_logs`, checked with ``params``."""
    logs = _vehicle_logs(params, rng, runs, path, fix_interval_s)
    return [check_run(log, params, index=i) for i, log in enumerate(logs)]


def test_every_fix_of_a_run_stacked_is_chi2_with_the_cross_fix_covariance() -> None:
    # Independent runs (each its own parameter draw), fixes every 2 s: a run's stacked
    # innovations with Cov(w_l, w_k) = Phi(l, k) P_k are chi2 with 3 K dof (their sum over
    # runs, and their distribution by a KS test). Leaving out the lever arm of Phi (taking
    # Cov(w_l, w_k) = P_k) puts the same runs far off, so the test can tell.
    params = SEED_VEHICLE
    rng = np.random.default_rng(21)
    runs = 300
    d2, no_lever = [], []
    for _ in range(runs):
        run = _one_vehicle(params, rng, 1, "straight:2,arc:1:90,fb:1", fix_interval_s=2.0)[0]
        same = same_robot_statistics([run], params.cov_params)
        d2.append(same.every_fix.d2)
        assert same.every_fix.dof == 3 * len(run.fixes)
        f = run.fixes
        assert f.sensitivity is not None and f.random_cov is not None
        own = (
            f.cov_odo
            + f.cov_fix
            - f.sensitivity @ params.cov_params @ np.swapaxes(f.sensitivity, 1, 2)
            - f.random_cov
        )
        wrong = run_block(np.zeros_like(f.odometry[:, :2]), f.innovation, f.sensitivity,
                          f.random_cov, own, np.ones((len(f), 3), dtype=bool))  # fmt: skip
        no_lever.append(stacked_chi2([wrong], params.cov_params)[0])
    dof = 3 * len(run.fixes)
    assert len(run.fixes) >= 8
    lo, hi = stats.chi2.ppf(0.0005, dof * runs), stats.chi2.ppf(0.9995, dof * runs)
    assert lo <= float(np.sum(d2)) <= hi, float(np.sum(d2)) / runs
    assert stats.kstest(d2, stats.chi2(dof).cdf).pvalue > 0.001
    assert not lo <= float(np.sum(no_lever)) <= hi, float(np.sum(no_lever)) / runs


def test_one_vehicle_runs_are_chi2_with_2r_dof_and_reject_at_alpha() -> None:
    # Vehicles with their parameters drawn from the prior, R runs each: the stacked
    # endpoint statistic is chi2(2 R), so it rejects at alpha = 0.05 for 5 % of the vehicles
    # (binomial band). The runs of one vehicle are not independent: the number of runs
    # outside per vehicle is far more spread than Binomial(R, 0.05), which the set
    # statistics assume (a dispersion test).
    params = SEED_VEHICLE
    rng = np.random.default_rng(22)
    vehicles, runs = 150, 8
    stacked_d2, rejected, outside = [], 0, []
    for _ in range(vehicles):
        result = with_same_robot(
            summarize(_one_vehicle(params, rng, runs, "straight:2,arc:1:90,straight:2")), params
        )
        assert result.same_robot is not None and result.statistics is not None
        stacked_d2.append(result.same_robot.endpoints.d2)
        assert result.same_robot.endpoints.dof == 2 * runs
        rejected += result.same_robot.endpoints.rejected
        outside.append(result.statistics.outside)
    total = float(np.sum(stacked_d2))
    dof = 2 * runs * vehicles
    assert stats.chi2.ppf(0.0005, dof) <= total <= stats.chi2.ppf(0.9995, dof), total / dof
    lo, hi = stats.binom.interval(0.999, vehicles, 0.05)
    assert lo <= rejected <= hi, rejected
    counts = np.array(outside, dtype=float)
    dispersion = float(np.sum((counts - runs * 0.05) ** 2) / (runs * 0.05 * 0.95))
    assert dispersion > stats.chi2.ppf(0.9995, vehicles), dispersion / vehicles


def test_one_vehicle_with_second_order_effects_shares_them_across_its_runs() -> None:
    # Twenty runs a vehicle on a path whose two opposite arcs cancel much of the first-order
    # effect (first order holds about 93 % of the sigma-point distribution): the stacked
    # endpoint statistic is chi2(2 R) when the sigma points' second-order part is shared by
    # the runs, as their parameter error is. Kept in each run's own block instead (as
    # C_eps - A C_p A^T beside the shared first order) it is far too small (about 0.86 of
    # the degrees of freedom on these runs), and rejects almost no vehicle.
    params = SEED_VEHICLE
    rng = np.random.default_rng(30)
    vehicles, runs = 150, 20
    path = "straight:3,arc:1:90,straight:2,arc:1:-90,straight:2"
    shared, own_block, rejected = [], [], 0
    for _ in range(vehicles):
        checks = _one_vehicle(params, rng, runs, path)
        test = same_robot_statistics(checks, params.cov_params).endpoints
        shared.append(test.d2)
        rejected += test.rejected
        blocks = []
        for run in checks:
            f = run.fixes
            assert f.sensitivity is not None and f.random_cov is not None
            a, p = f.sensitivity[-1:], f.random_cov[-1:]
            rest = f.cov_odo[-1:] + f.cov_fix[-1:] - a @ params.cov_params @ np.swapaxes(a, 1, 2)
            blocks.append(run_block(f.odometry[-1:, :2], f.innovation[-1:], a, p, rest - p,
                                    np.array([[True, True, False]])))  # fmt: skip
        own_block.append(stacked_chi2(blocks, params.cov_params)[0])
    dof = 2 * runs * vehicles
    lo, hi = stats.chi2.ppf(0.0005, dof), stats.chi2.ppf(0.9995, dof)
    assert lo <= float(np.sum(shared)) <= hi, float(np.sum(shared)) / dof
    low, high = stats.binom.interval(0.999, vehicles, 0.05)
    assert low <= rejected <= high, rejected
    assert float(np.sum(own_block)) < lo, float(np.sum(own_block)) / dof


def test_the_verdict_with_same_robot_is_the_stacked_test() -> None:
    params = SEED_VEHICLE
    rng = np.random.default_rng(23)
    truth = params.nominal + 1.5 * params.sigma * np.array([1.0, -1.0, 1.0])
    segments = parse_path("straight:2,arc:1:90,straight:2")
    logs = [
        simulate_run(segments, params, rng, rate_hz=10.0, true_parameters=truth).log
        for _ in range(6)
    ]
    result = summarize([check_run(log, params, index=i) for i, log in enumerate(logs)])
    assert result.same_robot is None
    same = with_same_robot(result, params)
    assert same.same_robot is not None
    assert same.verdict is same.same_robot.verdict
    assert same.statistics == result.statistics  # the independent-runs statistics stay
    # A declared uncertainty five times too small fails the stacked test (the vehicle is
    # 1.5 sigma off in each parameter, 7.5 declared sigma).
    optimistic = params.with_uncertainty(sigma=params.sigma / 5)
    again = summarize([check_run(log, optimistic, index=i) for i, log in enumerate(logs)])
    failed = with_same_robot(again, optimistic)
    assert failed.verdict is Verdict.FAIL
    assert failed.same_robot is not None
    assert failed.same_robot.consistency is Consistency.OVERCONFIDENT
    assert "one vehicle" in failed.reasons[0]


def test_same_robot_needs_the_sensitivities() -> None:
    params = SEED_VEHICLE
    rng = np.random.default_rng(24)
    log = simulate_run(parse_path("straight:1"), params, rng, rate_hz=10.0).log
    run = check_run(log, params, Method.PAPER)
    assert run.fixes.sensitivity is None
    with pytest.raises(ValueError, match="exact or sigma"):
        same_robot_statistics([run], params.cov_params)


def test_unknown_headings_drop_out_of_the_stacked_tests() -> None:
    params = SEED_VEHICLE
    rng = np.random.default_rng(25)
    sim = simulate_run(parse_path("straight:2,spin:90,straight:1"), params, rng, rate_hz=10.0,
                       fix_interval_s=3.0)  # fmt: skip
    f = sim.log.fixes
    known = np.ones((len(f), 3), dtype=bool)
    known[1:, 2] = False  # GPS-like fixes after the start: no heading
    log = Log("gps", sim.log.wheels, Fixes(f.t_s, f.pose, f.cov, f.has_cov, known))
    run = check_run(log, params)
    same = same_robot_statistics([run], params.cov_params)
    assert same.endpoints.dof == 2
    assert same.endpoints_pose.dof == 2
    assert same.every_fix.dof == 2 * len(run.fixes)
    assert math.isfinite(same.every_fix.d2)


def test_sigma_method_stacks_too() -> None:
    params = SEED_VEHICLE
    rng = np.random.default_rng(26)
    runs = [
        check_run(simulate_run(parse_path("square:1"), params, rng, rate_hz=10.0).log, params,
                  Method.SIGMA, index=i)
        for i in range(3)
    ]  # fmt: skip
    result = with_same_robot(
        summarize(runs, method=Method.SIGMA, integration=Integration.ARC), params
    )
    assert result.same_robot is not None
    assert result.same_robot.endpoints.dof == 6
    assert math.isfinite(result.same_robot.endpoints.d2)


@pytest.mark.parametrize("method", [Method.SIGMA, Method.EXACT])
def test_one_run_alone_is_tested_as_its_own_ellipse_tests_it(method: Method) -> None:
    # The stacked model of one run's endpoint is the run's own covariance C_odo + C_fix:
    # for sigma points their C_eps = U U^T, not A C_p A^T with a remainder beside it.
    params = SEED_VEHICLE
    rng = np.random.default_rng(27)
    log = simulate_run(parse_path("straight:2,arc:1:90,spin:-120,fb:2"), params, rng,
                       rate_hz=10.0).log  # fmt: skip
    run = check_run(log, params, method)
    same = same_robot_statistics([run], params.cov_params)
    assert same.endpoints.d2 == pytest.approx(run.endpoint.d2, rel=1e-9)
    assert same.endpoints_pose.d2 == pytest.approx(run.endpoint.d2_pose, rel=1e-9)


def test_sigma_run_blocks_stay_positive_however_many_fixes() -> None:
    # A fix every 0.5 s with the seed's 0.5 mm fixes: the sigma points' C_eps differs from
    # the analytic A C_p A^T by far more than C_fix (its first-order part comes from
    # differences, which see the third-order terms), so a run block that kept
    # C_eps - A C_p A^T at each fix was indefinite and the every-fix test infinite. The
    # blocks hold only the random part and C_fix: positive definite, and the statistic
    # finite and near the exact method's on the same runs.
    from odocov.verify import _run_block

    params = SEED_VEHICLE
    rng = np.random.default_rng(28)
    logs = _vehicle_logs(params, rng, 4, "straight:3,arc:1:90,straight:2,arc:1:-90,straight:2",
                         fix_interval_s=0.5)  # fmt: skip
    tests = {}
    for method in (Method.SIGMA, Method.EXACT):
        runs = [check_run(log, params, method, index=i) for i, log in enumerate(logs)]
        for run in runs:
            cov = _run_block(run, slice(None), 3).cov
            assert np.linalg.eigvalsh(cov)[0] > 0.0
        tests[method] = same_robot_statistics(runs, params.cov_params).every_fix
    sigma, exact = tests[Method.SIGMA], tests[Method.EXACT]
    assert sigma.dof == exact.dof == 3 * sum(len(r.fixes) for r in runs)
    assert sigma.dof > 300
    assert math.isfinite(sigma.d2)
    assert sigma.d2 == pytest.approx(exact.d2, rel=0.05)


def test_every_fix_of_precise_dense_fixes_is_chi2_with_the_sigma_loadings() -> None:
    # A fix every 0.5 s (68 a run, 204 innovations), 0.5 mm fixes and no model noise: the
    # test then sees the parameter part alone, against C_fix. With the sigma points'
    # loadings the stacked statistic of independent runs is chi2 (sum and KS); first
    # order is far off (about 1.5 times the degrees of freedom). Encoders of 100 times the
    # seed's resolution, so that the rounding of the counts to whole counts, which the
    # model does not carry, stays below the fixes' error.
    params = dataclasses.replace(
        SEED_VEHICLE.with_uncertainty(model=ModelUncertainty(form=SEED_VEHICLE.model.form)),
        counts_per_revolution=100 * SEED_VEHICLE.counts_per_revolution,
    )
    rng = np.random.default_rng(29)
    path = parse_path("straight:3,arc:1:90,straight:2,arc:1:-90,straight:2")
    runs = 300
    d2: dict[Method, list[float]] = {Method.SIGMA: [], Method.EXACT: []}
    for _ in range(runs):
        log = simulate_run(path, params, rng, rate_hz=10.0, fix_interval_s=0.5).log
        for method, values in d2.items():
            test = same_robot_statistics([check_run(log, params, method)], params.cov_params)
            values.append(test.every_fix.d2)
    dof = test.every_fix.dof
    assert dof == 204
    lo, hi = stats.chi2.ppf(0.0005, dof * runs), stats.chi2.ppf(0.9995, dof * runs)
    total = float(np.sum(d2[Method.SIGMA]))
    assert lo <= total <= hi, total / (dof * runs)
    assert stats.kstest(d2[Method.SIGMA], stats.chi2(dof).cdf).pvalue > 0.001
    assert float(np.sum(d2[Method.EXACT])) > 1.3 * hi
