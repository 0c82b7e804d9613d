"""Covariance propagation of wheel odometry: the paper's method, the exact method, sigma points.

:func:`propagate` is the batch replay over arrays (vectorised, in blocks of
steps so memory stays bounded); :func:`make_propagator` gives the streaming
form with a ``step(n_right, n_left)`` method for use on a vehicle. Both give
the same numbers. Every method integrates each control cycle with one of the
schemes of :class:`Integration` (:mod:`odocov.propagation.kinematics`): ``arc``
by default, ``euler`` (the paper's eq. 1) for the paper's own method.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from odocov._arrays import step_indices, unique_indices
from odocov.params import RobotParams
from odocov.propagation._blocks import Reckoning, outer_sum
from odocov.propagation._reblock import Reblocker
from odocov.propagation.exact import ExactPropagator, ExactState, exact_chunk
from odocov.propagation.kinematics import Integration
from odocov.propagation.paper import PaperPropagator, PaperState, paper_chunk
from odocov.propagation.sigma import (
    Comparison,
    SigmaMoments,
    SigmaPropagator,
    SigmaReckoning,
    sigma_moments,
)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

__all__ = [
    "DEFAULT_METHOD",
    "BlockPropagation",
    "ExactPropagator",
    "Integration",
    "Method",
    "PaperPropagator",
    "Propagation",
    "SigmaPropagator",
    "SigmaReckoning",
    "default_integration",
    "make_propagator",
    "propagate",
    "with_sigma_points",
]

#: Steps processed per block in the batch form; bounds the working memory.
BLOCK_STEPS = 1 << 16


class Method(enum.Enum):
    """Propagation method."""

    EXACT = "exact"  # first order, constant parameter errors (propagation.exact)
    PAPER = "paper"  # the paper's eq. 4-5
    SIGMA = "sigma"  # sigma points over the parameter errors (propagation.sigma); default


#: The method of the commands and of the run-level functions (replay, verify, montecarlo,
#: calibrate) unless told otherwise. First order (EXACT) misjudges the constant parameter
#: errors' effect wherever their first-order terms nearly cancel along one axis (closed
#: squares, paths with spins): on simulated random paths it holds 0.85-0.94 of the truth
#: inside its 95 % ellipse, the sigma points 0.94-0.96 on the same runs
#: (benchmarks/coverage.py). The propagators (:func:`propagate`, :func:`make_propagator`,
#: :class:`BlockPropagation`) are the building blocks and default to EXACT.
DEFAULT_METHOD = Method.SIGMA


def default_integration(method: Method) -> Integration:
    """The scheme a method uses unless told otherwise: ``euler`` for the paper's method
    (as published), ``arc`` for the others."""
    return Integration.EULER if method is Method.PAPER else Integration.ARC


@dataclass(frozen=True)
class Propagation:
    """Poses and covariances at selected steps of a run.

    Attributes:
        method: the method used.
        integration: the scheme of each step.
        steps: N, the number of steps propagated.
        index: (K,) step indices k (0..N) of the rows below; X_0 is the start.
        pose: (K, 3) the dead-reckoned [x, y, theta] (theta unwrapped).
        cov: (K, 3, 3) covariance C_k (about :attr:`mean`).
        sensitivity: (K, 3, 3) A_k = d X_k / d [RR, RL, b] (exact and sigma methods).
        random_cov: (K, 3, 3) P_k, the part of C_k not due to the parameters
            (exact and sigma methods).
        mean_shift: (K, 3) the sigma-point mean minus ``pose`` (sigma method only).
        first_order_cov: (K, 3, 3) the exact method's C_k (sigma method only).
        loadings: (K, 3, 9) U_k with C_eps = U_k U_k^T, the sigma points' loadings of the
            parameter error (:attr:`odocov.propagation.sigma.SigmaMoments.loadings`;
            sigma method only).
    """

    method: Method
    integration: Integration
    steps: int
    index: npt.NDArray[np.intp]
    pose: FloatArray
    cov: FloatArray
    sensitivity: FloatArray | None = None
    random_cov: FloatArray | None = None
    mean_shift: FloatArray | None = None
    first_order_cov: FloatArray | None = None
    loadings: FloatArray | None = None

    @property
    def mean(self) -> FloatArray:
        """(K, 3) where the ellipses are centred: the sigma-point mean, else ``pose``."""
        return self.pose if self.mean_shift is None else self.pose + self.mean_shift

    def comparison(self, row: int) -> Comparison:
        """First order and sigma points at one row, for
        :func:`odocov.propagation.sigma.check_linearisation`.

        Raises:
            ValueError: this is not a propagation of the sigma method.
        """
        if self.mean_shift is None or self.first_order_cov is None:
            raise ValueError(f"a comparison needs the sigma method, not {self.method.value}")
        return Comparison(self.first_order_cov[row], self.cov[row], self.mean_shift[row])

    def take(self, rows: slice | npt.NDArray[np.intp]) -> Propagation:
        """The same propagation at a subset of its rows."""

        def pick(values: FloatArray | None) -> FloatArray | None:
            return None if values is None else values[rows]

        return replace(
            self,
            index=self.index[rows],
            pose=self.pose[rows],
            cov=self.cov[rows],
            sensitivity=pick(self.sensitivity),
            random_cov=pick(self.random_cov),
            mean_shift=pick(self.mean_shift),
            first_order_cov=pick(self.first_order_cov),
            loadings=pick(self.loadings),
        )


def _as_start(pose0: npt.ArrayLike, cov0: npt.ArrayLike | None) -> tuple[FloatArray, FloatArray]:
    pose = np.asarray(pose0, dtype=np.float64).reshape(3).copy()
    cov = np.zeros((3, 3)) if cov0 is None else np.asarray(cov0, dtype=np.float64).reshape(3, 3)
    return pose, cov.copy()


class BlockPropagation:
    """:func:`propagate` for steps that arrive block by block: the same numbers.

    A log read in pieces is replayed in bounded memory: feed the steps of the run in
    order with the poses to keep among them (:meth:`add`), then :meth:`finish`. The steps
    are cut into blocks of ``block_steps`` counted from the start of the run, as
    :func:`propagate` cuts an array of them, so the numbers do not depend on how the
    steps arrive.

    Args:
        params: nominal parameters and their uncertainty.
        method: EXACT (default), PAPER or SIGMA.
        integration: the scheme of each step; default :func:`default_integration`.
        pose0: X_0 = [x, y, theta].
        cov0: (3, 3) C_0, the covariance of X_0 (default zero).
        block_steps: steps per block (memory/speed trade-off only).
        threads: work a long run's sigma points on worker threads
            (:class:`~odocov.propagation.sigma.SigmaReckoning`): the same numbers. They
            pay where the caller has work of its own meanwhile (a log read and checked
            block by block), and cost more than they save on arrays in memory.
    """

    def __init__(
        self,
        params: RobotParams,
        *,
        method: Method = Method.EXACT,
        integration: Integration | None = None,
        pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
        cov0: npt.ArrayLike | None = None,
        block_steps: int = BLOCK_STEPS,
        threads: bool = True,
    ) -> None:
        self.params = params
        self.method = method
        self.integration = (
            default_integration(method) if integration is None else Integration(integration)
        )
        self.pose0, self.cov0 = _as_start(pose0, cov0)
        self.first_order = method is not Method.PAPER
        start = Reckoning.start(self.pose0)
        self._exact = ExactState(start, np.zeros((3, 3)), self.cov0)
        self._paper = PaperState(start, np.zeros((3, 4)), np.zeros((3, 3)))
        self._rows: list[tuple[IndexArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
        self._reblock = Reblocker(block_steps, self._block)
        self._sigma = (
            SigmaReckoning(params, self.integration, self.pose0, threads=threads)
            if method is Method.SIGMA
            else None
        )

    @property
    def steps(self) -> int:
        """Steps fed so far."""
        return self._reblock.steps

    def add(self, n_right: npt.ArrayLike, n_left: npt.ArrayLike, keep: npt.ArrayLike = ()) -> None:
        """The next steps' counts (n,), and the poses among them to keep.

        Args:
            n_right, n_left: (n,) encoder counts of the next steps.
            keep: indices k of the poses X_k to keep (increasing, above those kept
                before, at most the steps fed so far; 0 is the start).
        """
        nr = np.ascontiguousarray(n_right, dtype=np.float64).reshape(-1)
        nl = np.ascontiguousarray(n_left, dtype=np.float64).reshape(-1)
        if nr.shape != nl.shape:
            raise ValueError(f"n_right and n_left differ in length: {nr.shape[0]} vs {nl.shape[0]}")
        if self._sigma is not None:  # first: on a long run it goes on in a worker thread
            self._sigma.add(nr, nl, keep)
        self._reblock.add(nr, nl, keep)

    def finish(self, keep: npt.ArrayLike = ()) -> Propagation:
        """The poses and covariances at the kept poses, in increasing k.

        Args:
            keep: more poses to keep (e.g. the last, ``steps``).
        """
        left = self._reblock.finish(keep)
        if left.size:  # X_0 of a run without steps
            self._keep_start(left)
        rows = self._rows
        index = np.concatenate([r[0] for r in rows]) if rows else np.zeros(0, dtype=np.intp)
        poses = np.concatenate([r[1] for r in rows]) if rows else np.zeros((0, 3))
        covs, sens, rand = (
            np.concatenate([r[j] for r in rows]) if rows else np.zeros((0, 3, 3)) for j in (2, 3, 4)
        )
        first = self.first_order
        for arr in (index, poses, covs, sens, rand):
            arr.setflags(write=False)
        result = Propagation(
            Method.EXACT if first else self.method, self.integration, self.steps, index, poses,
            covs, sens if first else None, rand if first else None,
        )  # fmt: skip
        if self._sigma is None:
            return result
        return _with_moments(result, self._sigma.finish(keep))

    def close(self) -> None:
        """Stop the sigma points' worker threads of a run given up; harmless after finish."""
        if self._sigma is not None:
            self._sigma.close()

    def _keep_start(self, keep: IndexArray) -> None:
        """X_0 and C_0 at the kept poses k = 0."""
        k = keep.shape[0]
        cov = np.broadcast_to(self.cov0, (k, 3, 3))
        self._rows.append(
            (keep, np.broadcast_to(self.pose0, (k, 3)), cov, np.zeros((k, 3, 3)), cov)
        )

    def _block(self, start: int, nr: FloatArray, nl: FloatArray, keep: IndexArray) -> None:
        if keep.size and keep[0] == 0:
            self._keep_start(keep[:1])
            keep = keep[1:]
        want = keep - start - 1
        params, scheme = self.params, self.integration
        if self.first_order:
            self._exact, pose, sens, rand = exact_chunk(self._exact, nr, nl, params, scheme, want)
            cov = outer_sum(sens @ params.cov_params, sens) + rand  # A C_p A^T + P
        else:
            self._paper, pose, cov = paper_chunk(
                self._paper, self.cov0, nr, nl, params, scheme, want
            )
            sens = rand = np.zeros((want.shape[0], 3, 3))
        if keep.size:
            self._rows.append((keep, pose, cov, sens, rand))


