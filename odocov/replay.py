"""Replay a recorded log: where the run starts, and its propagated track.

A run starts at the first reference fix: its pose is X_0 and its
covariance C_0 (zero when the fix carries none). Without fixes the start is a
given pose, else zero. The log's wheel data become encoder counts with the params
(:func:`odocov.wheels.encoder_counts`: wheel angles and odometry tracks too). Poses
wanted at other times (fix times, a decimated track) are taken by linear
interpolation of the cumulative counts. Each step is integrated with the chosen scheme
(``arc`` by default; see :mod:`odocov.propagation.kinematics`), and an odometry track is
rebuilt into counts with the same scheme.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.datapath import propagate_log
from odocov.errors import LogFormatError
from odocov.log import Log
from odocov.params import RobotParams
from odocov.propagation import Integration, Method, Propagation, default_integration
from odocov.propagation.sigma import Comparison, Linearisation, check_linearisation

FloatArray = npt.NDArray[np.float64]


class StartSource(enum.Enum):
    """Where the start pose of a run came from."""

    FIRST_FIX = "first reference fix"
    GIVEN = "given start pose"
    ZERO = "zero (no fixes, no start pose given)"


@dataclass(frozen=True)
class Start:
    """Start of a run: time [s], pose X_0, covariance C_0 (3x3) and its source."""

    t_s: float
    pose: FloatArray
    cov: FloatArray
    source: StartSource


def run_start(log: Log, start_pose: npt.ArrayLike | None = None) -> Start:
    """The start of a run: the first fix, else ``start_pose``, else zero at the first sample.

    Raises:
        LogFormatError: the first fix lies outside the encoder log.
    """
    if len(log.wheels) == 0:
        raise LogFormatError(f"{log.source}: the log holds no encoder samples")
    wheels = log.wheels
    if len(log.fixes):
        t0 = float(log.fixes.t_s[0])
        if not wheels.t_first_s <= t0 <= wheels.t_last_s:
            raise LogFormatError(
                f"{log.source}: the first reference fix at {t0:.6f} s lies outside the encoder"
                f" log [{wheels.t_first_s:.6f}, {wheels.t_last_s:.6f}] s"
            )
        axes = ("x", "y", "heading")
        unknown = [name for name, k in zip(axes, log.fixes.known[0], strict=True) if not k]
        if unknown:
            raise LogFormatError(
                f"{log.source}: the first reference fix at {t0:.6f} s does not know its"
                f" {' and '.join(unknown)}, so it cannot start the run"
            )
        return Start(t0, log.fixes.pose[0].copy(), log.fixes.cov[0].copy(), StartSource.FIRST_FIX)
    t_first = wheels.t_first_s
    if start_pose is not None:
        pose = np.asarray(start_pose, dtype=np.float64).reshape(3)
        return Start(t_first, pose, np.zeros((3, 3)), StartSource.GIVEN)
    return Start(t_first, np.zeros(3), np.zeros((3, 3)), StartSource.ZERO)


@dataclass(frozen=True)
class Replay:
    """A replayed run.

    Attributes:
        source: the log's source.
        method: propagation method.
        integration: the scheme of each step.
        start: where and how the run started.
        steps: N, the number of steps propagated (X_0 to X_N).
        end_t_s: time of the endpoint [s] (the last encoder sample).
        end: the propagation at the endpoint (one row).
        at_t_s: (K,) the times asked for in ``at_times``.
        at: the propagation at those times (K rows, same order).
        track_t_s: (T,) times of the decimated track, or empty.
        track: the propagation along the track (T rows), or None.
        check_t_s: time of the linearisation check [s].
        check: first order and sigma points at that time, for :meth:`linearisation`.
    """

    source: str
    method: Method
    integration: Integration
    start: Start
    steps: int
    end_t_s: float
    end: Propagation
    at_t_s: FloatArray
    at: Propagation
    track_t_s: FloatArray
    track: Propagation | None
    check_t_s: float
    check: Comparison

    def linearisation(
        self, extra_cov: npt.ArrayLike | None = None, confidence: float = 0.95
    ) -> Linearisation:
        """First order against sigma points at :attr:`check_t_s` (``extra_cov``: a fix's C)."""
        return check_linearisation(self.check, extra_cov=extra_cov, confidence=confidence)


def replay(
    log: Log,
    params: RobotParams,
    method: Method = Method.EXACT,
    *,
    integration: Integration | None = None,
    start_pose: npt.ArrayLike | None = None,
    at_times: npt.ArrayLike = (),
    track_every: int | None = None,
    check_time: float | None = None,
) -> Replay:
    """Propagate a log from its start to its last encoder sample.

    Besides the chosen method, the sigma method is evaluated at one time (the endpoint,
    or ``check_time``) so that reports can say when first order does not suffice
    (:func:`odocov.propagation.sigma.check_linearisation`).

    Args:
        log: the run (counts, wheel angles or an odometry track).
        params: robot parameters and their uncertainty.
        method: EXACT, PAPER or SIGMA.
        integration: the scheme of each step (an odometry track is also rebuilt with
            it); default :func:`odocov.propagation.default_integration` of the method.
        start_pose: X_0 when the log has no fixes.
        at_times: (K,) times [s] where pose and covariance are wanted (e.g. fix times).
        track_every: keep every n-th step (and the last) as a track; None keeps none.
        check_time: time [s] of the linearisation check, one of ``at_times``; default
            the endpoint.

    Raises:
        LogFormatError: the start or a wanted time lies outside the encoder log.
    """
    scheme = default_integration(method) if integration is None else integration
    start = run_start(log, start_pose)
    wanted = np.asarray(at_times, dtype=np.float64).reshape(-1)
    if check_time is not None and not np.any(wanted == check_time):
        raise ValueError("check_time must be one of at_times")
    if track_every is not None and track_every < 1:
        raise ValueError("track_every must be at least 1")
    try:
        kept = propagate_log(
            log.wheels, params, method, integration=scheme, pose0=start.pose, cov0=start.cov,
            t_start=start.t_s, at_times=wanted, track_every=track_every, check_time=check_time,
        )  # fmt: skip
    except LogFormatError as err:
        raise LogFormatError(named(log.source, str(err))) from None
    prop, rows = kept.prop, kept.rows
    track_rows = rows(kept.track) if kept.track is not None else None
    return Replay(
        source=log.source,
        method=method,
        integration=scheme,
        start=start,
        steps=kept.steps,
        end_t_s=float(kept.t_s[rows([kept.steps])][0]),
        end=prop.take(rows([kept.steps])),
        at_t_s=wanted,
        at=prop.take(rows(kept.marks)),
        track_t_s=kept.t_s[track_rows] if track_rows is not None else np.zeros(0),
        track=prop.take(track_rows) if track_rows is not None else None,
        check_t_s=float(kept.t_s[rows([kept.check_step])][0]),
        check=kept.check,
    )


def named(source: str, message: str) -> str:
    """A message about a log, beginning with the log's name (once)."""
    return message if message.startswith(f"{source}:") else f"{source}: {message}"
