"""odocov.umbmark: the square runs of Borenstein & Feng's UMBmark and their corrections.

Known answers on noise-free simulated vehicles: a wheelbase error alone (type A) must
come back as E_b = b_true / b_nominal with E_d = 1, unequal wheel radii alone (type B)
as E_d = RR / RL with E_b near 1 -- which also pins the signs of the paper's formulas in
odocov's frame (x along the start heading, y to its left). Then the detection of squares.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from odocov.params import ModelUncertainty, RobotParams
from odocov.propagation.kinematics import dead_reckon
from odocov.simulate import parse_path, simulate_run
from odocov.umbmark import SquareRun, square_run, umbmark
from tests.vehicles import SEED_VEHICLE

#: The paper's vehicle without model noise, so that the squares show the systematic error only.
QUIET = SEED_VEHICLE.with_uncertainty(model=ModelUncertainty(form=SEED_VEHICLE.model.form))


def _square(
    spec: str, truth: npt.ArrayLike, start: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> SquareRun | None:
    """A noise-free square of the vehicle ``truth`` judged with QUIET's nominal geometry."""
    rng = np.random.default_rng(0)
    sim = simulate_run(
        parse_path(spec), QUIET, rng, true_parameters=truth, model_noise=False,
        reference_sigma=(0.0, 0.0, 0.0), start_pose=start,
    )  # fmt: skip
    counts = sim.encoders
    n_r, n_l = np.diff(counts.right.astype(float)), np.diff(counts.left.astype(float))
    end = dead_reckon(n_r, n_l, QUIET.nominal, QUIET.counts_per_revolution, pose0=start)[0, 0]
    return square_run("sim", n_r, n_l, start, end, sim.log.fixes.pose[-1], QUIET)


def _both_ways(truth: npt.ArrayLike, side: float = 4.0) -> list[SquareRun]:
    squares = [_square(f"square:{side:g}:{d}", truth) for d in ("cw", "ccw")]
    assert all(s is not None for s in squares)
    return [s for s in squares if s is not None]


def test_a_wheelbase_error_is_type_a() -> None:
    truth = QUIET.nominal + np.array([0.0, 0.0, 1e-3])
    summary = umbmark(_both_ways(truth), QUIET)
    assert summary is not None and summary.e_b is not None and summary.e_d is not None
    assert summary.e_b == pytest.approx(truth[2] / QUIET.wheelbase_m, abs=2e-5)
    assert summary.e_d == pytest.approx(1.0, abs=1e-9)
    # Type A: the x errors of both directions agree, the y errors are opposite.
    assert summary.centre_cw is not None and summary.centre_ccw is not None
    assert summary.centre_cw[0] == pytest.approx(summary.centre_ccw[0], rel=1e-6)
    assert summary.centre_cw[1] == pytest.approx(-summary.centre_ccw[1], rel=1e-6)
    # From y the same alpha (the paper's cross-check).
    assert summary.alpha_y_rad == pytest.approx(summary.alpha_rad, rel=0.02)
    assert summary.nominal is not None
    assert summary.nominal[2] == pytest.approx(truth[2], abs=2e-5)


def test_unequal_radii_are_type_b() -> None:
    truth = QUIET.nominal + np.array([1e-4, -1e-4, 0.0])
    summary = umbmark(_both_ways(truth), QUIET)
    assert summary is not None and summary.e_d is not None and summary.e_b is not None
    assert summary.e_d == pytest.approx(truth[0] / truth[1], abs=5e-6)
    # The spins translate the centre a little when the radii differ: E_b stays within
    # 2e-4 of 1 for these 4 m squares.
    assert summary.e_b == pytest.approx(1.0, abs=2e-4)
    assert summary.beta_rad is not None and summary.beta_rad > 0.0  # right wheel larger: left
    assert summary.beta_y_rad == pytest.approx(summary.beta_rad, rel=0.01)
    assert summary.nominal is not None
    np.testing.assert_allclose(summary.nominal[:2], truth[:2], atol=1e-7)
    assert summary.e_max_syst_m > 0.05  # tens of millimetres after 16 m


def test_the_start_heading_does_not_matter() -> None:
    truth = QUIET.nominal + np.array([1e-4, -0.5e-4, 8e-4])
    base = umbmark(_both_ways(truth), QUIET)
    turned = [_square(f"square:4:{d}", truth, start=(3.0, -2.0, 2.2)) for d in ("cw", "ccw")]
    assert all(s is not None for s in turned)
    again = umbmark([s for s in turned if s is not None], QUIET)
    assert base is not None and again is not None
    assert again.e_d == pytest.approx(base.e_d, rel=1e-9)
    assert again.e_b == pytest.approx(base.e_b, rel=1e-9)


def test_one_direction_gives_centres_but_no_corrections() -> None:
    square = _square("square:2:ccw", QUIET.nominal + np.array([0.0, 0.0, 5e-4]))
    assert square is not None and not square.clockwise
    assert square.side_m == pytest.approx(2.0, rel=1e-3)
    summary = umbmark([square], QUIET)
    assert summary is not None
    assert summary.centre_cw is None and summary.centre_ccw is not None
    assert summary.e_d is None and summary.e_b is None and summary.nominal is None
    assert summary.e_max_syst_m == pytest.approx(math.hypot(*square.error))
    assert umbmark([], QUIET) is None


@pytest.mark.parametrize(
    "spec", ["fb:2", "straight:2,arc:1:90,straight:2", "square:2:ccw,straight:1", "spin:360"]
)
def test_other_paths_are_not_squares(spec: str) -> None:
    assert _square(spec, QUIET.nominal) is None


def test_a_square_of_the_other_params_is_still_a_square() -> None:
    # A few tenths of a per cent of geometry do not stop a square from being one.
    other: RobotParams = QUIET.with_nominal(QUIET.nominal * np.array([1.002, 0.998, 1.003]))
    rng = np.random.default_rng(1)
    sim = simulate_run(parse_path("square:2:cw"), QUIET, rng, model_noise=False)
    counts = sim.encoders
    n_r, n_l = np.diff(counts.right.astype(float)), np.diff(counts.left.astype(float))
    end = dead_reckon(n_r, n_l, other.nominal, other.counts_per_revolution)[0, 0]
    square = square_run("sim", n_r, n_l, np.zeros(3), end, sim.log.fixes.pose[-1], other)
    assert square is not None and square.clockwise
