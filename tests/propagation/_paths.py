"""Counts for geometric test paths (imported by the propagation tests)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from odocov.params import RobotParams

FloatArray = npt.NDArray[np.float64]


def counts_for(
    params: RobotParams, segments: list[tuple[float, float]], steps_per_segment: int
) -> tuple[FloatArray, FloatArray]:
    """Exact (non-integer) counts for segments of (length [m], heading change [rad]).

    Wheel travel of a segment is length +- b/2 * angle, spread evenly over its steps.
    """
    b = params.wheelbase_m
    n0 = params.counts_per_revolution
    right, left = [], []
    for length, angle in segments:
        s_r, s_l = length + 0.5 * b * angle, length - 0.5 * b * angle
        per_r = s_r / (2 * math.pi * params.right_wheel_radius_m) * n0 / steps_per_segment
        per_l = s_l / (2 * math.pi * params.left_wheel_radius_m) * n0 / steps_per_segment
        right.append(np.full(steps_per_segment, per_r))
        left.append(np.full(steps_per_segment, per_l))
    return np.concatenate(right), np.concatenate(left)


#: The paper's "90 degree curve" experiment: 2 m straight, 90 deg arc of 1 m radius, 2 m straight.
CURVE_90 = [(2.0, 0.0), (math.pi / 2, math.pi / 2), (2.0, 0.0)]
#: A bare 90 degree arc of 1 m radius.
ARC_90 = [(math.pi / 2, math.pi / 2)]
