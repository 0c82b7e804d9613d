"""``verify --method montecarlo``: the test at a fix from sampled runs, not from an ellipse.

Every run draws what the exact method's covariance describes -- its parameters (with
the effects asked for), its start pose from the start fix's covariance C_0 and the model
noise of every step -- and is re-integrated over the recorded counts
(:func:`odocov.montecarlo.sampling.sample_runs`); the fix's own noise is drawn from its
covariance on top. The M predicted fixes Y_i have a sample mean m and covariance S, and
the observed fix y is compared with them without assuming they are normal::

    d2_obs = (y - m)^T S^-1 (y - m)            d2_i = (Y_i - m)^T S^-1 (Y_i - m)
    p = (1 + #{i : d2_i >= d2_obs}) / (M + 1)

p is the share of runs at least as far from the mean as the fix (counted with the fix
itself, so that p is never 0 and is uniform under the hypothesis that the fix is one of
the runs). The test is the x-y one (the paper's) and the full pose's, and so that every
report and the set statistics read it as they read an ellipse test, each p is written
as the d2 that a chi-square variable exceeds with the same probability::

    d2 = chi2_2 quantile of 1 - p = -2 ln p          d2_pose = chi2_3 quantile of 1 - p_pose

so "inside at 95 %" (d2 <= 5.991) means p >= 0.05, and the mean of these d2 over a
set (ANEES) is 2 when the runs describe the truth. Where the pose distribution is bent
(heading sigma of tens of degrees) no ellipse describes it, but p stays honest: the
Mahalanobis distance only orders the runs.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from odocov.angles import wrap_angle
from odocov.stats import chi2_quantile

if TYPE_CHECKING:  # the draws' module is imported when runs are drawn
    from odocov.montecarlo.sampling import Samples

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "VERIFY_SAMPLES",
    "Sampled",
    "SampledFixes",
    "Sampling",
    "sampled_fix_tests",
]

#: Runs per log of ``verify --method montecarlo`` unless told otherwise: p-values to
#: 1/2001, about 0.005 of sampling error at p = 0.05, where the verdict is made.
VERIFY_SAMPLES = 2000


class Sampled(enum.Enum):
    """The test that ``verify --method montecarlo`` makes instead of a propagation's ellipse."""

    MONTECARLO = "montecarlo"  # p-values from sampled runs (this module)


@dataclass(frozen=True)
class Sampling:
    """How ``verify --method montecarlo`` samples each log.

    Attributes:
        samples: M, runs per log.
        seed: the seed; log i of the input draws from the i-th child of it, so each log's
            result depends on the seed and its place only (not on the processes).
        threads: chunks of runs worked on at once in one log (None: every core).
    """

    samples: int = VERIFY_SAMPLES
    seed: int = 0
    threads: int | None = None

    def generator(self, index: int) -> np.random.Generator:
        """The generator of the log at ``index`` of the input."""
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(index,)))


@dataclass(frozen=True)
class SampledFixes:
    """The Monte Carlo tests at a run's compared fixes.

    Attributes:
        samples: M, the runs drawn.
        tested: the runs the p-values count (the kept ones, at most M).
        mean: (K, 3) the runs' mean pose at each fix (the odometry's, without fix noise).
        cov: (K, 3, 3) the runs' sample covariance (odometry only; add C_fix for the test).
        d2_sample: (K,) x-y d2 of the fix against the predicted fixes' mean and covariance.
        d2_sample_pose: (K,) the same for the full pose.
        p_value: (K,) x-y p-value (module docstring).
        p_value_pose: (K,) full-pose p-value.
        d2: (K,) -2 ln p_value, the chi2_2 d2 of the same tail probability.
        d2_pose: (K,) the chi2_3 d2 of p_value_pose.
    """

    samples: int
    tested: int
    mean: FloatArray
    cov: FloatArray
    d2_sample: FloatArray
    d2_sample_pose: FloatArray
    p_value: FloatArray
    p_value_pose: FloatArray
    d2: FloatArray
    d2_pose: FloatArray


