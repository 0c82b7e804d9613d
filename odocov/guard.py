"""Guarding the work on one log: numbers that are not finite, and warnings.

A motion-capture system that loses tracking sends NaN, a corrupt encoder cell can
read 1e100, a params file can make the covariance overflow: none of that may turn
into a traceback, a NaN that breaks the statistics of a whole set, or a silent
PASS. :func:`check_log_values` refuses a log whose samples or fixes are not finite
(naming the first one), :func:`check_run_finite` and :func:`check_replay_finite`
refuse results that are not finite (naming the first propagation step where they
stopped being finite), each as a :class:`NonFiniteError` that costs only that log.
:func:`collected_warnings` turns the warnings raised while one log is worked on into
one-line notes of that log instead of text on stderr.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator

import numpy as np
import numpy.typing as npt

from odocov.datapath import Kept, propagate_log
from odocov.errors import OdocovError
from odocov.log import Log, OdometryTrack, WheelStream, first_nonfinite
from odocov.params import RobotParams
from odocov.propagation import Integration, Method, Propagation, default_integration
from odocov.replay import Replay, Start, run_start
from odocov.verify import RunCheck, propagation_of

__all__ = [
    "NonFiniteError",
    "check_log_values",
    "check_replay_finite",
    "check_run_finite",
    "collected_warnings",
    "first_nonfinite_step",
]

#: Poses looked at in the first pass of :func:`first_nonfinite_step`.
_COARSE_POINTS = 1024

_AXES = ("x", "y", "theta")


class NonFiniteError(OdocovError):
    """A log's numbers, or the results computed from them, are not finite."""


def _all_finite(*arrays: npt.NDArray[np.float64] | None) -> bool:
    return all(a is None or bool(np.all(np.isfinite(a))) for a in arrays)


def check_log_values(log: Log) -> None:
    """Refuse a log with a sample or a fix that is not finite.

    An axis a fix does not know (``Fixes.known``) is NaN by design and is not looked at.

    Raises:
        NonFiniteError: naming the first encoder sample or fix, its time and the value.
    """
    wheels = log.wheels
    if isinstance(wheels, WheelStream):  # found when the stream was first read
        bad, odometry = wheels.nonfinite, wheels.unit is None
    else:
        bad, odometry = first_nonfinite(wheels), isinstance(wheels, OdometryTrack)
    if bad is not None:
        what = "odometry pose" if odometry else "encoder sample"
        raise NonFiniteError(
            f"{log.source}: {what} {bad.index + 1} of {len(wheels)}{_at(bad.t_s)}:"
            f" {bad.column} is {bad.value!r}"
        )
    fixes = log.fixes
    bad_pose = fixes.known & ~np.isfinite(fixes.pose)
    bad_cov = ~np.isfinite(fixes.cov).reshape(-1, 9)
    bad_fix = np.flatnonzero(~np.isfinite(fixes.t_s) | bad_pose.any(axis=1) | bad_cov.any(axis=1))
    if bad_fix.size:
        i = int(bad_fix[0])
        if bad_pose[i].any():
            axis = int(np.argmax(bad_pose[i]))
            value = f"{_AXES[axis]} is {float(fixes.pose[i, axis])!r}"
            if math.isnan(fixes.pose[i, axis]):
                value += " (a reference system sends NaN when it loses track)"
        elif not math.isfinite(fixes.t_s[i]):
            value = f"its time is {float(fixes.t_s[i])!r}"
        else:
            value = "its covariance is not finite"
        raise NonFiniteError(
            f"{log.source}: reference fix {i + 1} of {len(fixes)}{_at(fixes.t_s[i])}: {value}"
        )


def _at(t_s: float) -> str:
    return f" (t = {float(t_s):.3f} s)" if math.isfinite(t_s) else ""


def _finite_rows(prop: Propagation) -> npt.NDArray[np.bool_]:
    """(K,) whether each row's pose and covariance are finite."""
    return np.asarray(
        np.isfinite(prop.pose).all(axis=1) & np.isfinite(prop.cov).all(axis=(1, 2)),
        dtype=np.bool_,
    )


