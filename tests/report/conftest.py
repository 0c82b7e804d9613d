"""Verification results of simulated sets, shared by the report tests."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from odocov.log import Fixes
from odocov.replay import StartSpec
from odocov.simulate import parse_path, simulate_run
from odocov.verify import LogFailure, VerifyResult, check_run, summarize
from tests.vehicles import SEED_VEHICLE, scaled

PARAMS = SEED_VEHICLE


def make_result(
    runs: int,
    *,
    factor: float = 1.0,
    seed: int = 0,
    path: str = "straight:1,spin:90,straight:1",
    failures: tuple[LogFailure, ...] = (),
    fix_interval_s: float | None = None,
) -> VerifyResult:
    """``runs`` simulated runs checked with the declared uncertainty times ``factor``."""
    declared = scaled(PARAMS, factor)
    rng = np.random.default_rng(seed)
    segments = parse_path(path)
    checked = []
    for i in range(runs):
        log = simulate_run(segments, PARAMS, rng, rate_hz=10, fix_interval_s=fix_interval_s).log
        log = dataclasses.replace(log, source=f"logs/run_{i:03d}")
        checked.append(check_run(log, declared, track_points=100, index=i))
    return summarize(checked, failures)


@pytest.fixture(scope="session")
def single_result() -> VerifyResult:
    return make_result(1, seed=3)


@pytest.fixture(scope="session")
def passing_result() -> VerifyResult:
    """40 runs with the declared model (a few outside, as expected), one unreadable log."""
    return make_result(
        40,
        seed=4,
        fix_interval_s=2.0,
        failures=(LogFailure("logs/broken|run", "logs/broken|run: encoders.csv: line 3 bad", 40),),
    )


@pytest.fixture(scope="session")
def failing_result() -> VerifyResult:
    """30 runs checked with uncertainty declared five times too small."""
    return make_result(30, factor=0.2, seed=5)


@pytest.fixture(scope="session")
def large_result() -> VerifyResult:
    """1000 runs: plots must stay readable."""
    return make_result(1000, seed=6, path="straight:1")


@pytest.fixture(scope="session")
def mixed_result() -> VerifyResult:
    """Six runs, the first three with fixes that give x and y only (their start heading
    given), a seventh log that repeats the second, and an unreadable eighth."""
    rng = np.random.default_rng(8)
    segments = parse_path("straight:1,spin:90,straight:1")
    checked = []
    for i in range(6):
        log = simulate_run(segments, PARAMS, rng, rate_hz=10, fix_interval_s=2.0).log
        log = dataclasses.replace(log, source=f"logs/run_{i:03d}")
        start = None
        if i < 3:
            fx = log.fixes
            known = np.tile([True, True, False], (len(fx), 1))
            log = dataclasses.replace(log, fixes=Fixes(fx.t_s, fx.pose, fx.cov, fx.has_cov, known))
            start = StartSpec(heading=0.0)
        checked.append(check_run(log, PARAMS, track_points=100, index=i, start=start))
    checked.append(dataclasses.replace(checked[1], source="copies/run_001.mcap", index=6))
    failure = LogFailure("logs/broken", "logs/broken: encoders.csv: line 3 bad", 7)
    return summarize(checked, (failure,))
