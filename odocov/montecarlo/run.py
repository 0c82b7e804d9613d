"""``odocov montecarlo``: Monte Carlo of a log against its propagations (the paper's sec. III).

:func:`montecarlo` draws the runs (:mod:`odocov.montecarlo.sampling`), propagates the
same counts with the paper, exact and sigma methods in the same integration scheme,
and compares them (:mod:`odocov.montecarlo.compare`) at the endpoint and at chosen
times. As in the paper, the runs draw the parameters only -- the model uncertainty and
the start covariance cannot be verified by simulation (sec. I) and are left out of the
propagations too -- unless ``model_noise`` asks for both in the runs and in the
propagations. The result also holds what the figures need: the runs' endpoints, the
propagation along the run with and without model uncertainty (the paper's Fig. 10), and, when
asked for, the deterministic envelope check (Figs. 2-3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov.errors import LogFormatError
from odocov.log import Log, steps_from
from odocov.montecarlo.compare import (
    CovarianceComparison,
    Envelope,
    Normality,
    compare_covariance,
    envelope_check,
    marginal_normality,
    normality_test,
)
from odocov.montecarlo.sampling import KEEP_RUNS, Samples, sample_runs
from odocov.params import DEFAULT_EFFECTS, EffectName, ModelUncertainty, RobotParams, with_effects
from odocov.propagation import (
    DEFAULT_METHOD,
    Integration,
    Method,
    Propagation,
    default_integration,
    propagate,
    with_sigma_points,
)
from odocov.replay import Start, StartSpec, run_start
from odocov.wheels import encoder_counts

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

__all__ = ["COMPARED_METHODS", "MonteCarloRun", "Point", "Track", "montecarlo"]

#: The propagations compared with Monte Carlo, in report order.
COMPARED_METHODS = (Method.PAPER, Method.EXACT, Method.SIGMA)
#: Points along the run where Monte Carlo is also sampled for the track figure.
MC_TRACK_POINTS = 16
#: Runs whose x-y spread is below this fraction of the distance travelled end at one
#: point up to rounding (a forward-and-back run without model noise, the paper's sec. IV):
#: relative measures against that spread mean nothing.
NO_SPREAD = 1e-9


@dataclass(frozen=True)
class Point:
    """Monte Carlo against the propagations at one point of the run.

    Attributes:
        t_s: the time [s].
        step: its step index.
        nominal: (3,) the dead-reckoned pose with the nominal parameters.
        mean: (3,) the runs' mean pose.
        cov: (3, 3) the runs' sample covariance.
        standard_errors: (3, 3) the standard errors of ``cov``'s entries.
        propagated: {method: (mean (3,), cov (3, 3))} each propagation's answer.
        comparison: {method: its comparison with ``cov``}.
        normality_xy: the normality test of the runs' x-y positions (their d2).
        normality: the normality test of the runs' full poses (their d2).
        marginal: the normality tests of x, y and theta one at a time.
        travelled_m: the nominal run's distance travelled up to this point [m].
    """

    t_s: float
    step: int
    nominal: FloatArray
    mean: FloatArray
    cov: FloatArray
    standard_errors: FloatArray
    propagated: dict[Method, tuple[FloatArray, FloatArray]]
    comparison: dict[Method, CovarianceComparison]
    normality_xy: Normality
    normality: Normality
    marginal: tuple[Normality, Normality, Normality]
    travelled_m: float

    @property
    def spread_m(self) -> float:
        """The runs' largest x-y standard deviation [m]."""
        return float(np.sqrt(max(float(np.linalg.eigvalsh(self.cov[:2, :2])[-1]), 0.0)))

    @property
    def no_spread(self) -> bool:
        """The runs end at one point up to rounding (NO_SPREAD of the distance travelled)."""
        return self.spread_m <= NO_SPREAD * max(self.travelled_m, 1.0)


@dataclass(frozen=True)
class Track:
    """The covariance along the run with and without model uncertainty (the paper's Fig. 10).

    Attributes:
        method: the method propagated.
        t_s: (T,) times of the track points [s].
        pose: (T, 3) the dead-reckoned poses.
        cov_parameters: (T, 3, 3) C with the parameters' uncertainty only (C_xi = 0, C_0 = 0).
        cov_model: (T, 3, 3) C with the declared model uncertainty and start covariance too.
        mc_t_s: (S,) times where Monte Carlo was sampled too.
        mc_cov: (S, 3, 3) the runs' sample covariance there.
    """

    method: Method
    t_s: FloatArray
    pose: FloatArray
    cov_parameters: FloatArray
    cov_model: FloatArray
    mc_t_s: FloatArray
    mc_cov: FloatArray


