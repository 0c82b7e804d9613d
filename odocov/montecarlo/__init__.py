"""Monte Carlo verification of the propagation (the paper's sec. III, eq. 6 and 8).

Each Monte Carlo run draws the parameters once -- normal N(p_hat, C_p), or the thermal
and load effects of the params file (a uniform temperature or load change moving the
parameters together) -- and re-integrates the log's recorded counts with the same
integration scheme as the propagation it is compared with. The parts:

- :mod:`~odocov.montecarlo.kernel`: the re-integration of many parameter sets, by a
  series that equals the direct re-integration to rounding, and step by step with model
  noise;
- :mod:`~odocov.montecarlo.sampling`: the draws (reproducible streams), the runs in
  chunks over the cores, the sample mean and covariance;
- :mod:`~odocov.montecarlo.compare`: the comparison with a propagated covariance, the
  normality test, the deterministic envelope check;
- :mod:`~odocov.montecarlo.run`: :func:`montecarlo`, all of it for one log
  (``odocov montecarlo``);
- :mod:`~odocov.montecarlo.endpoint`: the test at a fix from sampled runs
  (``odocov verify --method montecarlo``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from odocov.montecarlo.compare import (
        CovarianceComparison,
        Envelope,
        Normality,
        compare_covariance,
        envelope_check,
        normality_test,
    )
    from odocov.montecarlo.endpoint import SampledFixes, sampled_fix_tests
    from odocov.montecarlo.run import MonteCarloRun, Point, Track, montecarlo
    from odocov.montecarlo.sampling import Samples, draw_parameters, sample_runs

#: Where each name of the package lives: a name is imported from its module when first
#: asked for (verify needs only the endpoint test's types; the rest costs 10 ms).
_MODULES = {
    "CovarianceComparison": "compare",
    "Envelope": "compare",
    "Normality": "compare",
    "compare_covariance": "compare",
    "envelope_check": "compare",
    "normality_test": "compare",
    "SampledFixes": "endpoint",
    "sampled_fix_tests": "endpoint",
    "MonteCarloRun": "run",
    "Point": "run",
    "Track": "run",
    "montecarlo": "run",
    "Samples": "sampling",
    "draw_parameters": "sampling",
    "sample_runs": "sampling",
}


def __getattr__(name: str) -> Any:
    module = _MODULES.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


__all__ = [
    "CovarianceComparison",
    "Envelope",
    "MonteCarloRun",
    "Normality",
    "Point",
    "SampledFixes",
    "Samples",
    "Track",
    "compare_covariance",
    "draw_parameters",
    "envelope_check",
    "montecarlo",
    "normality_test",
    "sample_runs",
    "sampled_fix_tests",
]
