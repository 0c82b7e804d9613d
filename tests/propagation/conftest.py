"""Paths and parameters shared by the propagation tests."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from odocov.params import ModelUncertainty, RobotParams
from tests.vehicles import SEED_VEHICLE

FloatArray = npt.NDArray[np.float64]


@pytest.fixture
def seed_params() -> RobotParams:
    """The paper's Table I: RR = RL = 89.8 mm (sigma 0.2 mm), b = 754.3 mm (sigma 0.5 mm)."""
    return SEED_VEHICLE.with_uncertainty(model=ModelUncertainty())  # no model term