@dataclass(frozen=True)
class MonteCarloRun:
    """A Monte Carlo verification of one log's propagation.

    Attributes:
        source: the log.
        method: the method asked for (its default integration applies; the track uses it).
        integration: the scheme of the runs and of every propagation.
        effects: what the runs' parameters were drawn from.
        model_noise: whether the runs also drew the model noise and the start pose.
        samples: M.
        steps: N, the steps of the run.
        start: where the run starts.
        params: the params the propagations used (the effects' C_p; no model
            uncertainty unless ``model_noise``).
        points: the endpoint first, then the times asked for.
        declared: the exact method with the declared C_p alone at the endpoint (the
            paper's "propagation only" ellipse of Figs. 8-9), when effects other than
            ``normal`` are drawn; else None.
        cloud: (m, 3) the first runs' endpoints minus the nominal one (m <= keep).
        track: the covariance along the run (with ``track_points``), or None.
        envelope: the deterministic check (with ``envelope_k``), or None.
    """

    source: str
    method: Method
    integration: Integration
    effects: tuple[EffectName, ...]
    model_noise: bool
    samples: int
    steps: int
    start: Start
    params: RobotParams
    points: tuple[Point, ...]
    declared: Propagation | None
    cloud: FloatArray
    track: Track | None
    envelope: Envelope | None

    @property
    def endpoint(self) -> Point:
        """The comparison at the last encoder sample."""
        return self.points[0]


def _propagations(
    nr: FloatArray,
    nl: FloatArray,
    params: RobotParams,
    integration: Integration,
    start: Start,
    cov0: FloatArray,
    index: IndexArray,
) -> dict[Method, Propagation]:
    """The paper, exact and sigma methods at the wanted steps, in one scheme."""

    def run(method: Method) -> Propagation:
        return propagate(
            nr,
            nl,
            params,
            method=method,
            integration=integration,
            pose0=start.pose,
            cov0=cov0,
            at=index,
        )

    exact = run(Method.EXACT)
    return {
        Method.PAPER: run(Method.PAPER),
        Method.EXACT: exact,
        Method.SIGMA: with_sigma_points(exact, nr, nl, params, pose0=start.pose),
    }


