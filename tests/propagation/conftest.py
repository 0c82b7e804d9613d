"""Paths and parameters shared by the propagation tests."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from odocov.params import RobotParams

FloatArray = npt.NDArray[np.float64]


@pytest.fixture
def seed_params() -> RobotParams:
    """The seed's Table I: RR = RL = 89.8 mm (sigma 0.2 mm), b = 754.3 mm (sigma 0.5 mm)."""
    return RobotParams(
        counts_per_revolution=4000,
        right_wheel_radius_m=0.0898,
        left_wheel_radius_m=0.0898,
        wheelbase_m=0.7543,
        sigma_right_wheel_radius_m=0.0002,
        sigma_left_wheel_radius_m=0.0002,
        sigma_wheelbase_m=0.0005,
    )
