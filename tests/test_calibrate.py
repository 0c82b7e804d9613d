"""odocov.calibrate: model variances by maximum likelihood, RR, RL and b by least squares.

Known answers first: the random part is linear in the model variances (the basis
matrices reproduce a propagation with any variances), the score and the Fisher
information of the stacked likelihood against the dense formulas and finite
differences, the words for directions of the parameters. Then simulated vehicles with
known truth: the parameters recovered within their reported uncertainty, the cases the
runs cannot determine detected, fixes without heading used for what they know, the
model variances' intervals holding the truth at their rate over repeated seeds, and a
calibration on some runs holding on other runs. Tolerances come from the number of
repetitions (binomial and chi-square bands at 99.9 %).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from scipy import stats

from odocov.calibrate import (
    CalibrationError,
    Fit,
    _linearise,
    _Linearised,
    _Stacked,
    calibrate,
    describe_direction,
    prepare_run,
)
from odocov.errors import LogFormatError, OdocovError
from odocov.joint import cov_root, fix_cross_covariance
from odocov.log import Fixes, Log
from odocov.params import ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import Integration, Method, propagate
from odocov.replay import StartSpec
from odocov.simulate import parse_path, simulate_run
from odocov.verify import check_run, summarize, with_same_robot
from tests.vehicles import SEED_VEHICLE

FloatArray = npt.NDArray[np.float64]

#: Start headings of the paper's calibration runs ("three initial attitudes").
HEADINGS = (0.0, 2.1, 4.2)


def _logs(
    params: RobotParams,
    rng: np.random.Generator,
    specs: list[str],
    truth: npt.ArrayLike,
    *,
    fix_interval_s: float | None = None,
    headings: tuple[float, ...] = (0.0,),
) -> list[Log]:
    """One vehicle (true [RR, RL, b] = ``truth``) driving every path at every start heading."""
    return [
        simulate_run(
            parse_path(spec), params, rng, rate_hz=10.0, true_parameters=truth,
            start_pose=(0.0, 0.0, h), fix_interval_s=fix_interval_s,
        ).log
        for spec in specs
        for h in headings
    ]  # fmt: skip


def _logs_at_random_headings(
    params: RobotParams, rng: np.random.Generator, specs: list[str], truth: npt.ArrayLike
) -> list[Log]:
    """One vehicle (true [RR, RL, b] = ``truth``) driving every path, each from a start
    heading drawn uniformly (before the run's own draws)."""
    return [
        simulate_run(
            parse_path(spec), params, rng, rate_hz=10.0, true_parameters=truth,
            start_pose=(0.0, 0.0, rng.uniform(0.0, 2.0 * math.pi)),
        ).log
        for spec in specs
    ]  # fmt: skip


# --- known answers -------------------------------------------------------------------------


@pytest.mark.parametrize("form", list(ModelForm))
def test_the_random_part_is_linear_in_the_model_variances(form: ModelForm) -> None:
    # P_{k+1} = F P_k F^T + Q_k with Q_k linear in the variances: the basis matrices of unit
    # variances, scaled and added to the start's, give the propagation with any variances,
    # and across fixes Cov(w_l, w_k) = Phi(l, k) P_k.
    rng = np.random.default_rng(1)
    params = SEED_VEHICLE.with_uncertainty(model=ModelUncertainty(form=form))
    log = simulate_run(
        parse_path("straight:2,arc:1:90,spin:-45"), SEED_VEHICLE, rng, rate_hz=10.0,
        fix_interval_s=4.0,
    ).log  # fmt: skip
    run = prepare_run(log, params)
    lin = _linearise(run, params, form, Integration.ARC)
    values = (3e-6, 7e-7)
    keys = ("right", "left") if form is ModelForm.WHEEL else ("xy", "heading")
    model = ModelUncertainty(form=form, **dict(zip(keys, values, strict=True)))
    prop = propagate(
        run.series.n_right, run.series.n_left, params.with_uncertainty(model=model),
        pose0=run.start.pose, cov0=run.start.cov, at=run.series.marks,
    )  # fmt: skip
    assert prop.random_cov is not None
    expected = fix_cross_covariance(prop.pose[:, :2], prop.random_cov)
    for k, c in enumerate(run.fix_cov):
        expected[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] += c
    got = lin.fixed + values[0] * lin.bases[0] + values[1] * lin.bases[1]
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(lin.pose, prop.pose, rtol=1e-12)


def _synthetic(rng: np.random.Generator, sizes: tuple[int, ...]) -> list[_Linearised]:
    runs = []
    for n in sizes:
        g = rng.standard_normal((n, n))
        bases = []
        for _ in range(2):
            h = rng.standard_normal((n, 2))
            bases.append(h @ h.T)
        runs.append(
            _Linearised(
                pose=np.zeros((1, 3)),
                sensitivity=np.zeros((1, 3, 3)),
                innovation=rng.standard_normal(n),
                rows_sensitivity=rng.standard_normal((n, 3)),
                fixed=g @ g.T + n * np.eye(n),
                bases=np.stack(bases),
            )
        )
    return runs


def _dense_sigma(
    runs: list[_Linearised], theta: FloatArray, cov: FloatArray
) -> tuple[FloatArray, list[FloatArray], FloatArray]:
    n = sum(r.innovation.shape[0] for r in runs)
    sigma = np.zeros((n, n))
    s = [np.zeros((n, n)), np.zeros((n, n))]
    at = 0
    for r in runs:
        m = r.innovation.shape[0]
        block = slice(at, at + m)
        sigma[block, block] = r.fixed + theta[0] * r.bases[0] + theta[1] * r.bases[1]
        for j in range(2):
            s[j][block, block] = r.bases[j]
        at += m
    a = np.concatenate([r.rows_sensitivity for r in runs])
    sigma += a @ cov @ a.T
    return sigma, s, np.concatenate([r.innovation for r in runs])


@pytest.mark.parametrize("rank", [3, 1, 0])
def test_score_and_information_against_the_dense_formulas(rank: int) -> None:
    rng = np.random.default_rng(2 + rank)
    runs = _synthetic(rng, (3, 2, 3, 5))
    g = rng.standard_normal((3, rank))
    cov = g @ g.T
    stacked = _Stacked(runs, np.zeros(3), cov_root(cov))
    theta = np.array([0.7, 1.3])
    ll, grad, info = stacked.score(theta)
    sigma, s, e = _dense_sigma(runs, theta, cov)
    inv = np.linalg.inv(sigma)
    alpha = inv @ e
    expected_ll = -0.5 * (e @ alpha + np.linalg.slogdet(sigma)[1] + e.size * math.log(2 * math.pi))
    assert ll == pytest.approx(expected_ll, rel=1e-10)
    for j in range(2):
        assert grad[j] == pytest.approx(
            -0.5 * np.trace(inv @ s[j]) + 0.5 * alpha @ s[j] @ alpha, rel=1e-8
        )
        for k in range(2):
            assert info[j, k] == pytest.approx(0.5 * np.trace(inv @ s[j] @ inv @ s[k]), rel=1e-8)
    # And the gradient is the slope of the likelihood.
    h = 1e-6
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        slope = (stacked.log_likelihood(theta + step) - stacked.log_likelihood(theta - step)) / (
            2 * h
        )
        assert grad[j] == pytest.approx(slope, rel=1e-5)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ((0.0898, 0.0898, 0.7543), "the overall scale (RR, RL and b in proportion)"),
        ((-1.0, 1.0, 0.0), "the wheel-radius ratio RR/RL"),
        ((0.0, 0.0, 2.0), "the wheelbase b"),
        ((1.0, 1.0, 0.0), "the mean wheel radius (RR and RL together)"),
        ((0.0898, 0.0, -0.7543), "0.71 dRR/RR - 0.71 db/b"),
    ],
)
def test_directions_in_words(change: tuple[float, float, float], words: str) -> None:
    assert describe_direction(change, SEED_VEHICLE.nominal) == words


