"""A log's wheel data as cumulative encoder counts: the one place where the params convert it.

Readers hand out what a log holds, in its own units and without robot parameters:
encoder counts, wheel angles (``sensor_msgs/JointState`` positions) or, for a log
without either, the poses its drive controller published (``nav_msgs/Odometry``).
Propagation works on counts (the paper's eq. 1); :func:`encoder_counts` makes them:

- counts stay as they are;
- wheel angles φ [rad] become n = φ n0 / 2π;
- an odometry track is inverted step by step into the wheel counts whose
  increment, integrated by the chosen scheme, gives the published pose change.
  The controller's own integration and any slip it did not see are then in the
  counts, which is why the reader notes that they are not raw.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

from odocov.angles import wrap_angle
from odocov.log import (
    EncoderSamples,
    OdometryTrack,
    SampleBlock,
    WheelData,
    WheelStream,
    WheelUnit,
    sample_blocks,
)
from odocov.params import RobotParams
from odocov.plausibility import checked_wheel_travel
from odocov.propagation.kinematics import Integration, increment

FloatArray = npt.NDArray[np.float64]

__all__ = ["count_blocks", "encoder_counts", "wheel_travel_of"]

#: Samples per block of in-memory counts.
BLOCK_SAMPLES = 1 << 16


def wheel_travel_of(
    pose: FloatArray, params: RobotParams, integration: Integration
) -> tuple[FloatArray, FloatArray]:
    """Per-step (right, left) wheel travel [m] that a scheme turns into each pose increment.

    Every scheme turns by dθ = (sR − sL) / b and moves along one direction h with a
    length proportional to ds (:mod:`odocov.propagation.kinematics`): the heading θ_k
    before the step (``euler``), or θ_k + dθ/2 with length ds (``midpoint``) or the
    chord ds sin(dθ/2)/(dθ/2) (``arc``). So dθ is the yaw change wrapped to (−π, π],
    and ds the one that puts the move nearest the published position change (Δx, Δy):
    with u the scheme's move for ds = 1, ds = (Δ · u) / |u|^2 (for ``arc`` the chord
    and heading change of the step are then reproduced exactly, and for every scheme a
    published step that is the scheme's own). Then sR = ds + b dθ/2, sL = ds − b dθ/2.

    Args:
        pose: (N, 3) [x, y, yaw] in metres and radians.
        params: the wheelbase b.
        integration: the scheme the counts will be re-integrated with.

    Returns:
        (s_right, s_left), each (N−1,) in metres.
    """
    dx, dy = np.diff(pose[:, 0]), np.diff(pose[:, 1])
    dtheta = wrap_angle(np.diff(pose[:, 2]))
    unit = increment(np.ones_like(dtheta), dtheta, pose[:-1, 2], integration)
    ds = (dx * unit.dx + dy * unit.dy) / (unit.dx * unit.dx + unit.dy * unit.dy)
    half_turn = params.wheelbase_m * dtheta / 2.0
    return ds + half_turn, ds - half_turn


def _track_counts(
    pose: FloatArray, params: RobotParams, integration: Integration
) -> tuple[FloatArray, FloatArray]:
    """(right, left) counts of each step of an odometry track (N poses, N - 1 steps).

    n = s n0 / (2π R): the paper's eq. 1's wheel travel sR = 2π RR nR / n0 solved for nR.
    """
    n0 = params.counts_per_revolution
    s_right, s_left = wheel_travel_of(pose, params, integration)
    return (
        s_right * n0 / (2.0 * math.pi * params.right_wheel_radius_m),
        s_left * n0 / (2.0 * math.pi * params.left_wheel_radius_m),
    )


def counts_of(
    wheels: WheelData, params: RobotParams, *, integration: Integration = Integration.ARC
) -> EncoderSamples:
    """:func:`encoder_counts` without the plausibility check (the caller makes it)."""
    n0 = params.counts_per_revolution
    if isinstance(wheels, OdometryTrack):
        if len(wheels) == 0:
            return EncoderSamples(t_s=wheels.t_s, left=np.zeros(0), right=np.zeros(0))
        n_right, n_left = _track_counts(wheels.pose, params, integration)
        return EncoderSamples(
            t_s=wheels.t_s,
            left=np.concatenate(([0.0], np.cumsum(n_left))),
            right=np.concatenate(([0.0], np.cumsum(n_right))),
        )
    if wheels.unit is WheelUnit.RADIANS:
        scale = n0 / (2.0 * math.pi)  # counts per rad
        return EncoderSamples(t_s=wheels.t_s, left=wheels.left * scale, right=wheels.right * scale)
    return wheels


def count_blocks(
    wheels: WheelData | WheelStream,
    params: RobotParams,
    *,
    integration: Integration = Integration.ARC,
) -> Iterator[SampleBlock]:
    """A log's wheel data as blocks of cumulative encoder counts, in time order.

    In-memory data are converted whole (:func:`encoder_counts`, without the check) and
    handed out in views; a stream is converted block by block as it is read, an
    odometry track with the last pose of the block before (its counts agree with the
    whole track's to rounding). Blocks are named by the data they came from.

    Args:
        wheels: the log's wheel data (``Log.wheels``).
        params: n0, the wheel radii and the wheelbase.
        integration: the scheme an odometry track is inverted through.
    """
    if not isinstance(wheels, WheelStream):
        counts = counts_of(wheels, params, integration=integration)
        yield from sample_blocks(counts, BLOCK_SAMPLES, origin=wheels.origin)
        return
    n0 = params.counts_per_revolution
    last_pose: FloatArray | None = None
    totals = np.zeros(2)  # odometry: the counts summed so far (right, left)
    for block in wheels.blocks():
        data = block.data
        if isinstance(data, OdometryTrack):
            if len(data) == 0:
                continue
            pose = data.pose if last_pose is None else np.concatenate((last_pose, data.pose))
            n_right, n_left = _track_counts(pose, params, integration)
            right = np.cumsum(np.concatenate(([totals[0]], n_right)))
            left = np.cumsum(np.concatenate(([totals[1]], n_left)))
            if last_pose is not None:  # the first value is the total before the block
                right, left = right[1:], left[1:]
            last_pose = data.pose[-1:]
            totals = np.array([right[-1], left[-1]])
            yield SampleBlock(block.first, data.t_s, left, right, data.origin)
        elif data.unit is WheelUnit.RADIANS:
            scale = n0 / (2.0 * math.pi)  # counts per rad
            yield SampleBlock(
                block.first, data.t_s, data.left * scale, data.right * scale, data.origin
            )
        else:
            yield SampleBlock(block.first, data.t_s, data.left, data.right, data.origin)


def encoder_counts(
    wheels: WheelData | WheelStream,
    params: RobotParams,
    *,
    integration: Integration = Integration.ARC,
) -> EncoderSamples:
    """Cumulative encoder counts of a log's wheel data, at the same times.

    Args:
        wheels: the log's wheel data (``Log.wheels``): counts, wheel angles [rad]
            or an odometry track; a stream (a log read in blocks) is read whole first,
            so the counts of every sample are held (:func:`count_blocks` does not).
        params: n0 (angles and odometry), the wheel radii and the wheelbase (odometry).
        integration: the scheme whose increments an odometry track is inverted
            through; counts and angles do not depend on it.

    Returns:
        (N,) cumulative counts in :attr:`WheelUnit.COUNTS`. Counts are returned as
        given; counts from odometry start at 0.

    Raises:
        LogFormatError: a step no wheel can make (:mod:`odocov.plausibility`).
    """
    held = wheels.materialize() if isinstance(wheels, WheelStream) else wheels
    return _checked_counts(held, params, integration=integration)


@checked_wheel_travel  # raises on steps no wheel can make (odocov.plausibility)
def _checked_counts(
    wheels: WheelData, params: RobotParams, *, integration: Integration
) -> EncoderSamples:
    return counts_of(wheels, params, integration=integration)