def _first_nonfinite(
    log: Log,
    params: RobotParams,
    method: Method,
    start_pose: npt.ArrayLike | None,
    integration: Integration | None = None,
    start: Start | None = None,
) -> tuple[int, Kept] | None:
    """The first step k whose pose or covariance is not finite, with the replay that kept it
    (``start``: the run's start, already decided; None: decided from ``start_pose``)."""
    begin = run_start(log, start_pose) if start is None else start
    scheme = default_integration(method) if integration is None else integration

    def replayed(every: int | None = None, poses: tuple[int, int] | None = None) -> Kept:
        return propagate_log(
            log.wheels, params, method, integration=scheme, pose0=begin.pose, cov0=begin.cov,
            t_start=begin.t_s, at_times=np.zeros(0), track_every=every, keep_range=poses,
        )  # fmt: skip

    stride = max(1, math.ceil(len(log.wheels) / _COARSE_POINTS))
    with np.errstate(all="ignore"):  # the overflow is what is looked for
        coarse = replayed(every=stride)
        if coarse.track is None:  # a track is kept whenever track_every is given
            return None
        finite = _finite_rows(coarse.prop.take(coarse.rows(coarse.track)))
        if finite.all():
            return None
        j = int(np.argmin(finite))
        if j == 0 or stride == 1:
            return int(coarse.track[j]), coarse
        lo, hi = int(coarse.track[j - 1]) + 1, int(coarse.track[j])
        fine = replayed(poses=(lo, hi))
        poses = fine.prop.take(fine.rows(np.arange(lo, hi + 1)))
        return lo + int(np.argmin(_finite_rows(poses))), fine


def first_nonfinite_step(
    log: Log,
    params: RobotParams,
    method: Method,
    start_pose: npt.ArrayLike | None = None,
    integration: Integration | None = None,
) -> tuple[int, float] | None:
    """The first step k whose pose X_k or covariance C_k is not finite, and its time [s].

    Two replays of the run: one keeping about a thousand poses spread over it, one
    keeping every pose between the last finite one of those and the first that is not,
    so memory stays bounded for runs of any length.

    Returns:
        (k, t_s), or None when every pose and covariance is finite.
    """
    found = _first_nonfinite(log, params, method, start_pose, integration)
    if found is None:
        return None
    k, kept = found
    return k, float(kept.t_s[kept.rows([k])[0]])


def _nonfinite_error(
    log: Log,
    params: RobotParams,
    method: Method,
    start_pose: npt.ArrayLike | None,
    integration: Integration,
    start: Start | None = None,
) -> NonFiniteError:
    found = _first_nonfinite(log, params, method, start_pose, integration, start)
    if found is None:  # not the propagation: the tests at the fixes (check_log_values passed)
        return NonFiniteError(f"{log.source}: the test at a reference fix is not finite")
    k, kept = found
    row = kept.rows([k])[0]
    t_s = float(kept.t_s[row])
    if k == 0:
        return NonFiniteError(
            f"{log.source}: the start pose or its covariance is not finite (t = {t_s:.3f} s)"
        )
    n_right, n_left = (float(c) for c in kept.counts[row])
    return NonFiniteError(
        f"{log.source}: the propagated pose or covariance is not finite from step {k} of"
        f" {kept.steps} on (t = {t_s:.3f} s), whose counts are right {n_right:.6g}, left"
        f" {n_left:.6g}: numbers that large, or the params, overflow"
    )


def check_run_finite(run: RunCheck, log: Log, params: RobotParams) -> None:
    """Refuse a verified run whose poses, covariances or d2 are not finite.

    The full-pose d2 is not a number by design where a fix does not know its heading;
    an infinite d2 (a singular test covariance) is a result, not an error.

    Raises:
        NonFiniteError: naming the log and the first step that is not finite.
    """
    fixes = run.fixes
    if (
        _all_finite(run.start.pose, run.start.cov, fixes.odometry, fixes.cov_odo)
        and _all_finite(run.track_pose, run.track_cov)
        and not np.any(np.isnan(fixes.d2))
        and not np.any(np.isnan(fixes.d2_pose) & fixes.pose_tested)
    ):
        return
    raise _nonfinite_error(
        log, params, propagation_of(run.method), None, run.integration, run.start
    )


def check_replay_finite(
    result: Replay, log: Log, params: RobotParams, start_pose: npt.ArrayLike | None = None
) -> None:
    """Refuse a replay whose endpoint, wanted poses or track are not finite.

    The run is replayed again from the replay's own start (``result.start``) to find the
    step; ``start_pose`` is not used (it is kept so that older calls still work).

    Raises:
        NonFiniteError: naming the log and the first step that is not finite.
    """
    rows = [result.end, result.at] + ([result.track] if result.track is not None else [])
    if all(bool(_finite_rows(r).all()) for r in rows):
        return
    raise _nonfinite_error(log, params, result.method, None, result.integration, result.start)


@contextlib.contextmanager
def collected_warnings() -> Iterator[list[str]]:
    """Collect the warnings raised inside the block as notes (``warning: ...``), once each.

    The list yielded is filled when the block ends. Warnings do not reach stderr.
    """
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield notes
        finally:
            for w in caught:
                text = f"warning: {' '.join(str(w.message).split())}"
                if text not in notes:
                    notes.append(text)