# --- simulated vehicles: what the runs determine -------------------------------------------


def test_forward_and_back_runs_determine_no_parameter() -> None:
    # Driven back exactly as it went out, the vehicle returns to its start for any radii
    # and wheelbase: endpoint fixes carry no information on them, all three keep the prior.
    params = SEED_VEHICLE
    rng = np.random.default_rng(10)
    logs = _logs(params, rng, ["fb:2", "fb:4", "fb:6"], params.nominal + params.sigma)
    cal = calibrate(logs, params, fit=Fit.KINEMATICS)
    k = cal.kinematics
    assert k is not None
    assert len(k.not_identified) == 3
    np.testing.assert_allclose(k.nominal, params.nominal, rtol=1e-12)
    np.testing.assert_allclose(k.cov, params.cov_params, rtol=1e-9, atol=1e-18)
    assert cal.params.model == params.model  # --fit kinematics keeps the model


def test_closed_squares_cannot_fix_the_overall_scale() -> None:
    params = SEED_VEHICLE
    rng = np.random.default_rng(11)
    truth = params.nominal + params.sigma * np.array([1.0, -1.0, 1.0])
    logs = _logs(params, rng, ["square:2:cw", "square:2:ccw"] * 2, truth)
    k = calibrate(logs, params, fit=Fit.KINEMATICS).kinematics
    assert k is not None
    assert [d.description for d in k.not_identified] == [
        "the overall scale (RR, RL and b in proportion)"
    ]
    # The combination it stands for keeps its prior: w^T p with w = C0^-1 (L u) has the
    # prior's variance u^T u = 1 before and after, and the prior's mean.
    weak = k.not_identified[0]
    w = np.linalg.solve(params.cov_params, weak.change)
    assert w @ params.cov_params @ w == pytest.approx(1.0, rel=1e-9)
    assert w @ k.cov @ w == pytest.approx(1.0, rel=1e-9)
    assert w @ k.nominal == pytest.approx(w @ params.nominal, rel=1e-12)
    assert weak.variance_ratio == 1.0 and weak.information < 0.01


