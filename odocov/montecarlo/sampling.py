"""Monte Carlo runs of a recorded log: what each run draws, and the sample statistics.

Each run draws its parameters once (the paper's eq. 6 and 8) -- ``normal``: eps ~ N(0, C_p)
with the declared correlation; ``thermal`` and ``load``: one u uniform in [-1, 1] moving
the parameters by u v, v their variation at +max_delta -- and re-integrates the same
recorded counts with the same scheme as the propagation it is compared with
(:mod:`odocov.montecarlo.kernel`). With ``model_noise`` it also draws its start pose from
the start covariance C_0 and the model uncertainty on every step, so that it samples
everything the exact method's C_k describes.

Runs are drawn in streams of :data:`STREAM_RUNS`: run i takes its numbers from the
(i // STREAM_RUNS)-th child of the generator, always in the same order. So the results
depend on the seed and the number of runs only -- not on how the work is split into
chunks or over how many threads -- and the first M runs of a larger set are the runs of
a set of M. Memory stays bounded for any number of runs and any log length: a chunk of
runs at a time, blocks of steps inside it, and at most ``keep`` runs' poses kept (for
the normality test, the p-values and the figures; the mean and covariance use all).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from odocov._arrays import step_indices
from odocov._cpus import usable_cpus
from odocov.montecarlo.kernel import (
    BlockPlan,
    ModelNoise,
    RunPath,
    direct_deviations,
    make_plan,
    series_deviations,
)
from odocov.params import DEFAULT_EFFECTS, EffectName, RobotParams, check_effects, effect_of
from odocov.propagation.kinematics import Integration, dead_reckon

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

__all__ = [
    "KEEP_RUNS",
    "STREAM_RUNS",
    "Samples",
    "default_threads",
    "draw_parameters",
    "sample_runs",
    "symmetric_root",
]

#: Runs drawn from one child generator (the unit of reproducibility, and of work).
STREAM_RUNS = 1 << 13
#: Runs whose poses are kept at most (for the normality test, p-values and figures):
#: 10^6 runs at K points take 24 K MB.
KEEP_RUNS = 1_000_000


def default_threads() -> int:
    """The CPU cores this process may use."""
    return usable_cpus()


def symmetric_root(cov: npt.ArrayLike) -> FloatArray:
    """S with S S^T = cov, by eigen-decomposition (a singular covariance is fine)."""
    c = np.asarray(cov, dtype=np.float64)
    values, vectors = np.linalg.eigh(0.5 * (c + c.T))
    return np.asarray((vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T)


def draw_parameters(
    params: RobotParams,
    effects: Sequence[EffectName],
    count: int,
    rng: np.random.Generator,
) -> FloatArray:
    """[RR, RL, b] of ``count`` runs (the paper's eq. 6 and 8).

    The draws, in this order: for ``normal`` a (count, 3) standard normal z with
    eps = S z (S S^T = C_p); for ``thermal`` and then ``load`` a (count,) u uniform in
    [-1, 1] with eps = u v. The effects add up.

    Args:
        params: the nominal parameters, C_p and the [thermal] / [load] effects.
        effects: what the runs see.
        count: the number of runs.
        rng: where the numbers come from.

    Returns:
        (count, 3) parameters [m].

    Raises:
        ParamsError: an effect the params have no section for.
    """
    chosen = set(effects)
    check_effects(params, chosen, "params")
    rows = np.zeros((count, 3))
    if EffectName.NORMAL in chosen:
        rows += rng.standard_normal((count, 3)) @ symmetric_root(params.cov_params).T
    for name in (EffectName.THERMAL, EffectName.LOAD):
        effect = effect_of(params, name)
        if name in chosen and effect is not None:
            rows += rng.uniform(-1.0, 1.0, count)[:, None] * effect.variation[None, :]
    return np.asarray(rows + params.nominal[None, :])


@dataclass(frozen=True)
class Samples:
    """Monte Carlo runs of one log at chosen steps: their mean, covariance and poses.

    Attributes:
        integration: the scheme every run was re-integrated with.
        effects: what the parameters were drawn from.
        model_noise: whether the start pose and the model noise were drawn too.
        count: M, the number of runs.
        index: (K,) step indices 0..N of the rows below.
        nominal: (K, 3) the nominal run's poses (the dead-reckoned pose) [m, m, rad].
        mean: (K, 3) the runs' mean pose (heading unwrapped).
        cov: (K, 3, 3) the runs' sample covariance (divisor M - 1).
        kept: (J, m, 3) the first m = min(M, keep) runs' poses minus ``nominal`` at the
            steps ``kept_index`` (J of them).
        kept_index: (J,) the steps whose poses are kept.
    """

    integration: Integration
    effects: tuple[EffectName, ...]
    model_noise: bool
    count: int
    index: IndexArray
    nominal: FloatArray
    mean: FloatArray
    cov: FloatArray
    kept: FloatArray
    kept_index: IndexArray

    @property
    def mean_shift(self) -> FloatArray:
        """(K, 3) mean minus nominal pose."""
        return np.asarray(self.mean - self.nominal)

    def kept_at(self, step: int) -> FloatArray:
        """(m, 3) the kept runs' poses minus the nominal one at a step of ``kept_index``."""
        rows = np.flatnonzero(self.kept_index == step)
        if rows.size == 0:
            raise ValueError(f"the poses at step {step} were not kept")
        return np.asarray(self.kept[rows[0]])

    def standard_errors(self, step: int) -> FloatArray:
        """(3, 3) standard errors of the sample covariance's entries at a kept step.

        From the kept runs' fourth moments (no normality assumed):
        var(S_ij) = var((d_i - m_i)(d_j - m_j)) / M.
        """
        runs = self.kept_at(step)
        d = runs - np.mean(runs, axis=0)
        products = d[:, :, None] * d[:, None, :]
        return np.asarray(np.sqrt(np.var(products, axis=0) / max(self.count, 1)))


@dataclass(frozen=True)
class _Chunk:
    """The statistics of one stream's runs: count, mean (K, 3), M2 (K, 3, 3), kept poses."""

    count: int
    mean: FloatArray
    m2: FloatArray
    kept: FloatArray


def _run_chunk(
    path: RunPath,
    index: IndexArray,
    plan: BlockPlan,
    params: RobotParams,
    effects: tuple[EffectName, ...],
    start_root: FloatArray | None,
    noise: ModelNoise | None,
    gen: np.random.Generator,
    count: int,
    keep: int,
    keep_rows: IndexArray,
) -> _Chunk:
    rows = draw_parameters(params, effects, count, gen)
    start = None if start_root is None else gen.standard_normal((count, 3)) @ start_root.T
    if noise is not None:
        d = direct_deviations(path, rows, start, index, noise, gen.standard_normal)
    else:
        d = series_deviations(path, plan, rows, start, index)
    mean = d.mean(axis=0)
    centred = d - mean
    m2 = np.einsum("mki,mkj->kij", centred, centred)
    kept = np.ascontiguousarray(d[:keep][:, keep_rows].transpose(1, 0, 2))
    return _Chunk(count, mean, m2, kept)


def sample_runs(
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    params: RobotParams,
    *,
    rng: np.random.Generator,
    samples: int,
    integration: Integration,
    effects: Sequence[EffectName] = DEFAULT_EFFECTS,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    cov0: npt.ArrayLike | None = None,
    model_noise: bool = False,
    at: npt.ArrayLike | None = None,
    keep_at: npt.ArrayLike | None = None,
    keep: int = KEEP_RUNS,
    threads: int | None = None,
) -> Samples:
    """Re-integrate a run's counts with ``samples`` drawn parameter sets (the paper's eq. 6, 8).

    Args:
        n_right, n_left: (N,) counts per step.
        params: nominal parameters, C_p, the effects and (with ``model_noise``) C_xi.
        rng: the generator the runs' streams are spawned from.
        samples: M, the number of runs (at least 2).
        integration: the scheme of every step (the propagation's).
        effects: what the parameters are drawn from.
        pose0: X_0, the nominal start [m, m, rad].
        cov0: (3, 3) C_0, drawn with ``model_noise`` (default zero).
        model_noise: draw the start pose and the model noise too.
        at: (K,) step indices 0..N wanted (any order; repeats allowed); default [N].
        keep_at: the steps of ``at`` whose runs' poses are kept (default: all).
        keep: keep the poses of at most this many runs.
        threads: chunks worked on at once; default every core.

    Returns:
        The sample statistics at the wanted steps (rows in the order of ``at``).

    Raises:
        ValueError: fewer than 2 samples, or steps outside 0..N.
        ParamsError: an effect the params have no section for.
    """
    if samples < 2:
        raise ValueError(f"a sample covariance needs at least 2 runs, got {samples}")
    chosen = tuple(dict.fromkeys(effects))
    check_effects(params, chosen, "params")
    nr = np.asarray(n_right, dtype=np.float64).reshape(-1)
    nl = np.asarray(n_left, dtype=np.float64).reshape(-1)
    n = nr.shape[0]
    wanted = step_indices(at, n)
    index, inverse = np.unique(wanted, return_inverse=True)
    kept_index = index if keep_at is None else np.unique(np.asarray(keep_at, dtype=np.intp))
    if not np.all(np.isin(kept_index, index)):
        raise ValueError("keep_at must be steps of at")
    keep_rows = np.searchsorted(index, kept_index)
    pose = np.asarray(pose0, dtype=np.float64).reshape(3)
    n0 = params.counts_per_revolution
    path = RunPath.of(nr, nl, params.nominal, n0, integration, heading0=float(pose[2]))
    plan = make_plan(path, index)
    noise = ModelNoise(params.model, params.wheelbase_m) if model_noise else None
    start_root = None
    if model_noise and cov0 is not None and np.any(np.asarray(cov0) != 0.0):
        start_root = symmetric_root(cov0)
    streams = math.ceil(samples / STREAM_RUNS)
    children = rng.spawn(streams)
    sizes = [min(STREAM_RUNS, samples - j * STREAM_RUNS) for j in range(streams)]
    keeps = [max(0, min(size, keep - j * STREAM_RUNS)) for j, size in enumerate(sizes)]

    def work(j: int) -> _Chunk:
        return _run_chunk(
            path,
            index,
            plan,
            params,
            chosen,
            start_root,
            noise,
            children[j],
            sizes[j],
            keeps[j],
            keep_rows,
        )

    workers = default_threads() if threads is None else max(1, threads)
    if workers == 1 or streams == 1:
        chunks = [work(j) for j in range(streams)]
    else:
        with ThreadPoolExecutor(max_workers=min(workers, streams)) as pool:
            chunks = list(pool.map(work, range(streams)))
    count, mean, m2 = _combine(chunks)
    nominal = dead_reckon(
        nr, nl, params.nominal, n0, integration=integration, pose0=pose, at=index
    )[0]
    kept = np.concatenate([c.kept for c in chunks], axis=1)
    cov = m2 / (count - 1)
    result = Samples(
        integration=integration,
        effects=chosen,
        model_noise=model_noise,
        count=count,
        index=wanted,
        nominal=nominal[inverse],
        mean=(nominal + mean)[inverse],
        cov=cov[inverse],
        kept=kept,
        kept_index=kept_index,
    )
    for arr in (result.index, result.nominal, result.mean, result.cov, result.kept, kept_index):
        arr.setflags(write=False)
    return result


def _combine(chunks: Sequence[_Chunk]) -> tuple[int, FloatArray, FloatArray]:
    """Count, mean and M2 of all runs from those of the chunks (Chan et al.), in order."""
    count, mean, m2 = chunks[0].count, chunks[0].mean.copy(), chunks[0].m2.copy()
    for c in chunks[1:]:
        total = count + c.count
        delta = c.mean - mean
        mean += delta * (c.count / total)
        m2 += c.m2 + np.einsum("ki,kj->kij", delta, delta) * (count * c.count / total)
        count = total
    return count, mean, m2