def _squared_distances(points: FloatArray, cov: FloatArray) -> FloatArray:
    """(n,) x^T S^-1 x of each row, through Cholesky (inf when S is singular)."""
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return np.full(points.shape[0], math.inf)
    z = np.linalg.solve(chol, points.T)
    return np.asarray(np.sum(z * z, axis=0))


def _p_value(runs: FloatArray, observed: FloatArray) -> tuple[float, float]:
    """(d2 of ``observed``, the share of runs at least as far) from the runs' own S."""
    if not np.all(np.isfinite(observed)):
        return math.nan, math.nan
    mean = runs.mean(axis=0)
    centred = runs - mean
    cov = centred.T @ centred / (runs.shape[0] - 1)
    d2 = _squared_distances(np.vstack((observed - mean, centred)), cov)
    if not math.isfinite(d2[0]):
        return math.inf, 1.0 / (runs.shape[0] + 1)
    beyond = int(np.count_nonzero(d2[1:] >= d2[0]))
    return float(d2[0]), (1 + beyond) / (runs.shape[0] + 1)


def sampled_fix_tests(
    samples: Samples,
    steps: npt.ArrayLike,
    reference: npt.ArrayLike,
    cov_fix: npt.ArrayLike,
    rng: np.random.Generator,
) -> SampledFixes:
    """The Monte Carlo test of each fix (module docstring).

    Args:
        samples: the runs, with their poses kept at the fixes' steps.
        steps: (K,) the fixes' step indices.
        reference: (K, 3) the fixes [m, m, rad] (NaN on an axis a fix does not know).
        cov_fix: (K, 3, 3) their covariances.
        rng: draws each fix's noise for each kept run.

    Returns:
        The tests, one per fix.
    """
    from odocov.montecarlo.sampling import symmetric_root

    ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
    c_fix = np.asarray(cov_fix, dtype=np.float64).reshape(-1, 3, 3)
    at = np.asarray(steps, dtype=np.intp).reshape(-1)
    k = ref.shape[0]
    out = {name: np.full(k, math.nan) for name in ("d2s", "d2sp", "p", "pp")}
    tested = samples.kept.shape[1]
    rows = [int(np.flatnonzero(samples.index == step)[0]) for step in at]
    for j, step in enumerate(at):
        runs = samples.kept_at(int(step))  # pose minus nominal
        root = symmetric_root(np.nan_to_num(c_fix[j]))
        predicted = runs + rng.standard_normal(runs.shape) @ root.T
        observed = ref[j] - samples.nominal[rows[j]]
        observed[2] = wrap_angle(observed[2])
        # headings compared as differences from the runs' own, wrapped
        predicted[:, 2] = observed[2] + wrap_angle(predicted[:, 2] - observed[2])
        out["d2s"][j], out["p"][j] = _p_value(predicted[:, :2], observed[:2])
        out["d2sp"][j], out["pp"][j] = _p_value(predicted, observed)
    d2 = -2.0 * np.log(out["p"])
    d2_pose = np.array(
        [chi2_quantile(1.0 - p, 3) if math.isfinite(p) and p < 1.0 else 0.0 for p in out["pp"]]
    )
    d2_pose[~np.isfinite(out["pp"])] = math.nan
    result = SampledFixes(
        samples=samples.count,
        tested=tested,
        mean=np.array(samples.mean[rows]),
        cov=np.array(samples.cov[rows]),
        d2_sample=out["d2s"],
        d2_sample_pose=out["d2sp"],
        p_value=out["p"],
        p_value_pose=out["pp"],
        d2=d2,
        d2_pose=d2_pose,
    )
    for field in dataclasses.fields(result)[2:]:  # the arrays
        getattr(result, field.name).setflags(write=False)
    return result