def test_straight_runs_cannot_fix_the_wheelbase_and_a_fix_midway_fixes_the_scale() -> None:
    params = SEED_VEHICLE
    rng = np.random.default_rng(12)
    truth = params.nominal + params.sigma * np.array([1.0, 0.5, 1.0])
    straight = calibrate(_logs(params, rng, ["straight:3"] * 3, truth), params, fit=Fit.KINEMATICS)
    assert straight.kinematics is not None
    assert [d.description for d in straight.kinematics.not_identified] == ["the wheelbase b"]
    # Forward and back with a fix at the far end: the scale is seen on the way out.
    out_and_back = _logs(params, rng, ["fb:3"] * 3, truth, fix_interval_s=10.0)
    k = calibrate(out_and_back, params, fit=Fit.KINEMATICS).kinematics
    assert k is not None
    assert [d.description for d in k.not_identified] == ["the wheelbase b"]


def test_fixes_without_heading_are_used_for_their_position() -> None:
    # GPS-like fixes after the start (no heading): two innovations a fix, and the squares'
    # positions still determine the wheelbase and the radius ratio.
    params = SEED_VEHICLE
    rng = np.random.default_rng(13)
    truth = params.nominal + params.sigma * np.array([1.0, -1.0, 1.5])
    logs = []
    for log in _logs(params, rng, ["square:2:cw", "square:2:ccw"] * 2, truth):
        f = log.fixes
        known = np.ones((len(f), 3), dtype=bool)
        known[1:, 2] = False
        logs.append(Log(log.source, log.wheels, Fixes(f.t_s, f.pose, f.cov, f.has_cov, known)))
    cal = calibrate(logs, params, fit=Fit.KINEMATICS)
    assert cal.observations == 2 * len(logs)
    k = cal.kinematics
    assert k is not None
    assert [d.description for d in k.not_identified] == [
        "the overall scale (RR, RL and b in proportion)"
    ]
    ratio = (k.nominal[0] / k.nominal[1]) / (truth[0] / truth[1])
    assert abs(ratio - 1.0) < 4.0 * k.sigma[0] / k.nominal[0]
    assert k.sigma[0] < 0.5 * params.sigma[0]


