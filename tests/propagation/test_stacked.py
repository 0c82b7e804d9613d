"""Stacks of short runs: each run's numbers are those it has alone, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
import pytest

import odocov.propagation.stacked as stacked
from odocov.params import ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import BlockPropagation, Integration, Method, Propagation
from odocov.propagation.kinematics import chord_series_terms
from odocov.propagation.stacked import MAX_STEPS, StackedRun, propagate_stacked
from tests.vehicles import SEED_VEHICLE

FloatArray = npt.NDArray[np.float64]

MODELS = (
    ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
    ModelUncertainty(ModelForm.INCREMENT_SQUARED, xy=1e-5, heading=2e-6),
    ModelUncertainty(ModelForm.WHEEL, right=1e-5, left=3e-5),
)


def _runs(seed: int, count: int) -> list[StackedRun]:
    """Runs of every length class, straight to spinning (the series of the arc then
    take from none to all their terms, and the closed forms), with their own starts."""
    rng = np.random.default_rng(seed)
    runs = []
    for i in range(count):
        n = int(rng.choice([1, 2, 7, int(rng.integers(3, MAX_STEPS + 1)), MAX_STEPS]))
        base = float(rng.integers(-5, 80))
        turn = float(rng.choice([0.0, 0.5, 3.0, 40.0, 400.0, 3000.0]))
        n_right = np.round(base + rng.normal(0.0, 2.0, n) + turn * rng.standard_normal(n))
        n_left = np.round(base + rng.normal(0.0, 2.0, n))
        if i % 5 == 0:
            n_left = -n_right  # turning on the spot
        keep = np.unique(np.append(rng.integers(1, n + 1, int(rng.integers(0, 6))), n))
        spread = rng.normal(size=(3, 3)) * float(rng.choice([0.0, 1e-3]))
        counts = (n_right.astype(np.float64), n_left.astype(np.float64))
        start = (rng.normal(size=3) * 5.0, spread @ spread.T)
        runs.append(StackedRun(*counts, keep.astype(np.intp), *start))
    return runs


def _alone(run: StackedRun, params: RobotParams, scheme: Integration) -> Propagation:
    """The run propagated alone, fed in two pieces as a replay feeds its blocks."""
    prop = BlockPropagation(
        params, method=Method.SIGMA, integration=scheme, pose0=run.pose0, cov0=run.cov0
    )
    half = run.n_right.shape[0] // 2
    early = run.keep[run.keep <= half]
    prop.add(run.n_right[:half], run.n_left[:half], early)
    prop.add(run.n_right[half:], run.n_left[half:], run.keep[run.keep > half][:-1])
    return prop.finish(run.keep[-1:])


def _assert_same(got: Propagation, want: Propagation) -> None:
    """Every field equal, arrays bit for bit (signs of zeros too)."""
    for field in dataclasses.fields(want):
        a, b = getattr(got, field.name), getattr(want, field.name)
        if isinstance(b, np.ndarray):
            assert a.shape == b.shape, field.name
            assert a.tobytes() == b.tobytes(), field.name
            assert not a.flags.writeable
        else:
            assert a == b, field.name


@pytest.mark.parametrize("scheme", list(Integration))
@pytest.mark.parametrize("model", MODELS, ids=lambda m: m.form.value)
def test_a_stack_gives_each_run_its_numbers_alone(
    scheme: Integration, model: ModelUncertainty
) -> None:
    params = SEED_VEHICLE.with_uncertainty(sigma=(2e-4, 3e-4, 5e-4), model=model)
    runs = _runs(7, 40)
    got = propagate_stacked(runs, params, scheme)
    assert len(got) == len(runs)
    for run, prop in zip(runs, got, strict=True):
        _assert_same(prop, _alone(run, params, scheme))


def test_correlated_parameters_and_many_small_stacks(monkeypatch: pytest.MonkeyPatch) -> None:
    correlation = np.array([[1.0, 0.6, -0.3], [0.6, 1.0, 0.2], [-0.3, 0.2, 1.0]])
    params = SEED_VEHICLE.with_uncertainty(correlation=correlation)
    runs = _runs(11, 30)
    whole = propagate_stacked(runs, params, Integration.ARC)
    monkeypatch.setattr(stacked, "STACK_STEPS", 2 * MAX_STEPS)  # two or three runs a stack
    for run, prop, small in zip(
        runs, whole, propagate_stacked(runs, params, Integration.ARC), strict=True
    ):
        _assert_same(small, prop)
        _assert_same(prop, _alone(run, params, Integration.ARC))


def test_a_run_does_not_depend_on_its_neighbours() -> None:
    """Runs beside one that spins (whose series take every term, where most take a few),
    in either order: the same numbers as alone. (The terms seldom change a bit: of these
    runs' numbers, one does when the stack ignores them.)"""
    params = SEED_VEHICLE.with_uncertainty(sigma=(2e-4, 3e-4, 5e-4), model=MODELS[0])
    runs = _runs(7, 40)
    spin = np.round(np.linspace(-3000.0, 3000.0, MAX_STEPS))
    wild = StackedRun(spin, -spin, np.arange(1, MAX_STEPS + 1), np.zeros(3), np.eye(3))
    assert chord_series_terms(1e-4) != chord_series_terms(0.2)  # different terms alone
    alone = [propagate_stacked([run], params, Integration.ARC)[0] for run in runs]
    after = propagate_stacked([wild, *runs], params, Integration.ARC)[1:]
    before = propagate_stacked([*runs[::-1], wild], params, Integration.ARC)[-2::-1]
    for one, a, b in zip(alone, after, before, strict=True):
        _assert_same(a, one)
        _assert_same(b, one)


def test_stacked_runs_are_checked() -> None:
    one = np.ones(3)
    with pytest.raises(ValueError, match="steps"):
        StackedRun(np.zeros(0), np.zeros(0), np.array([1]), np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="steps"):
        long = np.ones(MAX_STEPS + 1)
        StackedRun(long, long, np.array([1]), np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="steps"):
        StackedRun(one, np.ones(2), np.array([1]), np.zeros(3), np.eye(3))
    for keep in ([], [0, 3], [2, 2], [3, 1], [4]):
        with pytest.raises(ValueError, match="keeps"):
            StackedRun(one, one, np.array(keep, dtype=np.intp), np.zeros(3), np.eye(3))
    assert propagate_stacked([], SEED_VEHICLE, Integration.ARC) == []
