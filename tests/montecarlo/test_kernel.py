"""The re-integration kernels against the direct re-integration, ``dead_reckon``.

Each run's pose must equal its direct re-integration to 1e-12 of the distance
travelled (the series adds no statistical approximation), in every scheme, for
intermediate steps, start-pose errors and parameter errors from tiny to large.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from odocov.montecarlo.kernel import (
    SERIES_TOLERANCE,
    RunPath,
    direct_deviations,
    make_plan,
    series_deviations,
)
from odocov.propagation.kinematics import Integration, dead_reckon
from tests.montecarlo._paths import N0, NOMINAL, parameter_sets, travelled_m, wandering_counts

FloatArray = npt.NDArray[np.float64]

POSE0 = np.array([0.5, -1.0, 3.0])


def _reference(
    scheme: Integration,
    nr: FloatArray,
    nl: FloatArray,
    rows: FloatArray,
    index: npt.NDArray[np.intp],
    start: FloatArray | None = None,
) -> FloatArray:
    """Each run dead-reckoned on its own (dead_reckon), minus the nominal run."""
    nominal = dead_reckon(nr, nl, NOMINAL, N0, integration=scheme, pose0=POSE0, at=index)[0]
    out = []
    for i, row in enumerate(rows):
        pose0 = POSE0 if start is None else POSE0 + start[i]
        out.append(dead_reckon(nr, nl, row, N0, integration=scheme, pose0=pose0, at=index)[0])
    return np.asarray(np.array(out) - nominal)


@pytest.mark.parametrize("scheme", list(Integration))
@pytest.mark.parametrize(
    ("steps", "seed", "relative_sigma"),
    [(931, 1, 2e-3), (3000, 2, 2e-3), (60, 3, 2e-2), (400, 4, 5e-2)],
    ids=["curve-sized", "long", "large-errors", "very-large-errors"],
)
def test_series_equals_direct_re_integration(
    scheme: Integration, steps: int, seed: int, relative_sigma: float
) -> None:
    nr, nl = wandering_counts(steps, seed)
    rows = parameter_sets(40, seed, relative_sigma)
    index = np.array([0, 1, steps // 3, steps // 2, steps])
    path = RunPath.of(nr, nl, NOMINAL, N0, scheme, heading0=float(POSE0[2]))
    got = series_deviations(path, make_plan(path, index), rows, None, index)
    want = _reference(scheme, nr, nl, rows, index)
    scale = travelled_m(nr, nl)
    np.testing.assert_allclose(got[:, :, :2], want[:, :, :2], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(got[:, :, 2], want[:, :, 2], rtol=0, atol=1e-12 * scale)
    # ...and the direct kernel is the same re-integration
    direct = direct_deviations(path, rows, None, index)
    np.testing.assert_allclose(direct, want, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("scheme", list(Integration))
def test_start_pose_errors_turn_the_whole_run(scheme: Integration) -> None:
    nr, nl = wandering_counts(700, 9)
    rows = parameter_sets(12, 9, 2e-3)
    start = np.random.default_rng(9).normal(0.0, 1.0, (12, 3)) * [1e-2, 1e-2, 0.3]
    index = np.array([0, 100, 700])
    path = RunPath.of(nr, nl, NOMINAL, N0, scheme, heading0=float(POSE0[2]))
    want = _reference(scheme, nr, nl, rows, index, start)
    scale = travelled_m(nr, nl)
    got = series_deviations(path, make_plan(path, index), rows, start, index)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(
        direct_deviations(path, rows, start, index), want, atol=1e-12 * scale
    )


def test_a_parameter_error_beyond_the_series_falls_back_to_direct() -> None:
    # 9 % parameter errors over steps of several wheel turns: one step alone needs more
    # than the series' highest degree, so the chunk is dead-reckoned step by step.
    nr, nl = wandering_counts(50, 5, turn=10.0)
    nr, nl = 400.0 * nr, 400.0 * nl
    rows = NOMINAL * np.array([[1.09, 0.91, 0.92], [1.0, 1.0, 1.0]])
    index = np.array([50])
    path = RunPath.of(nr, nl, NOMINAL, N0, Integration.ARC, heading0=float(POSE0[2]))
    plan = make_plan(path, index)
    x = (rows[:, 0] / rows[:, 2]) - NOMINAL[0] / NOMINAL[2]
    y = (rows[:, 1] / rows[:, 2]) - NOMINAL[1] / NOMINAL[2]
    assert plan.blocks(float(np.abs(x).max()), float(np.abs(y).max())) is None
    got = series_deviations(path, plan, rows, None, index)
    want = _reference(Integration.ARC, nr, nl, rows, index)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * travelled_m(nr, nl))


def test_the_nominal_run_deviates_by_nothing() -> None:
    nr, nl = wandering_counts(500, 6)
    path = RunPath.of(nr, nl, NOMINAL, N0, Integration.ARC)
    index = np.array([0, 250, 500])
    got = series_deviations(path, make_plan(path, index), NOMINAL[None, :], None, index)
    np.testing.assert_allclose(got, 0.0, atol=1e-15 * travelled_m(nr, nl))


def test_splitting_the_runs_into_chunks_changes_nothing_but_rounding() -> None:
    # A chunk's blocks depend on its largest parameter error; the poses may not.
    nr, nl = wandering_counts(2000, 7)
    rows = parameter_sets(300, 7, 3e-3)
    index = np.array([1000, 2000])
    path = RunPath.of(nr, nl, NOMINAL, N0, Integration.ARC)
    plan = make_plan(path, index)
    whole = series_deviations(path, plan, rows, None, index)
    small = np.concatenate([series_deviations(path, plan, rows[i : i + 7], None, index)
                            for i in range(0, 300, 7)])  # fmt: skip
    np.testing.assert_allclose(small, whole, rtol=0, atol=1e-14 * travelled_m(nr, nl))


def test_the_series_is_cut_below_rounding() -> None:
    assert SERIES_TOLERANCE <= 2.0**-52