def montecarlo(
    log: Log,
    params: RobotParams,
    *,
    rng: np.random.Generator,
    samples: int = 100_000,
    effects: Sequence[EffectName] = DEFAULT_EFFECTS,
    method: Method = DEFAULT_METHOD,
    integration: Integration | None = None,
    at_times: npt.ArrayLike = (),
    model_noise: bool = False,
    envelope_k: float | None = None,
    track_points: int | None = None,
    keep: int = KEEP_RUNS,
    threads: int | None = None,
    start: StartSpec | None = None,
) -> MonteCarloRun:
    """Monte Carlo of a log against the paper, exact and sigma propagations (the paper's sec. III).

    Args:
        log: the run; it starts as in replay (:func:`odocov.replay.run_start`).
        params: declared parameters, their uncertainty and the effects.
        rng: where the runs' numbers come from.
        samples: M, the runs (at least 10, for the normality test).
        effects: what the runs' parameters are drawn from.
        method: the method whose default integration applies, drawn in the track.
        integration: the scheme of the runs and of the propagations.
        at_times: (K,) more times [s] to compare at, besides the endpoint.
        model_noise: draw the start pose (C_0 of the first fix) and the model noise in
            every run, and keep both in the propagations.
        envelope_k: run the deterministic check at +-k sigma (e.g. 2).
        track_points: about this many points along the run for the track figure.
        keep: keep at most this many runs' poses (normality, standard errors, cloud).
        threads: chunks of runs worked on at once (default: every core).
        start: how the run starts (the start flags); None: at its first fix, else at
            zero.

    Raises:
        LogFormatError: the start or a time lies outside the encoder log.
        StartError: the run cannot start as asked (:func:`odocov.replay.run_start`).
        ParamsError: an effect the params have no section for.
        ValueError: fewer than 10 samples.
    """
    if samples < 10:
        raise ValueError(f"Monte Carlo needs at least 10 runs, got {samples}")
    chosen = tuple(dict.fromkeys(effects))
    scheme = default_integration(method) if integration is None else integration
    begin = run_start(log, start=start)
    wanted = np.asarray(at_times, dtype=np.float64).reshape(-1)
    try:
        counts = encoder_counts(log.wheels, params, integration=scheme)
        series = steps_from(counts, begin.t_s, wanted)
    except LogFormatError as err:
        raise LogFormatError(f"{log.source}: {err}") from None
    nr, nl, n = series.n_right, series.n_left, series.steps
    points = np.concatenate(([n], series.marks)).astype(np.intp)
    track_index = np.zeros(0, dtype=np.intp)
    mc_track = np.zeros(0, dtype=np.intp)
    if track_points is not None and n > 0:
        track_index = np.unique(np.round(np.linspace(0, n, max(2, track_points))).astype(np.intp))
        mc_track = np.unique(np.round(np.linspace(0, n, MC_TRACK_POINTS + 1)).astype(np.intp)[1:])

    runs = sample_runs(
        nr,
        nl,
        params,
        rng=rng,
        samples=samples,
        integration=scheme,
        effects=chosen,
        pose0=begin.pose,
        cov0=begin.cov,
        model_noise=model_noise,
        at=np.concatenate((points, mc_track)),
        keep_at=points,
        keep=keep,
        threads=threads,
    )
    effective = with_effects(params, chosen)
    compared = effective if model_noise else effective.with_uncertainty(model=ModelUncertainty())
    cov0 = begin.cov if model_noise else np.zeros((3, 3))
    props = _propagations(nr, nl, compared, scheme, begin, cov0, points)
    rr, rl = params.right_wheel_radius_m, params.left_wheel_radius_m
    scale = 2.0 * np.pi / params.counts_per_revolution
    travelled = np.concatenate(([0.0], np.cumsum(np.abs(0.5 * scale * (rr * nr + rl * nl)))))
    result_points = tuple(
        _point(float(series.t_s[step]), int(step), row, runs, props, float(travelled[step]))
        for row, step in enumerate(points)
    )
    declared = None
    if chosen != DEFAULT_EFFECTS:
        alone = params.with_uncertainty(model=ModelUncertainty())
        declared = propagate(
            nr, nl, alone, method=Method.EXACT, integration=scheme, pose0=begin.pose, cov0=cov0
        )
    track = None
    if track_index.size:
        track = _track(
            nr,
            nl,
            effective,
            method,
            scheme,
            begin,
            track_index,
            series.t_s,
            runs,
            points.shape[0],
            mc_track,
        )
    envelope = None
    if envelope_k is not None:
        envelope = envelope_check(
            nr, nl, effective, k=envelope_k, integration=scheme, pose0=begin.pose
        )
    cloud = runs.kept_at(int(n))
    return MonteCarloRun(
        source=log.source,
        method=method,
        integration=scheme,
        effects=chosen,
        model_noise=model_noise,
        samples=runs.count,
        steps=n,
        start=begin,
        params=compared,
        points=result_points,
        declared=declared,
        cloud=cloud,
        track=track,
        envelope=envelope,
    )


def _point(
    t_s: float,
    step: int,
    row: int,
    runs: Samples,
    props: dict[Method, Propagation],
    travelled_m: float,
) -> Point:
    """The comparison at one point (``row`` of the propagations and of the runs)."""
    se = runs.standard_errors(step)
    cov = np.asarray(runs.cov[row])
    kept = runs.kept_at(step)
    return Point(
        t_s=t_s,
        step=step,
        nominal=np.asarray(runs.nominal[row]),
        mean=np.asarray(runs.mean[row]),
        cov=cov,
        standard_errors=se,
        propagated={m: (p.mean[row], p.cov[row]) for m, p in props.items()},
        comparison={m: compare_covariance(p.cov[row], cov, se) for m, p in props.items()},
        normality_xy=normality_test(kept[:, :2]),
        normality=normality_test(kept),
        marginal=(
            marginal_normality(kept[:, 0]),
            marginal_normality(kept[:, 1]),
            marginal_normality(kept[:, 2]),
        ),
        travelled_m=travelled_m,
    )


def _track(
    nr: FloatArray,
    nl: FloatArray,
    params: RobotParams,
    method: Method,
    scheme: Integration,
    start: Start,
    index: IndexArray,
    t_s: FloatArray,
    runs: Samples,
    first_mc_row: int,
    mc_index: IndexArray,
) -> Track:
    """The track of the chosen method with the declared model and C_0, and without them."""
    none = params.with_uncertainty(model=ModelUncertainty())
    with_model, without = (
        propagate(nr, nl, p, method=method, integration=scheme, pose0=start.pose, cov0=c0, at=index)
        for p, c0 in ((params, start.cov), (none, None))
    )
    return Track(
        method=method,
        t_s=t_s[index],
        pose=with_model.pose,
        cov_parameters=without.cov,
        cov_model=with_model.cov,
        mc_t_s=t_s[mc_index],
        mc_cov=np.asarray(runs.cov[first_mc_row:]),
    )