def propagate(
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    params: RobotParams,
    *,
    method: Method = Method.EXACT,
    integration: Integration | None = None,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    cov0: npt.ArrayLike | None = None,
    at: npt.ArrayLike | None = None,
    block_steps: int = BLOCK_STEPS,
    threads: bool = False,
) -> Propagation:
    """Replay a run: dead-reckoned pose and its covariance at chosen steps.

    Work is vectorised within blocks of ``block_steps`` steps and only the
    requested steps are kept, so asking for the endpoint alone never builds an
    (N, 3, 3) array (:class:`BlockPropagation` over the whole array).

    Args:
        n_right, n_left: (N,) encoder counts of each step.
        params: nominal parameters and their uncertainty.
        method: EXACT (default), PAPER or SIGMA.
        integration: the scheme of each step; default :func:`default_integration`.
        pose0: X_0 = [x, y, theta].
        cov0: (3, 3) C_0, the covariance of X_0 (default zero).
        at: step indices k in 0..N wanted (any order, repeats allowed);
            default ``[N]``, the endpoint only. ``numpy.arange(N + 1)`` gives all.
        block_steps: steps per block (memory/speed trade-off only).
        threads: work a long run's sigma points on worker threads (as
            :class:`BlockPropagation`). Off by default: with nothing else to do
            meanwhile, their waits for the GIL cost more than they save (1 M steps, the
            default method: 0.314 s with them, 0.276 s without).

    Returns:
        The poses and covariances at ``at``, in the order given.
    """
    nr = np.ascontiguousarray(n_right, dtype=np.float64).reshape(-1)
    nl = np.ascontiguousarray(n_left, dtype=np.float64).reshape(-1)
    if nr.shape != nl.shape:
        raise ValueError(f"n_right and n_left differ in length: {nr.shape[0]} vs {nl.shape[0]}")
    n = int(nr.shape[0])
    index = step_indices(at, n)
    run = BlockPropagation(
        params, method=method, integration=integration, pose0=pose0, cov0=cov0,
        block_steps=block_steps, threads=threads,
    )  # fmt: skip
    run.add(nr, nl, unique_indices(index))
    kept = run.finish()
    same = kept.index.shape == index.shape and bool(np.all(kept.index == index))
    result = kept if same else kept.take(np.searchsorted(kept.index, index))
    for arr in (result.index, result.pose, result.cov, result.sensitivity, result.random_cov,
                result.mean_shift, result.first_order_cov, result.loadings):  # fmt: skip
        if arr is not None:
            arr.setflags(write=False)
    return result


