"""Angles."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt


def wrap_angle(angle: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Angles [rad] wrapped to (-pi, pi]."""
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.mod(a + math.pi, 2.0 * math.pi) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)
