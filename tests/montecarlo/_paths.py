"""Random wheel counts and parameter sets shared by the Monte Carlo tests."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: [RR, RL, b] of the paper's vehicle (Table I) and its encoders' n0.
NOMINAL = np.array([0.0898, 0.0898, 0.7543])
N0 = 4000.0


def wandering_counts(steps: int, seed: int, turn: float = 15.0) -> tuple[FloatArray, FloatArray]:
    """Whole counts of a drive that speeds up, slows down, reverses and turns both ways."""
    rng = np.random.default_rng(seed)
    base = 20.0 + np.cumsum(rng.normal(0.0, 1.0, steps)).clip(-40.0, 40.0)
    bend = turn * np.sin(np.arange(steps) / 200.0 * rng.uniform(0.5, 2.0))
    return np.round(base + bend), np.round(base - bend)


def parameter_sets(count: int, seed: int, relative_sigma: float) -> FloatArray:
    """(count, 3) [RR, RL, b] scattered around NOMINAL by ``relative_sigma``."""
    rng = np.random.default_rng(seed)
    return NOMINAL * (1.0 + relative_sigma * rng.standard_normal((count, 3)))


def travelled_m(n_right: FloatArray, n_left: FloatArray) -> float:
    """The distance the wheels roll, the scale of the position errors [m]."""
    return float(np.sum(np.abs(n_right) + np.abs(n_left)) * math.pi * NOMINAL[0] / N0)
