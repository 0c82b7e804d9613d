"""The test vehicle and a helper shared by the test modules (on sys.path via pytest's
``pythonpath = ["tests"]``)."""

from __future__ import annotations

import dataclasses

from odocov.params import ModelForm, ModelUncertainty, RobotParams

#: The seed's vehicle (Table I) with a distance-proportional model term: the same as
#: sample_logs/robot.toml.
SEED_VEHICLE = RobotParams(
    counts_per_revolution=4000,
    right_wheel_radius_m=0.0898,
    left_wheel_radius_m=0.0898,
    wheelbase_m=0.7543,
    sigma_right_wheel_radius_m=0.0002,
    sigma_left_wheel_radius_m=0.0002,
    sigma_wheelbase_m=0.0005,
    model=ModelUncertainty(form=ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
)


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