def with_sigma_points(
    first_order: Propagation,
    n_right: npt.ArrayLike,
    n_left: npt.ArrayLike,
    params: RobotParams,
    *,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
) -> Propagation:
    """The sigma method from the exact method's propagation of the same run.

    The counts are re-integrated at the sigma points of the parameter errors
    (:mod:`odocov.propagation.sigma`), giving the mean shift and C_eps; the random part
    P_k (with C_0) is the exact method's: C_k = C_eps + P_k, centred on the mean.

    Args:
        first_order: an EXACT propagation of these counts.
        n_right, n_left: (N,) the counts it propagated.
        params: its parameters.
        pose0: its start pose X_0.

    Raises:
        ValueError: ``first_order`` is not a propagation of the exact method.
    """
    if first_order.method is not Method.EXACT or first_order.random_cov is None:
        raise ValueError(
            f"sigma points start from the exact method, not {first_order.method.value}"
        )
    sigma = sigma_moments(
        n_right, n_left, params, integration=first_order.integration, pose0=pose0,
        at=first_order.index,
    )  # fmt: skip
    return _with_moments(first_order, sigma)


def _with_moments(first_order: Propagation, sigma: SigmaMoments) -> Propagation:
    """The sigma method's propagation: C_k = C_eps + P_k, centred on the sigma-point mean."""
    if first_order.random_cov is None:
        raise ValueError("sigma points start from the exact method")
    cov = sigma.cov + first_order.random_cov  # C_eps + P
    for arr in (cov, sigma.shift, sigma.loadings):
        arr.setflags(write=False)
    return replace(
        first_order,
        method=Method.SIGMA,
        cov=cov,
        mean_shift=sigma.shift,
        first_order_cov=first_order.cov,
        loadings=sigma.loadings,
    )


#: The streaming propagator of each method (SigmaPropagator extends ExactPropagator).
_STREAMING: dict[Method, type[ExactPropagator] | type[PaperPropagator]] = {
    Method.EXACT: ExactPropagator,
    Method.PAPER: PaperPropagator,
    Method.SIGMA: SigmaPropagator,
}


def make_propagator(
    params: RobotParams,
    method: Method = Method.EXACT,
    pose0: npt.ArrayLike = (0.0, 0.0, 0.0),
    cov0: npt.ArrayLike | None = None,
    integration: Integration | None = None,
) -> ExactPropagator | PaperPropagator:
    """A streaming propagator: call ``step(n_right, n_left)`` once per control cycle.

    ``integration`` defaults to :func:`default_integration` of the method. The sigma
    method's is a :class:`SigmaPropagator`, an :class:`ExactPropagator` with the sigma
    points' :attr:`~SigmaPropagator.mean` and covariance.
    """
    scheme = default_integration(method) if integration is None else Integration(integration)
    return _STREAMING[method](params, pose0, cov0, scheme)
