"""The simulator: paths, truth, quantisation, and that its truth follows the declared model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from odocov.params import ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import Method
from odocov.replay import replay
from odocov.simulate import (
    PathSpecError,
    Segment,
    arc,
    parse_path,
    simulate_run,
    square,
    straight,
)

SEED = RobotParams(4000, 0.0898, 0.0898, 0.7543, 2e-4, 2e-4, 5e-4)


def test_parse_path_forms() -> None:
    rng = np.random.default_rng(0)
    assert parse_path("straight:2") == [Segment(2.0, 0.0)]
    assert parse_path("fb:3") == [Segment(3.0, 0.0), Segment(-3.0, 0.0)]
    assert parse_path("arc:1:90") == [Segment(math.pi / 2, math.pi / 2)]
    assert parse_path("arc:2:-45") == [Segment(2 * math.pi / 4, -math.pi / 4)]
    assert parse_path("spin:180") == [Segment(0.0, math.pi)]
    assert parse_path("square:1:cw") == square(1.0, counter_clockwise=False)
    assert len(parse_path("square:1")) == 8
    assert len(parse_path("random:5", rng)) == 5
    assert parse_path(" straight:2 , arc:1:90 ,straight:2") == [
        straight(2.0), arc(1.0, math.pi / 2), straight(2.0)
    ]  # fmt: skip


@pytest.mark.parametrize(
    "spec", ["", "straight", "straight:x", "arc:1", "circle:2", "square:1:up", "random:2", "fb:inf"]
)
def test_parse_path_errors(spec: str) -> None:
    with pytest.raises(PathSpecError, match="straight:L"):
        parse_path(spec)


@pytest.mark.parametrize(
    ("spec", "end"),
    [
        ("straight:2", (2.0, 0.0, 0.0)),
        ("fb:2", (0.0, 0.0, 0.0)),
        ("straight:2,arc:1:90,straight:2", (3.0, 3.0, math.pi / 2)),
        ("spin:90,straight:1", (0.0, 1.0, math.pi / 2)),
        ("square:1:ccw", (0.0, 0.0, 2 * math.pi)),
        ("square:1:cw", (0.0, 0.0, -2 * math.pi)),
    ],
)
def test_noise_free_run_ends_where_the_path_says(spec: str, end: tuple[float, ...]) -> None:
    run = simulate_run(
        parse_path(spec), SEED, np.random.default_rng(1), draw_parameters=False,
        model_noise=False, reference_sigma=(0.0, 0.0, 0.0),
    )  # fmt: skip
    np.testing.assert_allclose(run.truth_pose[-1], end, atol=1e-9)
    np.testing.assert_allclose(run.true_parameters, SEED.nominal)
    # Odometry from the whole counts differs from the truth by the quantisation (half a
    # count per wheel: 0.07 mm of travel) and, on curves, by eq. 1's Euler integration:
    # each step of ds and turn dtheta is off by about ds * dtheta / 2 sideways.
    result = replay(run.log, SEED)
    count_m = 2 * math.pi * SEED.right_wheel_radius_m / SEED.counts_per_revolution
    assert result.end.pose[0][2] == pytest.approx(end[2], abs=2 * count_m / SEED.wheelbase_m)
    ds = 0.3 / 50.0
    euler_m = ds * 0.5 / 50.0 / 2 * result.steps  # ds * dtheta/2 per step, at most
    error = np.linalg.norm(result.end.pose[0][:2] - end[:2])
    assert error <= count_m + euler_m
    if spec in ("straight:2", "fb:2"):
        assert error <= count_m


def test_encoders_are_whole_counts_and_times_follow_the_rate() -> None:
    run = simulate_run(parse_path("arc:1:90"), SEED, np.random.default_rng(2), rate_hz=20.0)
    enc = run.encoders
    assert run.log.wheels is enc
    assert np.all(enc.left == np.round(enc.left))
    assert np.all(enc.right == np.round(enc.right))
    np.testing.assert_allclose(np.diff(enc.t_s), 0.05)
    assert run.log.fixes.t_s[0] == 0.0
    assert run.log.fixes.t_s[-1] == pytest.approx(enc.t_s[-1])


def test_fixes_along_the_path_and_reference_noise() -> None:
    sigma = (0.5e-3, 0.5e-3, math.radians(47 / 3600) / 2)
    run = simulate_run(parse_path("straight:3"), SEED, np.random.default_rng(3), fix_interval_s=1.0)
    fixes = run.log.fixes
    assert fixes.t_s[0] == 0.0 and fixes.t_s[-1] == pytest.approx(10.0)
    np.testing.assert_allclose(np.diff(fixes.t_s), 1.0)
    np.testing.assert_allclose(fixes.cov[0], np.diag(np.square(sigma)))
    assert np.all(fixes.has_cov)


def test_reproducible_from_the_seed() -> None:
    a = simulate_run(parse_path("square:1"), SEED, np.random.default_rng(42))
    b = simulate_run(parse_path("square:1"), SEED, np.random.default_rng(42))
    np.testing.assert_array_equal(a.encoders.right, b.encoders.right)
    np.testing.assert_array_equal(a.truth_pose, b.truth_pose)
    np.testing.assert_array_equal(a.log.fixes.pose, b.log.fixes.pose)


def test_true_parameters_follow_the_declared_distribution() -> None:
    corr = np.array([[1.0, 0.8, 0.0], [0.8, 1.0, 0.0], [0.0, 0.0, 1.0]])
    params = SEED.with_uncertainty(correlation=corr)
    rng = np.random.default_rng(5)
    n = 2000
    draws = np.array(
        [simulate_run([straight(0.01)], params, rng).true_parameters for _ in range(n)]
    )
    # Mean within 4 standard errors, covariance entries within 4 standard errors.
    se_mean = params.sigma / math.sqrt(n)
    assert np.all(np.abs(draws.mean(axis=0) - params.nominal) < 4 * se_mean)
    c = params.cov_params
    se_cov = np.sqrt((np.outer(np.diag(c), np.diag(c)) + c**2) / (n - 1))
    assert np.all(np.abs(np.cov(draws.T) - c) < 4 * se_cov)


@pytest.mark.parametrize(
    "model",
    [
        ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
        ModelUncertainty(ModelForm.WHEEL, right=1e-6, left=1e-6),
    ],
    ids=["increment", "wheel"],
)
def test_exact_method_covers_the_simulated_truth(model: ModelUncertainty) -> None:
    # Truth drawn from the declared model: the 95 % x-y ellipse of the exact method must
    # hold the reference endpoint in 95 % of the runs. With n runs the inside count is
    # Binomial(n, 0.95); accept the central 99.9 % interval.
    params = SEED.with_uncertainty(model=model)
    rng = np.random.default_rng(2007)
    n = 150
    segments = parse_path("straight:2,arc:1:90,straight:2")
    inside = 0
    for _ in range(n):
        run = simulate_run(segments, params, rng, rate_hz=20.0)
        result = replay(run.log, params, Method.EXACT)
        e = run.log.fixes.pose[-1, :2] - result.end.pose[0, :2]
        c = result.end.cov[0, :2, :2] + run.log.fixes.cov[-1, :2, :2]
        inside += float(e @ np.linalg.solve(c, e)) <= stats.chi2.ppf(0.95, 2)
    lo, hi = stats.binom.interval(0.999, n, 0.95)
    assert lo <= inside <= hi