def test_a_first_fix_without_heading_starts_with_the_given_heading() -> None:
    # Every fix without heading, the first too: the run cannot start without a heading,
    # and with the nominal one given (StartSpec, the --start-heading flag, with the fixes'
    # heading variance) it calibrates as when the first fix knows it: the start headings
    # differ by the fixes' heading noise only (0.1 mrad), which moves the fit by less than
    # a hundredth of its uncertainty.
    params = SEED_VEHICLE
    rng = np.random.default_rng(17)
    truth = params.nominal + params.sigma * np.array([1.0, -1.0, 1.5])
    logs, headless = [], []
    for log in _logs(params, rng, ["square:2:cw", "square:2:ccw"] * 2, truth):
        f = log.fixes
        known = np.ones((len(f), 3), dtype=bool)
        known[1:, 2] = False
        logs.append(Log(log.source, log.wheels, Fixes(f.t_s, f.pose, f.cov, f.has_cov, known)))
        known = known.copy()
        known[0, 2] = False
        pose = f.pose.copy()
        pose[:, 2] = np.nan
        headless.append(Log(log.source, log.wheels, Fixes(f.t_s, pose, f.cov, f.has_cov, known)))
    with pytest.raises(OdocovError, match="heading"):
        calibrate(headless, params, fit=Fit.KINEMATICS)
    start = StartSpec(heading=0.0, variances=(0.0, 0.0, float(logs[0].fixes.cov[0, 2, 2])))
    given = calibrate(headless, params, fit=Fit.KINEMATICS, start=start).kinematics
    known_start = calibrate(logs, params, fit=Fit.KINEMATICS).kinematics
    assert given is not None and known_start is not None
    assert np.all(np.abs(given.nominal - known_start.nominal) < 0.01 * known_start.sigma)
    np.testing.assert_allclose(given.sigma, known_start.sigma, rtol=1e-3)


def test_a_log_without_later_fixes_cannot_be_calibrated_on() -> None:
    params = SEED_VEHICLE
    rng = np.random.default_rng(14)
    log = simulate_run(parse_path("straight:1"), params, rng, rate_hz=10.0).log
    f = log.fixes
    one = Log("one fix", log.wheels, Fixes(f.t_s[:1], f.pose[:1], f.cov[:1], f.has_cov[:1]))
    with pytest.raises(LogFormatError, match="one fix: no reference fix after the first"):
        calibrate([one], params)
    with pytest.raises(CalibrationError, match="--method paper"):
        calibrate([log], params, method=Method.PAPER)
    with pytest.raises(CalibrationError, match="at least one run"):
        calibrate([], params)


# --- simulated vehicles: recovering the truth -----------------------------------------------

#: The calibration runs of the parameter tests: UMBmark squares both ways and straights.
KINEMATIC_RUNS = ["square:2:cw"] * 3 + ["square:2:ccw"] * 3 + ["straight:4"] * 4


def _kinematics_over_vehicles(vehicles: int, seed: int) -> tuple[FloatArray, FloatArray]:
    """Vehicles drawn from the prior, each calibrated on KINEMATIC_RUNS: per vehicle the
    Mahalanobis d2 of the fit's error against its covariance, and its error in sigmas."""
    params = SEED_VEHICLE
    rng = np.random.default_rng(seed)
    d2, z = [], []
    for _ in range(vehicles):
        truth = rng.multivariate_normal(params.nominal, params.cov_params)
        logs = _logs_at_random_headings(params, rng, KINEMATIC_RUNS, truth)
        k = calibrate(logs, params, fit=Fit.KINEMATICS).kinematics
        assert k is not None and k.converged and not k.not_identified
        error = k.nominal - truth
        d2.append(float(error @ np.linalg.solve(k.cov, error)))
        z.append(error / k.sigma)
    return np.array(d2), np.array(z)


