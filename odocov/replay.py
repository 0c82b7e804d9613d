"""Replay a recorded log: where the run starts, and its propagated track.

A run starts at the first reference fix: its pose is X_0 and its covariance C_0
(zero when the fix carries none); a fix that does not know its heading takes it
from the start flags (:class:`StartSpec`). Without fixes, or when asked to, the
start is a given pose, else zero. The log's wheel data become encoder counts with
the params (:func:`odocov.wheels.encoder_counts`: wheel angles and odometry tracks
too). Poses wanted at other times (fix times, a decimated track) are taken by linear
interpolation of the cumulative counts. Each step is integrated with the chosen scheme
(``arc`` by default; see :mod:`odocov.propagation.kinematics`), and an odometry track is
rebuilt into counts with the same scheme.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.datapath import Kept, ShortRun, propagate_log, read_short
from odocov.errors import LogFormatError, StartError
from odocov.log import Log, SampleBlock
from odocov.params import RobotParams
from odocov.propagation import (
    DEFAULT_METHOD,
    Integration,
    Method,
    Propagation,
    default_integration,
)
from odocov.propagation.sigma import Comparison, Linearisation, check_linearisation

FloatArray = npt.NDArray[np.float64]


class StartSource(enum.Enum):
    """Where the start pose of a run came from."""

    FIRST_FIX = "first reference fix"
    GIVEN = "given start pose"
    ZERO = "zero (no fixes, no start pose given)"


class StartFrom(enum.Enum):
    """Which pose starts a run that has both a given start pose and reference fixes."""

    FIX = "fix"  # the first reference fix
    GIVEN = "given"  # the given start pose, at the first encoder sample


#: The axes of a pose as messages name them.
AXES = ("x", "y", "heading")


def _finite_floats(name: str, values: npt.ArrayLike) -> tuple[float, float, float]:
    numbers = np.asarray(values, dtype=np.float64).reshape(-1)
    if numbers.shape != (3,) or not np.all(np.isfinite(numbers)):
        raise ValueError(f"{name} must be three finite numbers, got {values!r}")
    return float(numbers[0]), float(numbers[1]), float(numbers[2])


@dataclass(frozen=True)
class StartSpec:
    """How a run is to start, as the start flags of ``replay`` and ``verify`` say.

    Every field may be left out; :func:`run_start` decides the start from the log and
    these, and refuses what they leave open or contradict.

    Attributes:
        pose: (3,) a given start pose X_0 [m, m, rad] (``--start``), or None.
        start_from: which pose starts a log that has reference fixes when ``pose`` is
            given too (``--start-from``); None: a given pose beside fixes is an error.
        heading: the start heading [rad] where the first reference fix does not know its
            own (``--start-heading``), or None: such a fix cannot start a run.
        variances: (3,) variances [m², m², rad²] of the start axes that do not come from a
            fix (``--start-cov``): all three for a given or zero start, the unknown
            heading of a first fix (whose known axes keep the fix's covariance); None:
            zero, with a note where a fix's heading is given.

    Raises:
        ValueError: ``start_from`` GIVEN without a pose, or values that are not finite
            (variances that are negative).
    """

    pose: tuple[float, float, float] | None = None
    start_from: StartFrom | None = None
    heading: float | None = None
    variances: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.pose is not None:
            object.__setattr__(self, "pose", _finite_floats("the start pose", self.pose))
        if self.variances is not None:
            variances = _finite_floats("the start variances", self.variances)
            if min(variances) < 0.0:
                raise ValueError(f"the start variances must not be negative, got {variances}")
            object.__setattr__(self, "variances", variances)
        if self.heading is not None:
            if not np.isfinite(self.heading):
                raise ValueError(f"the start heading must be finite, got {self.heading!r}")
            object.__setattr__(self, "heading", float(self.heading))
        if self.start_from is StartFrom.GIVEN and self.pose is None:
            raise ValueError("a start from the given pose needs the pose")


@dataclass(frozen=True)
class Start:
    """Start of a run.

    Attributes:
        t_s: start time [s].
        pose: (3,) X_0 [m, m, rad].
        cov: (3, 3) C_0.
        source: where the pose came from.
        given: for x, y and heading, whether the start flags gave it (a given start
            pose: all three; a first fix without heading: the heading).
        notes: remarks a report should carry about the start.
    """

    t_s: float
    pose: FloatArray
    cov: FloatArray
    source: StartSource
    given: tuple[bool, bool, bool] = (False, False, False)
    notes: tuple[str, ...] = ()

    @property
    def given_axes(self) -> list[str]:
        """The names of the axes the start flags gave (``x``, ``y``, ``theta``)."""
        return [name for name, g in zip(("x", "y", "theta"), self.given, strict=True) if g]


def _spec(start_pose: npt.ArrayLike | None, start: StartSpec | None) -> StartSpec:
    if start_pose is not None and start is not None:
        raise ValueError("give the start pose or a StartSpec, not both")
    if start is not None:
        return start
    if start_pose is None:
        return StartSpec()
    return StartSpec(pose=_finite_floats("the start pose", start_pose))


def run_start(
    log: Log, start_pose: npt.ArrayLike | None = None, *, start: StartSpec | None = None
) -> Start:
    """Where and how a run starts: its first reference fix, a given pose, or zero.

    - A log with reference fixes starts at the first fix (time, pose and covariance as
      C_0), unless ``start.start_from`` is GIVEN. A fix that does not know its heading
      takes it from ``start.heading`` and its variance from ``start.variances`` (zero,
      with a note, when none is given); its x and y keep the fix's covariance. A fix that
      does not know x or y cannot start a run.
    - Otherwise the run starts at the first encoder sample, at the given pose or at zero,
      with the given variances (else zero covariance: a given pose is exact).

    Args:
        log: the run.
        start_pose: (3,) X_0 [m, m, rad]; short for ``StartSpec(pose=start_pose)``.
        start: how to start (the start flags).

    Raises:
        LogFormatError: the log holds no encoder samples, or the first fix lies outside
            the encoder log.
        StartError: a given pose beside reference fixes without ``start_from``, a start
            from a fix without fixes, or a first fix that does not know an axis that
            nothing gives.
        ValueError: both ``start_pose`` and ``start``.
    """
    spec = _spec(start_pose, start)
    if len(log.wheels) == 0:
        raise LogFormatError(f"{log.source}: the log holds no encoder samples")
    has_fixes = len(log.fixes) > 0
    if spec.start_from is StartFrom.FIX and not has_fixes:
        raise StartError(f"{log.source}: --start-from fix, but the log has no reference fixes")
    if has_fixes and spec.pose is not None and spec.start_from is None:
        raise StartError(
            f"{log.source}: a start pose is given (--start) and the log has reference fixes;"
            " say which one starts the run: --start-from given or --start-from fix"
        )
    if has_fixes and spec.start_from is not StartFrom.GIVEN:
        return _fix_start(log, spec)
    notes = []
    if spec.heading is not None:
        notes.append("--start-heading not used: the run does not start at a reference fix")
    cov = np.zeros((3, 3)) if spec.variances is None else np.diag(spec.variances)
    t_first = log.wheels.t_first_s
    if spec.pose is not None:
        given = (True, True, True)
        return Start(t_first, np.array(spec.pose), cov, StartSource.GIVEN, given, tuple(notes))
    return Start(t_first, np.zeros(3), cov, StartSource.ZERO, notes=tuple(notes))


def _fix_start(log: Log, spec: StartSpec) -> Start:
    """The start at the first reference fix, its unknown heading from the spec."""
    fixes = log.fixes
    t0 = float(fixes.t_s[0])
    wheels = log.wheels
    where = f"{log.source}: the first reference fix at {t0:.6f} s"
    if not wheels.t_first_s <= t0 <= wheels.t_last_s:
        raise LogFormatError(
            f"{where} lies outside the encoder log [{wheels.t_first_s:.6f},"
            f" {wheels.t_last_s:.6f}] s"
        )
    known = fixes.known[0]
    if not (known[0] and known[1]):
        missing = " and ".join(a for a, k in zip(AXES[:2], known[:2], strict=True) if not k)
        raise StartError(
            f"{where} does not know its {missing}, so the run cannot start there; start from"
            " a given pose instead (replay: --start X,Y,THETA --start-from given)"
        )
    pose = fixes.pose[0].copy()
    cov = fixes.cov[0].copy()
    given = (False, False, not bool(known[2]))
    notes = []
    if spec.pose is not None:
        notes.append(
            "--start not used: the run starts at the first reference fix (--start-from fix)"
        )
    if known[2]:
        if spec.heading is not None:
            notes.append("--start-heading not used: the first reference fix knows its heading")
        if spec.variances is not None:
            notes.append("--start-cov not used: the first reference fix knows every axis")
    elif spec.heading is None:
        raise StartError(
            f"{where} does not know its heading; give the start heading with --start-heading"
            " THETA (rad, or e.g. 90deg) and its variance with --start-cov XX,YY,TT"
        )
    else:
        pose[2] = spec.heading
        if spec.variances is None:
            notes.append(
                f"start heading {math.degrees(spec.heading):.6g} deg from --start-heading (the"
                " first reference fix does not know it), taken as exact: give its variance"
                " with --start-cov XX,YY,TT"
            )
        else:  # the fix's x-y block and its zero x-theta, y-theta terms stay as they are
            cov[2, 2] = spec.variances[2]
    return Start(t0, pose, cov, StartSource.FIRST_FIX, given, tuple(notes))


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
    method: Method = DEFAULT_METHOD,
    *,
    integration: Integration | None = None,
    start_pose: npt.ArrayLike | None = None,
    at_times: npt.ArrayLike = (),
    track_every: int | None = None,
    check_time: float | None = None,
    start: StartSpec | Start | None = None,
    watch: Callable[[SampleBlock], None] | None = None,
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
        start_pose: (3,) a given X_0, short for ``start=StartSpec(pose=start_pose)``.
        at_times: (K,) times [s] where pose and covariance are wanted (e.g. fix times).
        track_every: keep every n-th step (and the last) as a track; None keeps none.
        check_time: time [s] of the linearisation check, one of ``at_times``; default
            the endpoint.
        start: how the run starts (:func:`run_start`), or a start already decided.
        watch: called with each block of the log's counts as the replay reads them
            (:func:`odocov.datapath.propagate_log`).

    Raises:
        LogFormatError: the start or a wanted time lies outside the encoder log.
        StartError: the start cannot be decided (:func:`run_start`).
    """
    scheme = default_integration(method) if integration is None else integration
    if isinstance(start, Start):
        if start_pose is not None:
            raise ValueError("give the start pose or a Start, not both")
        begin = start
    else:
        begin = run_start(log, start_pose, start=start)
    wanted = np.asarray(at_times, dtype=np.float64).reshape(-1)
    if check_time is not None and not np.any(wanted == check_time):
        raise ValueError("check_time must be one of at_times")
    if track_every is not None and track_every < 1:
        raise ValueError("track_every must be at least 1")
    try:
        kept = propagate_log(
            log.wheels, params, method, integration=scheme, pose0=begin.pose, cov0=begin.cov,
            t_start=begin.t_s, at_times=wanted, track_every=track_every, check_time=check_time,
            watch=watch,
        )  # fmt: skip
    except LogFormatError as err:
        raise LogFormatError(named(log.source, str(err))) from None
    return _replayed(log, method, scheme, begin, wanted, kept)


class ShortReplay:
    """A short log read for a replay of the sigma method, waiting for the propagation of
    its run in a stack with others (:func:`read_short_replay`)."""

    def __init__(
        self, log: Log, scheme: Integration, begin: Start, wanted: FloatArray, short: ShortRun
    ) -> None:
        self._log, self._scheme, self._begin, self._wanted = log, scheme, begin, wanted
        self._short = short
        #: The run to propagate in a stack (None: it was propagated alone already).
        self.run = short.run

    def finish(self, prop: Propagation | None = None) -> Replay:
        """The replay, from the stack's propagation of :attr:`run` (None when it has none)."""
        kept = self._short.kept(prop)
        return _replayed(self._log, Method.SIGMA, self._scheme, self._begin, self._wanted, kept)


def read_short_replay(
    log: Log,
    params: RobotParams,
    *,
    integration: Integration,
    at_times: npt.ArrayLike,
    check_time: float,
    start: Start,
    watch: Callable[[SampleBlock], None] | None = None,
) -> ShortReplay | None:
    """:func:`replay` with the sigma method, its propagation left to a stack of runs, or
    None for a log too long to stack (:func:`odocov.datapath.read_short`); nothing is
    read then. ``check_time`` must be one of ``at_times``.

    Raises:
        LogFormatError: as :func:`replay`.
    """
    wanted = np.asarray(at_times, dtype=np.float64).reshape(-1)
    if not np.any(wanted == check_time):
        raise ValueError("check_time must be one of at_times")
    try:
        short = read_short(
            log.wheels, params, integration=integration, pose0=start.pose, cov0=start.cov,
            t_start=start.t_s, at_times=wanted, check_time=check_time, watch=watch,
        )  # fmt: skip
    except LogFormatError as err:
        raise LogFormatError(named(log.source, str(err))) from None
    return None if short is None else ShortReplay(log, integration, start, wanted, short)


def _replayed(
    log: Log, method: Method, scheme: Integration, begin: Start, wanted: FloatArray, kept: Kept
) -> Replay:
    """The replay of a log from what its propagation kept."""
    prop, rows = kept.prop, kept.rows
    track_rows = rows(kept.track) if kept.track is not None else None
    return Replay(
        source=log.source,
        method=method,
        integration=scheme,
        start=begin,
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
