"""The test vehicle, read from ``sample_logs/robot.toml``, and a helper shared by the tests."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from odocov.params import RobotParams, load_params

#: The repository root (tests/ lives directly below it).
REPO = Path(__file__).resolve().parents[1]

#: The paper's params file that ships with the sample logs.
ROBOT_TOML = REPO / "sample_logs" / "robot.toml"

#: The paper's vehicle (Table I) with a distance-proportional model term.
SEED_VEHICLE = load_params(ROBOT_TOML)


def scaled(params: RobotParams, factor: float) -> RobotParams:
    """Declared uncertainty with every standard uncertainty multiplied by ``factor``."""
    model = dataclasses.replace(
        params.model,
        xy=params.model.xy * factor**2,
        heading=params.model.heading * factor**2,
        right=params.model.right * factor**2,
        left=params.model.left * factor**2,
    )
    return params.with_uncertainty(sigma=params.sigma * factor, model=model)