def _assert_chi2_3(d2: FloatArray) -> None:
    n = d2.shape[0]
    inside = int(np.count_nonzero(d2 <= stats.chi2.ppf(0.95, 3)))
    lo, hi = stats.binom.interval(0.999, n, 0.95)
    assert lo <= inside <= hi, f"{inside} of {n} inside, 99.9 % band [{lo}, {hi}]"
    total = float(np.sum(d2))
    assert stats.chi2.ppf(0.0005, 3 * n) <= total <= stats.chi2.ppf(0.9995, 3 * n), total / n


def test_parameters_are_recovered_within_their_reported_uncertainty() -> None:
    # Vehicles whose radii and wheelbase differ from the nominal ones as the prior says:
    # the fit's error against its own covariance is chi2 with 3 dof. (1000 vehicles with
    # seed 31 passed the same checks too; at 4 to 5 minutes they are not run by default.)
    d2, z = _kinematics_over_vehicles(100, seed=30)
    _assert_chi2_3(d2)
    assert np.all(np.abs(np.mean(z, axis=0)) < 3.3 / math.sqrt(z.shape[0]) * np.std(z, axis=0))


def test_a_vehicle_off_nominal_is_pulled_towards_the_prior_as_the_posterior_says() -> None:
    # A fixed vehicle 2 sigma off in each parameter: the fit moves most of the way, and what
    # is left is the shrinkage towards the prior that the posterior itself predicts,
    # C_post C0^-1 (p0 - truth) on average over seeds (the means agree within their errors).
    params = SEED_VEHICLE
    rng = np.random.default_rng(32)
    truth = params.nominal + 2.0 * params.sigma * np.array([1.0, -1.0, 1.0])
    vehicles = 40
    left, predicted = [], []
    for _ in range(vehicles):
        logs = _logs_at_random_headings(params, rng, KINEMATIC_RUNS, truth)
        k = calibrate(logs, params, fit=Fit.KINEMATICS).kinematics
        assert k is not None
        left.append(k.nominal - truth)
        predicted.append(k.cov @ np.linalg.solve(params.cov_params, params.nominal - truth))
    left_a, predicted_a = np.array(left), np.array(predicted)
    se = np.std(left_a, axis=0) / math.sqrt(vehicles)
    np.testing.assert_array_less(np.abs(np.mean(left_a - predicted_a, axis=0)), 3.5 * se)
    # Most of the offset is gone (the radius ratio and the turn are well determined).
    assert np.all(np.abs(np.mean(left_a, axis=0)) < 0.6 * np.abs(params.nominal - truth))


def _model_coverage(
    params: RobotParams, calibrations: int, repeats: int, seed: int
) -> tuple[npt.NDArray[np.int_], FloatArray]:
    """The paper's calibration (forward-and-back runs of 2, 4, 6 and 8 m at three start
    headings, ``repeats`` times each) on vehicles drawn from the prior: how often each model
    variance's interval holds the true value, and the estimates."""
    rng = np.random.default_rng(seed)
    truth = np.array([getattr(params.model, key) for key in ("xy", "heading")])
    if params.model.form is ModelForm.WHEEL:
        truth = np.array([params.model.right, params.model.left])
    hits = np.zeros(2, dtype=int)
    values = []
    for _ in range(calibrations):
        vehicle = rng.multivariate_normal(params.nominal, params.cov_params)
        specs = [f"fb:{length}" for length in (2, 4, 6, 8)] * repeats
        cal = calibrate(_logs(params, rng, specs, vehicle, headings=HEADINGS), params,
                        fit=Fit.MODEL)  # fmt: skip
        assert cal.model is not None and cal.model.converged
        est = cal.model.estimates
        hits += [e.lower <= t <= e.upper for e, t in zip(est, truth, strict=True)]
        values.append([e.value for e in est])
    return hits, np.array(values)


