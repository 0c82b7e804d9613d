"""Compatibility of the propagated odometry with a reference system (the paper's sec. IV-V).

A run starts at its first reference fix: that fix's pose is X_0 and its
covariance C_0. At every later fix the odometric pose and covariance C_odo are
taken at the fix time (linear interpolation of cumulative counts between encoder
samples) and compared with the fix::

    e = fix - odometry                      (heading difference wrapped to (-pi, pi])
    S = C_odo + C_fix                       test covariance
    d2      = e_xy^T S_xy^-1 e_xy           inside <=> d2 <= chi2_2(p)     (the paper's test)
    d2_pose = e^T S^-1 e                    inside <=> d2_pose <= chi2_3(p)

For the sigma method the odometric pose is the sigma-point mean (the nominal pose plus
its mean shift) and C_odo its covariance. A fix may know only some axes
(:attr:`odocov.log.Fixes.known`): its unknown axes are dropped from its tests -- the x-y
test keeps the fix's x-y covariance, the full-pose test is not made where the heading is
unknown, and a fix that does not know both x and y is not compared. The paper's verdict
on a run is the x-y test at its endpoint (the last compared fix); the other fixes are
reported too. Over n runs with m endpoints outside, the set passes unless a one-sided
binomial test rejects "P(outside) <= 1 - p" at alpha; ANEES, the mean endpoint d2, is
checked against its two-sided chi-square bounds (n * ANEES ~ chi2(2 n) when the declared
uncertainty is right), so that both an overconfident and an overly conservative
declaration are found.

The statistics assume independent runs, so a log given twice in a set -- the same
counts and fixes, in the same format or another (:func:`log_fingerprint`) -- is
reported as a copy and counted once.

Everything here works on in-memory :class:`~odocov.log.Log` objects and returns
frozen dataclasses: :func:`check_run` checks one run, :func:`summarize` gathers
runs into a set. Many short runs are checked faster together: :func:`begin_check` reads
each, :func:`propagate_checks` propagates them in stacks
(:mod:`odocov.propagation.stacked`) and :meth:`PendingCheck.finish` makes each check,
with the numbers check_run gives, bit for bit. Reading a set of logs from disk in
parallel is :func:`odocov.runner.verify_paths`; rendering lives in :mod:`odocov.report`.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from odocov._arrays import readonly_copy
from odocov._heap import pad_heaps
from odocov.angles import wrap_angle
from odocov.ellipse import Ellipse, confidence_ellipse
from odocov.errors import LogFormatError
from odocov.joint import RunBlock, StackedTest, run_block, stacked_test
from odocov.log import Log, SampleBlock, steps_from
from odocov.montecarlo.endpoint import Sampled, SampledFixes, Sampling, sampled_fix_tests
from odocov.params import DEFAULT_EFFECTS, EffectName, RobotParams, with_effects
from odocov.propagation import (
    DEFAULT_METHOD,
    Integration,
    Method,
    Propagation,
    default_integration,
)
from odocov.propagation.sigma import Linearisation, check_linearisations
from odocov.propagation.stacked import propagate_stacked
from odocov.replay import (
    Replay,
    Start,
    StartSource,
    StartSpec,
    read_short_replay,
    replay,
    run_start,
)
from odocov.stats import binomial_sf, chi2_quantile, clopper_pearson
from odocov.wheels import count_blocks, encoder_counts

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
#: What a run is checked with: a propagation's ellipse, or Monte Carlo runs
#: (``--method montecarlo``, :mod:`odocov.montecarlo.endpoint`).
CheckMethod = Method | Sampled

__all__ = [
    "CheckMethod",
    "Consistency",
    "FixCheck",
    "FixSeries",
    "LogCopy",
    "LogFailure",
    "PendingCheck",
    "RunCheck",
    "SameRobot",
    "SetStatistics",
    "Verdict",
    "VerifyResult",
    "begin_check",
    "check_probability",
    "check_run",
    "find_copies",
    "log_fingerprint",
    "mahalanobis_squared",
    "propagate_checks",
    "propagation_of",
    "same_robot_statistics",
    "set_statistics",
    "summarize",
    "with_same_robot",
]

#: Degrees of freedom of the paper's x-y test and of the full-pose test.
DOF_XY = 2
DOF_POSE = 3


class Verdict(enum.Enum):
    """Outcome of a verification (exit code 0 for PASS, 1 for FAIL, 2 for NONE)."""

    PASS = "pass"
    FAIL = "fail"
    NONE = "none"  # no log could be verified: there is nothing to pass or fail


class Consistency(enum.Enum):
    """What ANEES says about the declared uncertainty."""

    CONSISTENT = "consistent"  # ANEES inside its two-sided chi-square bounds
    OVERCONFIDENT = "overconfident"  # above the upper bound: declared uncertainty too small
    CONSERVATIVE = "conservative"  # below the lower bound: declared uncertainty too large


def check_probability(name: str, value: float) -> None:
    """Refuse a probability (confidence, alpha) outside (0, 1) with a ValueError."""
    if not (math.isfinite(value) and 0.0 < value < 1.0):
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {float(value)!r}")


def propagation_of(method: CheckMethod) -> Method:
    """The propagation a check uses: its own, or the default method beside Monte Carlo (whose
    ellipse, track and linearisation check a report still shows)."""
    return method if isinstance(method, Method) else DEFAULT_METHOD


def mahalanobis_squared(e: npt.ArrayLike, cov: npt.ArrayLike) -> FloatArray:
    """Squared Mahalanobis distances e_i^T S_i^-1 e_i, one per row.

    A singular S is handled through its eigen-decomposition: a component of e
    along a direction of zero variance gives an infinite distance, a zero
    component there contributes nothing.

    Args:
        e: (K, n) differences.
        cov: (K, n, n) symmetric positive semi-definite covariances.

    Returns:
        (K,) d2 values (non-negative, possibly inf).
    """
    e = np.asarray(e, dtype=np.float64)
    s = np.asarray(cov, dtype=np.float64)
    s = 0.5 * (s + np.swapaxes(s, -1, -2))
    try:
        # Cholesky rather than an inverse: S = L L^T, d2 = |L^-1 e|^2.
        chol = np.linalg.cholesky(s)
        z = np.linalg.solve(chol, e[..., None])[..., 0]
        return np.asarray(np.sum(z * z, axis=-1), dtype=np.float64)
    except np.linalg.LinAlgError:
        pass
    out = np.empty(e.shape[0])
    for i in range(e.shape[0]):
        values, vectors = np.linalg.eigh(s[i])
        proj = vectors.T @ e[i]
        tol = 1e-12 * max(float(values[-1]), 0.0)
        null = values <= tol
        scale = max(float(np.max(np.abs(e[i]))), 1.0) * 1e-12
        if np.any(np.abs(proj[null]) > scale):
            out[i] = math.inf
        else:
            out[i] = float(np.sum(proj[~null] ** 2 / values[~null]))
    return out


@dataclass(frozen=True)
class FixCheck:
    """The test at one reference fix.

    Attributes:
        t_s: fix time [s].
        odometry: (3,) odometric [x, y, theta] at t_s (m, m, rad; heading wrapped).
        mean_shift: (3,) the sigma-point mean shift (zero for first-order methods).
        reference: (3,) the fix [x, y, theta].
        cov_odo: (3, 3) C_odo, the propagated covariance at t_s.
        cov_fix: (3, 3) C_fix, the fix's covariance (zero when it carries none).
        reference: (3,) the fix [x, y, theta]; theta NaN when the fix does not know it.
        innovation: (3,) e = fix - (odometry + mean_shift), heading wrapped to (-pi, pi]
            (NaN when the fix does not know its heading).
        d2: x-y squared Mahalanobis distance (chi2 with 2 dof).
        d2_pose: full-pose squared Mahalanobis distance (chi2 with 3 dof); None when the
            fix does not know its heading (the full-pose test is not made).
        inside: d2 <= chi2_2(confidence), the paper's test.
        inside_pose: d2_pose <= chi2_3(confidence); None when not tested.
        confidence: p of the ellipses.
    """

    t_s: float
    odometry: FloatArray
    mean_shift: FloatArray
    reference: FloatArray
    cov_odo: FloatArray
    cov_fix: FloatArray
    innovation: FloatArray
    d2: float
    d2_pose: float | None
    inside: bool
    inside_pose: bool | None
    confidence: float

    @property
    def pose_tested(self) -> bool:
        """Whether the full-pose test was made (the fix knows its heading)."""
        return self.d2_pose is not None

    @property
    def cov_test(self) -> FloatArray:
        """(3, 3) S = C_odo + C_fix."""
        return np.asarray(self.cov_odo + self.cov_fix, dtype=np.float64)

    @property
    def ellipse(self) -> Ellipse:
        """The confidence ellipse of the x-y test covariance S_xy (centred on the odometry)."""
        return confidence_ellipse(self.cov_test[:2, :2], self.confidence)


@dataclass(frozen=True)
class FixSeries:
    """The tests at every compared fix of a run (all fixes after the first), in time order.

    Attributes:
        t_s: (K,) fix times [s].
        odometry: (K, 3) odometric (dead-reckoned) poses at those times (heading wrapped).
        mean_shift: (K, 3) where the ellipse is centred relative to ``odometry``: the
            sigma-point mean shift (sigma method), zero for first-order methods.
        reference: (K, 3) the fixes.
        cov_odo: (K, 3, 3) propagated covariances.
        cov_fix: (K, 3, 3) fix covariances.
        innovation: (K, 3) fix - (odometry + mean_shift) (heading wrapped; NaN where
            the fix does not know its heading).
        d2: (K,) x-y squared Mahalanobis distances.
        d2_pose: (K,) full-pose squared Mahalanobis distances; NaN where the fix does not
            know its heading (not tested).
        known: (K, 3) the axes each fix knows (x and y always: a fix that does not know
            both is not compared); all True when omitted.
        sensitivity: (K, 3, 3) A_k = d X_k / d [RR, RL, b] at the fixes (exact and sigma
            methods; None for the paper's method), for the same-robot test.
        random_cov: (K, 3, 3) P_k, the part of the covariance not due to the parameters
            (exact and sigma methods; None for the paper's method).
        loadings: (K, 3, 9) U_k, the sigma points' loadings of the parameter error
            (C_eps = U_k U_k^T; sigma method, None for the others), for the same-robot test.
    """

    t_s: FloatArray
    odometry: FloatArray
    mean_shift: FloatArray
    reference: FloatArray
    cov_odo: FloatArray
    cov_fix: FloatArray
    innovation: FloatArray
    d2: FloatArray
    d2_pose: FloatArray
    known: BoolArray = field(default_factory=lambda: np.zeros((0, 3), dtype=bool))
    sensitivity: FloatArray | None = None
    random_cov: FloatArray | None = None
    loadings: FloatArray | None = None

    def __post_init__(self) -> None:
        known = np.array(self.known, dtype=bool).reshape(-1, 3)
        if known.shape[0] == 0:
            known = np.ones((len(self), 3), dtype=bool)
        if known.shape != (len(self), 3):
            raise ValueError(f"known must have shape ({len(self)}, 3), got {known.shape}")
        known.setflags(write=False)
        object.__setattr__(self, "known", known)

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def pose_tested(self) -> BoolArray:
        """(K,) where the full-pose test was made (the fix knows its heading)."""
        return np.asarray(self.known.all(axis=1))

    def inside(self, confidence: float) -> BoolArray:
        """(K,) x-y test results at ``confidence``."""
        return np.asarray(self.d2 <= chi2_quantile(confidence, DOF_XY))

    def inside_pose(self, confidence: float) -> BoolArray:
        """(K,) full-pose test results at ``confidence``; False where not tested
        (:attr:`pose_tested`)."""
        return np.asarray(self.pose_tested & (self.d2_pose <= chi2_quantile(confidence, DOF_POSE)))

    def at(self, i: int, confidence: float) -> FixCheck:
        """The test at the i-th compared fix (negative indices count from the end)."""
        tested = bool(self.known[i].all())
        d2_pose = float(self.d2_pose[i]) if tested else None
        return FixCheck(
            t_s=float(self.t_s[i]),
            odometry=self.odometry[i],
            mean_shift=self.mean_shift[i],
            reference=self.reference[i],
            cov_odo=self.cov_odo[i],
            cov_fix=self.cov_fix[i],
            innovation=self.innovation[i],
            d2=float(self.d2[i]),
            d2_pose=d2_pose,
            inside=bool(self.d2[i] <= chi2_quantile(confidence, DOF_XY)),
            inside_pose=None if d2_pose is None else d2_pose <= chi2_quantile(confidence, DOF_POSE),
            confidence=confidence,
        )


@dataclass(frozen=True)
class RunCheck:
    """Verification of one run against its reference fixes.

    Attributes:
        source: the log's source (a path).
        method: the propagation method used.
        integration: the scheme of each step.
        confidence: p of the tests (e.g. 0.95).
        start: the run's start (its first fix).
        fixes: the tests at every later fix; the last is the endpoint.
        linearisation: first order against sigma points at the endpoint (with the
            endpoint fix's covariance added to both).
        track_t_s: (T,) times of a decimated odometric track, or empty.
        track_pose: (T, 3) odometric poses along it.
        track_cov: (T, 3, 3) their covariances.
        notes: remarks a report should carry (e.g. fixes that could not be compared).
        index: position of the log in the input (for ordering reports).
        sampled: the Monte Carlo tests (``--method montecarlo``), else None; ``fixes``
            then holds their d2 (the chi-square d2 of each p-value), mean and covariance.
        fingerprint: the content of the log that was checked (:func:`log_fingerprint`);
            runs with the same fingerprint are copies of one run. Empty: unknown.
    """

    source: str
    method: CheckMethod
    integration: Integration
    confidence: float
    start: Start
    fixes: FixSeries
    linearisation: Linearisation
    track_t_s: FloatArray
    track_pose: FloatArray
    track_cov: FloatArray
    notes: tuple[str, ...] = ()
    index: int = 0
    sampled: SampledFixes | None = None
    fingerprint: str = ""

    @functools.cached_property
    def endpoint(self) -> FixCheck:
        """The paper's test: the last fix (built once: reports ask for it many times)."""
        return self.fixes.at(-1, self.confidence)

    @property
    def d2(self) -> float:
        """Endpoint x-y d2."""
        return float(self.fixes.d2[-1])

    @property
    def inside(self) -> bool:
        """Endpoint inside the x-y ellipse: the run's verdict."""
        return self.endpoint.inside


@dataclass(frozen=True)
class LogFailure:
    """A log that could not be verified (unreadable or unusable input).

    Attributes:
        source: the path as given.
        message: one line saying what is wrong.
        index: position of the log in the input.
    """

    source: str
    message: str
    index: int = 0


@dataclass(frozen=True)
class LogCopy:
    """A log whose counts and fixes repeat those of an earlier log of the set.

    Its check is the same as the earlier log's, so the set statistics count the run
    once (they assume independent runs).

    Attributes:
        run: its own check (its source and index; the results of the original).
        same_as: the source of the earlier log.
        same_as_index: the input position of the earlier log.
    """

    run: RunCheck
    same_as: str
    same_as_index: int

    @property
    def source(self) -> str:
        """The copy's source."""
        return self.run.source

    @property
    def index(self) -> int:
        """The copy's position in the input."""
        return self.run.index


def check_run(
    log: Log,
    params: RobotParams,
    method: CheckMethod = DEFAULT_METHOD,
    *,
    integration: Integration | None = None,
    confidence: float = 0.95,
    track_points: int | None = None,
    index: int = 0,
    effects: tuple[EffectName, ...] = DEFAULT_EFFECTS,
    sampling: Sampling | None = None,
    start: StartSpec | None = None,
) -> RunCheck:
    """Test a run's propagated uncertainty against its fixes (the paper's sec. V, Figs. 11, 13).

    The run starts at its first fix (:func:`odocov.replay.run_start`; ``start`` gives an
    unknown start heading, or another start). Every later fix inside the encoder log
    that knows x and y is compared: the x-y test keeps the fix's x-y covariance, and the
    full-pose test is made where the fix knows its heading too. Fixes later than the
    last encoder sample, or that do not know both x and y, are left out (with a note);
    the endpoint is the last fix compared.

    Args:
        log: the run, with at least two reference fixes inside the encoder log.
        params: declared parameters and uncertainty.
        method: EXACT, PAPER or SIGMA (tested against its sigma-point mean), or
            MONTECARLO (:func:`sampled_series`; the exact method gives the track).
        integration: the scheme of each step; default
            :func:`odocov.propagation.default_integration` of the method.
        confidence: p of the tests, in (0, 1).
        track_points: keep an odometric track of about this many poses (for plots);
            None keeps none.
        index: position of the log in the input, carried into the result.
        effects: what the parameters' uncertainty is made of: the propagations take the
            effects' covariance as C_p (:func:`odocov.params.with_effects`), Monte Carlo
            draws them.
        sampling: the runs of MONTECARLO (default :class:`Sampling` ()).
        start: how the run starts (the start flags); None: at its first fix, which must
            know every axis.

    Raises:
        LogFormatError: the log has no fixes, the first fix lies outside the
            encoder log, or no later fix can be compared.
        StartError: the run cannot start as asked (:func:`odocov.replay.run_start`).
        ValueError: confidence outside (0, 1), track_points below 1.
    """
    pending = begin_check(
        log, params, method, integration=integration, confidence=confidence,
        track_points=track_points, index=index, effects=effects, sampling=sampling,
        start=start,
    )  # fmt: skip
    propagate_checks([pending])
    return pending.finish()


class PendingCheck:
    """A run read for :func:`check_run`, whose check waits for its propagation.

    :func:`begin_check` reads it, :func:`propagate_checks` propagates many at once (the
    short runs of the sigma method in stacks, :mod:`odocov.propagation.stacked`), and
    :meth:`finish` makes the check; check_run is the three in a row, for one run, and
    the numbers are the same however many are propagated together.
    """

    def __init__(
        self,
        log: Log,
        params: RobotParams,
        method: CheckMethod,
        *,
        integration: Integration | None,
        confidence: float,
        track_points: int | None,
        index: int,
        effects: tuple[EffectName, ...],
        sampling: Sampling | None,
        start: StartSpec | None,
    ) -> None:
        check_probability("confidence", confidence)
        if len(log.fixes) == 0:
            raise LogFormatError(
                f"{log.source}: no reference fixes; verify needs a fix at the start and at"
                " least one later fix"
            )
        begin = run_start(log, start=start)
        fixes = log.fixes
        fix_t = fixes.t_s
        t_end = log.wheels.t_last_s
        # After a start at a fix the later fixes are compared; after a given start, every fix.
        later = fix_t > begin.t_s if begin.source is StartSource.FIRST_FIX else fix_t >= begin.t_s
        inside_log = later & (fix_t <= t_end)
        planar = fixes.known[:, 0] & fixes.known[:, 1]
        compared = np.flatnonzero(inside_log & planar)
        notes = list(log.notes) + list(begin.notes)
        late = int(np.count_nonzero(fix_t > t_end))
        if late:
            notes.append(
                f"{late} reference fix(es) after the last encoder sample ({t_end:.3f} s) not"
                " compared"
            )
        partial = int(np.count_nonzero(inside_log & ~planar))
        if partial:
            notes.append(
                f"{partial} reference fix(es) that do not know both x and y not compared (no"
                " x-y test)"
            )
        if compared.size == 0:
            raise LogFormatError(
                f"{log.source}: no reference fix after the first one that knows x and y lies"
                f" inside the encoder log (fixes: {len(fixes)}, encoder log ends at"
                f" {t_end:.3f} s); verify needs a fix at the start and at least one later fix"
            )
        known = fixes.known[compared]
        heading_unknown = int(np.count_nonzero(~known[:, 2]))
        if heading_unknown:
            notes.append(
                f"{heading_unknown} of {compared.size} compared fix(es) do not know their"
                " heading: tested in x-y only (full pose not tested)"
            )
        track_every = None
        if track_points is not None:
            if track_points < 1:
                raise ValueError("track_points must be at least 1")
            track_every = max(1, math.ceil(len(log.wheels) / track_points))
        propagated = propagation_of(method)
        scheme = default_integration(propagated) if integration is None else integration
        self.log, self.params, self.method, self.scheme = log, params, method, scheme
        self.confidence, self.index, self.effects = confidence, index, effects
        self.sampling = sampling
        self._compared, self._known, self._notes = compared, known, notes
        self._wheels = WheelDigest()  # the fingerprint's, from the replay's reading of the counts
        self.declared = declared = with_effects(params, effects)
        times = fix_t[compared]
        check_time = float(times[-1])
        self._short = None
        if propagated is Method.SIGMA and track_every is None:
            self._short = read_short_replay(
                log, declared, integration=scheme, at_times=times, check_time=check_time,
                start=begin, watch=self._wheels.add,
            )  # fmt: skip
        self._result: Replay | None = None
        if self._short is None:
            self._result = replay(
                log, declared, propagated, integration=scheme, at_times=times,
                track_every=track_every, check_time=check_time, start=begin,
                watch=self._wheels.add,
            )  # fmt: skip
        #: The run to propagate in a stack; None when it was propagated as it was read.
        self.run = None if self._short is None else self._short.run
        self._linearisation: Linearisation | None = None

    def propagated(self, prop: Propagation | None) -> Replay:
        """The replay of the run, from the stack's propagation of :attr:`run` (None: the
        run was propagated as it was read)."""
        if self._result is None:
            if self._short is None:
                raise ValueError("the run has not been read")
            self._result = self._short.finish(prop)
        return self._result

    def finish(self) -> RunCheck:
        """The check of the run (after :func:`propagate_checks`)."""
        if self._result is None and self.run is not None:
            raise ValueError("the run has not been propagated (propagate_checks)")
        result = self.propagated(None)
        linearisation = self._linearisation
        if linearisation is None:  # not made with a stack's
            linearisation = result.linearisation(self._check_cov, self.confidence)
        return _checked(self, result, linearisation)

    @property
    def _check_cov(self) -> FloatArray:
        """The reference covariance added in the linearisation check: the last fix's."""
        return np.asarray(self.log.fixes.cov[self._compared[-1]])


def begin_check(
    log: Log,
    params: RobotParams,
    method: CheckMethod = DEFAULT_METHOD,
    *,
    integration: Integration | None = None,
    confidence: float = 0.95,
    track_points: int | None = None,
    index: int = 0,
    effects: tuple[EffectName, ...] = DEFAULT_EFFECTS,
    sampling: Sampling | None = None,
    start: StartSpec | None = None,
) -> PendingCheck:
    """The first part of :func:`check_run` (the same arguments and errors): the run read,
    and propagated unless it is a short one that a stack can take (:attr:`PendingCheck.run`)."""
    return PendingCheck(
        log, params, method, integration=integration, confidence=confidence,
        track_points=track_points, index=index, effects=effects, sampling=sampling,
        start=start,
    )  # fmt: skip


def propagate_checks(pending: Sequence[PendingCheck]) -> None:
    """Propagate the runs that wait for it, those of one robot and scheme in one stack."""
    pad_heaps()  # a stack's temporaries are megabytes: no page faults for each again
    groups: dict[tuple[int, tuple[EffectName, ...], Integration], list[PendingCheck]] = {}
    for item in pending:
        if item.run is not None:
            key = (id(item.params), item.effects, item.scheme)
            groups.setdefault(key, []).append(item)
    for items in groups.values():
        runs = [item.run for item in items if item.run is not None]
        props = propagate_stacked(runs, items[0].declared, items[0].scheme)
        checks: dict[float, list[tuple[PendingCheck, Replay]]] = {}
        for item, prop in zip(items, props, strict=True):
            checks.setdefault(item.confidence, []).append((item, item.propagated(prop)))
        for confidence, done in checks.items():  # the linearisation checks, at once too
            pairs = [result.check for _, result in done]
            extra = np.array([item._check_cov for item, _ in done])
            found = check_linearisations(pairs, extra, confidence=confidence)
            for (item, _), linearisation in zip(done, found, strict=True):
                item._linearisation = linearisation


def _checked(plan: PendingCheck, result: Replay, linearisation: Linearisation) -> RunCheck:
    """The check of a run from its replay and its linearisation check (the second part
    of :func:`check_run`)."""
    log, compared, known = plan.log, plan._compared, plan._known
    fixes = log.fixes
    fix_t = fixes.t_s
    method, params, effects, index = plan.method, plan.params, plan.effects, plan.index
    confidence, scheme = plan.confidence, plan.scheme
    odo = np.array(result.at.pose)
    odo[:, 2] = wrap_angle(odo[:, 2])
    shift = result.at.mean - result.at.pose
    ref = fixes.pose[compared]
    cov_odo = result.at.cov
    cov_fix = fixes.cov[compared]
    innovation = ref - (odo + shift)  # NaN in the heading of a fix that does not know it
    innovation[:, 2] = wrap_angle(innovation[:, 2])
    s = cov_odo + cov_fix
    # The x-y test keeps the fix's x-y covariance whatever it knows of the heading; the
    # full-pose test is made only where the fix knows all three axes.
    d2 = mahalanobis_squared(innovation[:, :2], s[:, :2, :2])
    full = known.all(axis=1)
    d2_pose = np.full(compared.size, np.nan)
    if np.any(full):
        d2_pose[full] = mahalanobis_squared(innovation[full], s[full])
    series = FixSeries(
        t_s=readonly_copy(fix_t[compared]),
        odometry=readonly_copy(odo),
        mean_shift=readonly_copy(shift),
        reference=readonly_copy(ref),
        cov_odo=readonly_copy(cov_odo),
        cov_fix=readonly_copy(cov_fix),
        innovation=readonly_copy(innovation),
        d2=readonly_copy(d2),
        d2_pose=readonly_copy(d2_pose),
        known=known,
        sensitivity=result.at.sensitivity,
        random_cov=result.at.random_cov,
        loadings=result.at.loadings,
    )
    sampled = None
    if method is Sampled.MONTECARLO:
        series, sampled = sampled_series(
            result, log, compared, params, effects, plan.sampling or Sampling(), index
        )
    if result.track is not None:
        track_t, track_pose, track_cov = result.track_t_s, result.track.pose, result.track.cov
    else:
        track_t, track_pose, track_cov = np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3))
    return RunCheck(
        source=log.source,
        method=method,
        integration=scheme,
        confidence=confidence,
        start=result.start,
        fixes=series,
        linearisation=linearisation,
        track_t_s=readonly_copy(track_t),
        track_pose=readonly_copy(track_pose),
        track_cov=readonly_copy(track_cov),
        notes=tuple(plan._notes),
        index=index,
        sampled=sampled,
        fingerprint=log_fingerprint(log, params, scheme, plan._wheels),
    )


#: Quanta of :func:`log_fingerprint`: times [s], counts, fix positions [m] and the cosine
#: and sine of fix headings are rounded to these, covariances to :data:`_COV_DIGITS`
#: significant digits.
_TIME_QUANTUM_S = 1e-3
_COUNT_QUANTUM = 1e-3
_POSE_QUANTUM = 1e-6
_COV_DIGITS = 6


#: Samples rounded and digested at a time, so that the digest of a long log costs no
#: copy of it (8 MB of float64 at a time).
_DIGEST_BLOCK = 1 << 20


def _quantised(values: npt.ArrayLike, quantum: float) -> bytes:
    """The values rounded to multiples of ``quantum``, as int64 bytes (NaN: a value of its own)."""
    scaled = np.asarray(values, dtype=np.float64) / quantum
    unknown = np.isnan(scaled)
    q = np.rint(np.where(unknown, 0.0, scaled) if unknown.any() else scaled).astype(np.int64)
    q[unknown] = np.iinfo(np.int64).min
    return q.tobytes()


class _SeriesDigest:
    """The digest of a long (N,) series relative to its first value, rounded, fed block
    by block (the same digest however the series is cut).

    int64 counts are taken relative to their first in int64 (exact), as the step grid
    (:class:`odocov.log.StepGrid`) takes them.
    """

    def __init__(self, quantum: float) -> None:
        self.quantum = quantum
        self.digest = hashlib.blake2b(digest_size=16)
        self.first: npt.NDArray[Any] | None = None

    def add(self, values: npt.NDArray[Any]) -> None:
        if self.first is None:
            self.first = values[:1]
        for i in range(0, values.shape[0], _DIGEST_BLOCK):
            self.digest.update(_quantised(values[i : i + _DIGEST_BLOCK] - self.first, self.quantum))


def _significant(values: npt.ArrayLike, digits: int) -> bytes:
    """The values rounded to ``digits`` significant digits, as float64 bytes."""
    v = np.asarray(values, dtype=np.float64)
    scale = np.zeros_like(v)
    nonzero = v != 0
    scale[nonzero] = np.floor(np.log10(np.abs(v[nonzero]))) - (digits - 1)
    rounded = np.where(nonzero, np.rint(v / 10.0**scale) * 10.0**scale, 0.0)
    return np.asarray(rounded + 0.0, dtype=np.float64).tobytes()  # + 0.0: -0 is 0


class WheelDigest:
    """The wheel data's part of :func:`log_fingerprint`, fed the count blocks in time order.

    A replay feeds it the blocks it reads anyway (``watch`` of
    :func:`odocov.replay.replay`), so that verify reads a log's wheel data once, not a
    second time for the fingerprint.
    """

    def __init__(self) -> None:
        self.series = [_SeriesDigest(q) for q in (_TIME_QUANTUM_S, _COUNT_QUANTUM, _COUNT_QUANTUM)]
        self.samples = 0
        self.t0 = 0.0  # the time of the first sample

    def add(self, block: SampleBlock) -> None:
        """Take the next block of counts."""
        if self.samples == 0 and len(block):
            self.t0 = float(block.t_s[0])
        self.samples += len(block)
        for part, values in zip(self.series, (block.t_s, block.right, block.left), strict=True):
            part.add(values)


def log_fingerprint(
    log: Log,
    params: RobotParams,
    integration: Integration = Integration.ARC,
    wheels: WheelDigest | None = None,
) -> str:
    """A digest of what a log gives verify: its encoder counts and its reference fixes.

    The wheel data are taken as the counts they become, block by block
    (:func:`odocov.wheels.count_blocks`: int64 counter readings, wheel angles [rad] and
    odometry tracks alike; a long log is not held), relative to the first sample, with
    the sample times relative to it; the fixes by time, known axes, pose (the heading by
    its cosine and sine, so that a heading unwrapped in one file and wrapped in another
    is the same) and covariance. Values are rounded before they are digested (times to
    1 ms, counts to 1/1000 of a count, fix positions and the cosine and sine of their
    headings to 1e-6, covariances to 6 significant digits), so the same run read from
    CSV, MCAP or a ROS bag -- integer counts in one, angles in float64 in another,
    seconds written with 9 decimals or stamped in nanoseconds -- gives the same
    digest, and two runs that differ by a count anywhere do not.

    Args:
        log: the run.
        params: n0 (wheel angles) and the nominal parameters (odometry tracks).
        integration: the scheme an odometry track is rebuilt with.
        wheels: the digest of the log's count blocks (:func:`odocov.wheels.count_blocks`
            with these params and integration), fed already; None: they are read here.

    Returns:
        A hex digest (32 characters).
    """
    if wheels is None:
        wheels = WheelDigest()
        for block in count_blocks(log.wheels, params, integration=integration):
            wheels.add(block)
    digest = hashlib.blake2b(digest_size=16)
    digest.update(np.array([wheels.samples, len(log.fixes)], dtype=np.int64).tobytes())
    for part in wheels.series:  # the times, the right and the left counts
        digest.update(part.digest.digest())
    fixes = log.fixes
    digest.update(_quantised(fixes.t_s - wheels.t0, _TIME_QUANTUM_S))
    digest.update(fixes.known.tobytes())
    # Headings as their cosine and sine: the same heading unwrapped (a CSV) or from a
    # quaternion (a bag) is the same, on either side of +-pi.
    heading = fixes.pose[:, 2]
    digest.update(_quantised(fixes.pose[:, :2], _POSE_QUANTUM))
    digest.update(_quantised(np.stack([np.cos(heading), np.sin(heading)]), _POSE_QUANTUM))
    digest.update(_significant(fixes.cov, _COV_DIGITS))
    return digest.hexdigest()


def sampled_series(
    result: Replay,
    log: Log,
    compared: npt.NDArray[np.intp],
    params: RobotParams,
    effects: tuple[EffectName, ...],
    sampling: Sampling,
    index: int,
) -> tuple[FixSeries, SampledFixes]:
    """The tests at a run's compared fixes from Monte Carlo runs (``--method montecarlo``).

    Every run draws its parameters (with the effects), its start pose from the start
    fix's covariance and the model noise of every step, and is re-integrated over the
    replayed counts (:func:`odocov.montecarlo.sampling.sample_runs`); each fix is then
    tested against the runs plus its own noise (:func:`odocov.montecarlo.endpoint.
    sampled_fix_tests`). The series holds the runs' mean (as the odometry plus a mean
    shift), their covariance as C_odo, and the chi-square d2 of each p-value, so that
    the set statistics and every report read it as an ellipse test.

    Args:
        result: the run replayed with the exact method (its counts, start and fix steps).
        log: the run's log (its fixes).
        compared: (K,) indices of the compared fixes in ``log.fixes``.
        params: the declared params.
        effects: what the runs' parameters are drawn from.
        sampling: the number of runs, the seed and the threads.
        index: the log's place in the input (it chooses the log's random stream).
    """
    from odocov.montecarlo.sampling import sample_runs  # only for this method

    # The runs need every step's counts: the whole series, held (a long log is read whole).
    counts = encoder_counts(log.wheels, params, integration=result.integration)
    series = steps_from(counts, result.start.t_s, result.at_t_s)
    rng = sampling.generator(index)
    runs = sample_runs(
        series.n_right, series.n_left, params, rng=rng, samples=sampling.samples,
        integration=result.integration, effects=effects, pose0=result.start.pose,
        cov0=result.start.cov, model_noise=True, at=series.marks, threads=sampling.threads,
    )  # fmt: skip
    ref = log.fixes.pose[compared]
    cov_fix = log.fixes.cov[compared]
    tests = sampled_fix_tests(runs, series.marks, ref, cov_fix, rng)
    odometry = np.array(runs.nominal)
    odometry[:, 2] = wrap_angle(odometry[:, 2])
    shift = tests.mean - runs.nominal
    innovation = ref - (odometry + shift)
    innovation[:, 2] = wrap_angle(innovation[:, 2])
    fixes = FixSeries(
        t_s=readonly_copy(log.fixes.t_s[compared]),
        odometry=readonly_copy(odometry),
        mean_shift=readonly_copy(shift),
        reference=readonly_copy(ref),
        cov_odo=readonly_copy(tests.cov),
        cov_fix=readonly_copy(cov_fix),
        innovation=readonly_copy(innovation),
        d2=readonly_copy(tests.d2),
        d2_pose=readonly_copy(tests.d2_pose),
        known=log.fixes.known[compared],
    )
    return fixes, tests


@dataclass(frozen=True)
class SetStatistics:
    """Statistics of the endpoint tests over a set of runs.

    Attributes:
        runs: n, the number of runs.
        inside: n - m, endpoints inside their x-y ellipse.
        confidence: p.
        alpha: significance level of the binomial test and of the ANEES bounds.
        strict: whether any endpoint outside fails the set.
        threshold: chi2_2(p), the d2 limit of the ellipse.
        inside_rate: (n - m) / n.
        inside_rate_interval: Clopper-Pearson interval of the inside probability at 1 - alpha.
        p_value: P(X >= m) for X ~ Binomial(n, 1 - p): H0 "at most 1 - p outside".
        anees: mean endpoint d2 (2 when the declared uncertainty is right).
        anees_bounds: (lower, upper) two-sided bounds at alpha: chi2_{2n}(alpha/2) / n,
            chi2_{2n}(1 - alpha/2) / n.
        consistency: where ANEES lies relative to its bounds.
        verdict: PASS or FAIL.
        reasons: one line per reason for a FAIL (empty on PASS).
    """

    runs: int
    inside: int
    confidence: float
    alpha: float
    strict: bool
    threshold: float
    inside_rate: float
    inside_rate_interval: tuple[float, float]
    p_value: float
    anees: float
    anees_bounds: tuple[float, float]
    consistency: Consistency
    verdict: Verdict
    reasons: tuple[str, ...]

    @property
    def outside(self) -> int:
        """m, endpoints outside their ellipse."""
        return self.runs - self.inside

    @property
    def anees_dof(self) -> int:
        """Degrees of freedom of one run's NEES (the x-y test)."""
        return DOF_XY


def set_statistics(
    d2: npt.ArrayLike,
    *,
    confidence: float = 0.95,
    alpha: float = 0.05,
    strict: bool = False,
) -> SetStatistics:
    """Binomial verdict and ANEES over the endpoint x-y d2 of n runs.

    The set fails when the one-sided binomial test rejects "P(outside) <= 1 - p"
    at ``alpha`` (p-value P(X >= m | n, 1 - p) below alpha), or with ``strict``
    when any endpoint is outside. A single run passes if and only if it is inside.
    ANEES is a finding, not part of the verdict.

    Args:
        d2: (n,) endpoint x-y squared Mahalanobis distances, n >= 1 (inf allowed).
        confidence: p of the ellipses, in (0, 1).
        alpha: significance level, in (0, 1).
        strict: fail on any endpoint outside.

    Raises:
        ValueError: no runs, a NaN d2, or a probability outside (0, 1).
    """
    check_probability("confidence", confidence)
    check_probability("alpha", alpha)
    values = np.asarray(d2, dtype=np.float64).reshape(-1)
    n = int(values.shape[0])
    if n == 0:
        raise ValueError("set statistics need at least one run")
    if np.any(np.isnan(values)):
        raise ValueError("d2 holds NaN")
    threshold = chi2_quantile(confidence, DOF_XY)
    inside = int(np.count_nonzero(values <= threshold))
    outside = n - inside
    p_out = 1.0 - confidence
    p_value = binomial_sf(outside, n, p_out)  # P(X >= m) for X ~ Binomial(n, 1 - p)
    ci_low, ci_high = clopper_pearson(inside, n, 1.0 - alpha)
    anees = float(np.mean(values))
    dof = DOF_XY * n
    lower = chi2_quantile(alpha / 2.0, dof) / n
    upper = chi2_quantile(1.0 - alpha / 2.0, dof) / n
    if anees > upper:
        consistency = Consistency.OVERCONFIDENT
    elif anees < lower:
        consistency = Consistency.CONSERVATIVE
    else:
        consistency = Consistency.CONSISTENT

    reasons = []
    pct = f"{100 * confidence:g} %"
    if n == 1:
        if outside:
            reasons.append(f"the endpoint is outside its {pct} ellipse (d2 {values[0]:.3g})")
    else:
        if p_value < alpha:
            reasons.append(
                f"{outside} of {n} endpoints outside their {pct} ellipses: more than"
                f" {100 * p_out:g} % outside (binomial p = {p_value:.3g} < alpha = {alpha:g})"
            )
        if strict and outside:
            reasons.append(f"--strict: {outside} of {n} endpoints outside their {pct} ellipses")
    return SetStatistics(
        runs=n,
        inside=inside,
        confidence=confidence,
        alpha=alpha,
        strict=strict,
        threshold=threshold,
        inside_rate=inside / n,
        inside_rate_interval=(ci_low, ci_high),
        p_value=p_value,
        anees=anees,
        anees_bounds=(lower, upper),
        consistency=consistency,
        verdict=Verdict.FAIL if reasons else Verdict.PASS,
        reasons=tuple(reasons),
    )


@dataclass(frozen=True)
class SameRobot:
    """The runs of one vehicle tested together (:mod:`odocov.joint`): ``--same-robot``.

    The runs share one parameter error, so their innovations are correlated through
    A_i C_p A_j^T; the stacked statistic of every run's endpoint x-y innovation is
    chi-square with 2 R degrees of freedom (R runs) when the declared uncertainty is
    right, and its one-sided test at alpha is the verdict. The full pose at the
    endpoints and every compared fix are tested the same way and reported beside it.

    Attributes:
        endpoints: the stacked x-y endpoint innovations (the verdict).
        endpoints_pose: the stacked endpoint innovations of every known axis.
        every_fix: every compared fix of every run, every known axis.
        consistency: where the endpoints' d2 lies against its two-sided bounds.
        strict: whether any endpoint outside its own ellipse fails the set as well.
        verdict: PASS or FAIL.
        reasons: one line per reason for a FAIL.
    """

    endpoints: StackedTest
    endpoints_pose: StackedTest
    every_fix: StackedTest
    consistency: Consistency
    strict: bool
    verdict: Verdict
    reasons: tuple[str, ...]


@dataclass(frozen=True)
class VerifyResult:
    """Verification of a set of logs.

    Attributes:
        runs: the independent runs that could be checked, in input order (the set
            statistics are over these).
        failures: the logs that could not, in input order.
        method: the propagation method.
        integration: the scheme of each step.
        confidence: p of the tests.
        statistics: the set statistics over ``runs``, None when there are none.
        copies: the logs that repeat the counts and fixes of one of ``runs``, in input
            order (counted once).
        same_robot: the stacked test of the runs as one vehicle's (:func:`with_same_robot`),
            None when the runs are taken as independent.
    """

    runs: tuple[RunCheck, ...]
    failures: tuple[LogFailure, ...]
    method: CheckMethod
    integration: Integration
    confidence: float
    statistics: SetStatistics | None
    copies: tuple[LogCopy, ...] = ()
    same_robot: SameRobot | None = None

    @property
    def verdict(self) -> Verdict:
        """The set's verdict (the stacked test's for one vehicle); NONE when no log could
        be checked."""
        if self.statistics is None:
            return Verdict.NONE
        if self.same_robot is not None:
            return self.same_robot.verdict
        return self.statistics.verdict

    @property
    def reasons(self) -> tuple[str, ...]:
        """One line per reason for a FAIL (empty on PASS)."""
        if self.same_robot is not None:
            return self.same_robot.reasons
        return () if self.statistics is None else self.statistics.reasons

    @property
    def logs(self) -> int:
        """How many logs the set holds: runs, copies and failures."""
        return len(self.runs) + len(self.copies) + len(self.failures)

    @property
    def verified(self) -> int:
        """How many logs were verified (runs and their copies)."""
        return len(self.runs) + len(self.copies)

    @property
    def d2(self) -> FloatArray:
        """(n,) endpoint x-y d2 of the runs."""
        return np.array([r.d2 for r in self.runs], dtype=np.float64)

    @property
    def pose_tested(self) -> int:
        """Runs whose endpoint fix knows its heading (the full-pose test was made)."""
        return sum(r.endpoint.pose_tested for r in self.runs)

    @property
    def pose_inside(self) -> int:
        """Runs whose endpoint is inside its full-pose ellipsoid (of those tested)."""
        return sum(bool(r.endpoint.inside_pose) for r in self.runs)


def find_copies(runs: Sequence[RunCheck]) -> tuple[list[RunCheck], list[LogCopy]]:
    """Split runs into independent runs and copies of them, by their fingerprints.

    The first run of each fingerprint (in input order) is the independent one; a run
    without a fingerprint is never a copy.

    Returns:
        The independent runs and the copies, both in input order.
    """
    first: dict[str, RunCheck] = {}
    independent, copies = [], []
    for run in sorted(runs, key=lambda r: r.index):
        original = first.get(run.fingerprint) if run.fingerprint else None
        if original is None:
            independent.append(run)
            if run.fingerprint:
                first[run.fingerprint] = run
        else:
            copies.append(LogCopy(run, original.source, original.index))
    return independent, copies


def summarize(
    runs: Sequence[RunCheck],
    failures: Sequence[LogFailure] = (),
    *,
    method: CheckMethod = DEFAULT_METHOD,
    integration: Integration | None = None,
    confidence: float = 0.95,
    alpha: float = 0.05,
    strict: bool = False,
) -> VerifyResult:
    """Gather checked runs and failed logs into a result with its set statistics.

    Runs and failures are ordered by their ``index`` (input order). A run whose endpoint
    d2 is not a number (NaN in its log or its results) becomes a failure of its own
    rather than making the set statistics impossible (:func:`odocov.guard.check_run_finite`
    finds such runs earlier, with the place named). A run with the fingerprint of an
    earlier one (the same counts and fixes, :func:`log_fingerprint`) is a copy: reported,
    and counted once (:func:`find_copies`).

    Raises:
        ValueError: a run was tested at another confidence, with another method or
            another integration scheme (default: the method's).
    """
    scheme = default_integration(propagation_of(method)) if integration is None else integration
    for run in runs:
        same = run.method is method and run.integration is scheme
        if run.confidence != confidence or not same:
            raise ValueError(
                f"{run.source}: checked with {run.method.value} ({run.integration.value})"
                f" at {run.confidence}, expected {method.value} ({scheme.value}) at {confidence}"
            )
    failures = [*failures] + [
        LogFailure(r.source, f"{r.source}: the endpoint d2 is not a number", r.index)
        for r in runs
        if math.isnan(r.d2)
    ]
    ordered, copies = find_copies([r for r in runs if not math.isnan(r.d2)])
    statistics = (
        set_statistics([r.d2 for r in ordered], confidence=confidence, alpha=alpha, strict=strict)
        if ordered
        else None
    )
    return VerifyResult(
        runs=tuple(ordered),
        failures=tuple(sorted(failures, key=lambda f: f.index)),
        method=method,
        integration=scheme,
        confidence=confidence,
        statistics=statistics,
        copies=tuple(copies),
    )


def _run_block(run: RunCheck, fixes: slice, axes: int) -> RunBlock:
    """The stacked block of a run: the chosen fixes, the known axes among the first ``axes``."""
    f = run.fixes
    if f.sensitivity is None or f.random_cov is None:
        raise ValueError(
            f"{run.source}: checked with the {run.method.value} method, which carries no"
            " sensitivities A_k; the same-robot test needs the exact or sigma method"
        )
    # A fix's own block is C_fix: the parameter part is carried for all runs at once (A_k,
    # or the sigma points' loadings U_k), the random part across fixes.
    loadings = None if f.loadings is None else f.loadings[fixes]
    known = f.known[fixes] & np.isfinite(f.innovation[fixes]) & (np.arange(3) < axes)
    return run_block(
        f.odometry[fixes, :2], f.innovation[fixes], f.sensitivity[fixes], f.random_cov[fixes],
        f.cov_fix[fixes], known, loadings,
    )  # fmt: skip


def same_robot_statistics(
    runs: Sequence[RunCheck],
    cov_params: npt.ArrayLike,
    *,
    alpha: float = 0.05,
    strict: bool = False,
) -> SameRobot:
    """The stacked tests of runs that share one parameter error (one vehicle).

    Args:
        runs: runs checked with the exact or sigma method.
        cov_params: (3, 3) C_p the runs were checked with (``RobotParams.cov_params``).
        alpha: significance level of the tests and of the two-sided bounds.
        strict: fail as well when any endpoint is outside its own ellipse.

    Raises:
        ValueError: no runs, a run checked with the paper's method, or alpha outside (0, 1).
    """
    check_probability("alpha", alpha)
    if not runs:
        raise ValueError("the same-robot test needs at least one run")
    c = np.asarray(cov_params, dtype=np.float64)
    end, every = slice(-1, None), slice(None)
    tests = [
        stacked_test([_run_block(r, end, DOF_XY) for r in runs], c, alpha),
        stacked_test([_run_block(r, end, DOF_POSE) for r in runs], c, alpha),
        stacked_test([_run_block(r, every, DOF_POSE) for r in runs], c, alpha),
    ]
    test = tests[0]
    if test.d2 > test.upper:
        consistency = Consistency.OVERCONFIDENT
    elif test.d2 < test.lower:
        consistency = Consistency.CONSERVATIVE
    else:
        consistency = Consistency.CONSISTENT
    reasons = []
    if test.rejected:
        reasons.append(
            f"the stacked test of the {test.runs} runs as one vehicle's rejects the declared"
            f" uncertainty: d2 = {test.d2:.4g} on {test.dof} degrees of freedom, p ="
            f" {test.p_value:.3g} < alpha = {alpha:g}"
        )
    outside = sum(not r.inside for r in runs)
    if strict and outside:
        confidence = runs[0].confidence
        reasons.append(
            f"--strict: {outside} of {len(runs)} endpoints outside their"
            f" {100 * confidence:g} % ellipses"
        )
    return SameRobot(
        endpoints=tests[0],
        endpoints_pose=tests[1],
        every_fix=tests[2],
        consistency=consistency,
        strict=strict,
        verdict=Verdict.FAIL if reasons else Verdict.PASS,
        reasons=tuple(reasons),
    )


def with_same_robot(result: VerifyResult, params: RobotParams) -> VerifyResult:
    """The verification of runs of one vehicle: ``result`` with its stacked test added.

    The verdict becomes the stacked test's (:func:`same_robot_statistics`, at the set's
    alpha and strictness); the set statistics stay as they were, for independent runs.

    Args:
        result: the runs, checked with ``params`` by the exact or sigma method.
        params: the params they were checked with (C_p of the shared parameter error).

    Raises:
        ValueError: a run was checked with the paper's method.
    """
    s = result.statistics
    if s is None:
        return result
    same = same_robot_statistics(result.runs, params.cov_params, alpha=s.alpha, strict=s.strict)
    return dataclasses.replace(result, same_robot=same)
