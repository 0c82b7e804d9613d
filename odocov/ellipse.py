"""Confidence ellipses of planar covariances.

The ellipse of probability p of an x-y covariance C is {e : e^T C^-1 e <= chi2_2(p)} (the
paper's 95 % ellipses, Figs. 2-5); :func:`chi2_quantile` is
:func:`odocov.stats.chi2_quantile`, which needs no scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.stats import chi2_quantile

__all__ = ["Ellipse", "chi2_quantile", "confidence_ellipse"]


@dataclass(frozen=True)
class Ellipse:
    """A confidence ellipse of an x-y covariance.

    Attributes:
        semi_major_m: semi-axis along the major direction [m].
        semi_minor_m: semi-axis along the minor direction [m].
        orientation_rad: angle of the major axis from the x axis, in (-pi/2, pi/2].
        confidence: the probability the ellipse holds (e.g. 0.95).
    """

    semi_major_m: float
    semi_minor_m: float
    orientation_rad: float
    confidence: float


def confidence_ellipse(cov_xy: npt.ArrayLike, confidence: float = 0.95) -> Ellipse:
    """The ellipse {e : e^T C^-1 e <= chi2_2(confidence)} of a (2, 2) covariance."""
    c = np.asarray(cov_xy, dtype=np.float64)[:2, :2]
    c = 0.5 * (c + c.T)
    values, vectors = np.linalg.eigh(c)
    scale = chi2_quantile(confidence, 2)
    major = vectors[:, 1]
    angle = math.atan2(major[1], major[0])
    if angle <= -math.pi / 2:
        angle += math.pi
    elif angle > math.pi / 2:
        angle -= math.pi
    return Ellipse(
        semi_major_m=math.sqrt(max(values[1], 0.0) * scale),
        semi_minor_m=math.sqrt(max(values[0], 0.0) * scale),
        orientation_rad=angle,
        confidence=confidence,
    )