@pytest.mark.parametrize(
    "model",
    [
        ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
        ModelUncertainty(ModelForm.WHEEL, right=2e-6, left=1e-6),
    ],
    ids=["increment", "wheel"],
)
def test_model_variances_are_recovered_within_their_intervals(model: ModelUncertainty) -> None:
    # 80 calibrations of the paper's 12 runs: each 95 % interval holds the truth in the
    # binomial band. (Profile-likelihood intervals are asymptotic: with 12 runs they held
    # 93.4 % and 93.9 % of 1000 calibrations, with 36 runs 94.2 % and 95.8 % of 600; 1000
    # calibrations of 36 runs with seed 41 lay in the 99.9 % band, in 13 minutes, which is
    # why they are not run by default.)
    params = SEED_VEHICLE.with_uncertainty(model=model)
    n = 80
    hits, values = _model_coverage(params, n, repeats=1, seed=40)
    lo, _ = stats.binom.interval(0.999, n, 0.95)
    assert np.all(hits >= lo), (hits, lo)
    truth = np.array([model.xy, model.heading]) if model.xy else np.array([model.right, model.left])
    # The estimates scatter around the truth (their mean within 3.3 standard errors).
    se = np.std(values, axis=0) / math.sqrt(n)
    np.testing.assert_array_less(np.abs(np.mean(values, axis=0) - truth), 3.3 * se)


# --- held-out runs ------------------------------------------------------------------------

#: Calibration runs of the held-out test: the paper's forward-and-back runs, UMBmark squares
#: both ways and straights.
CALIBRATION_RUNS = [f"fb:{length}" for length in (2, 4, 6, 8)] + [
    "square:2:cw", "square:2:ccw", "square:2:cw", "square:2:ccw", "straight:4", "straight:4",
]  # fmt: skip
#: The other runs: the paper's 90 degree curve.
HELD_OUT = "straight:2,arc:1:90,straight:2"


def test_a_calibration_holds_on_other_runs_of_the_vehicle() -> None:
    # Vehicles drawn from the prior, each calibrated (model and parameters) on 30 runs and
    # verified with the result on 8 other runs: the stacked test of the other runs rejects
    # for about alpha of the vehicles, and their endpoints lie inside their 95 % ellipses
    # at about 95 % (runs of one vehicle are correlated, so the band comes from the spread
    # of the vehicles' own rates). With 10 runs the estimated model variances are too
    # uncertain for that: 91.6 % inside and 21 % rejected over 100 vehicles
    # (benchmarks/calibration_heldout.py), which is what the README says.
    params = SEED_VEHICLE
    rng = np.random.default_rng(50)
    vehicles, other = 40, 8
    rejected, rates = 0, []
    for _ in range(vehicles):
        truth = rng.multivariate_normal(params.nominal, params.cov_params)
        calibration = _logs_at_random_headings(params, rng, CALIBRATION_RUNS * 3, truth)
        out = calibrate(calibration, params).params
        checks = [
            check_run(
                simulate_run(parse_path(HELD_OUT), params, rng, rate_hz=10.0,
                             true_parameters=truth).log,
                out,
                index=i,
            )
            for i in range(other)
        ]  # fmt: skip
        result = with_same_robot(summarize(checks), out)
        assert result.same_robot is not None and result.statistics is not None
        rejected += result.same_robot.endpoints.rejected
        rates.append(result.statistics.inside_rate)
    _, hi = stats.binom.interval(0.999, vehicles, 0.05)
    assert rejected <= hi, rejected
    mean = float(np.mean(rates))
    se = float(np.std(rates, ddof=1)) / math.sqrt(vehicles)
    assert abs(mean - 0.95) <= 3.3 * max(se, 0.05 / math.sqrt(vehicles * other)), (mean, se)
