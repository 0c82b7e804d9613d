"""Coverage of the 95 % x-y ellipse, exact vs paper method, on simulated runs.

The truth follows the declared model (parameters drawn once per run, model noise of
the declared form), so a correct propagation holds the reference endpoint inside its
95 % ellipse in 95 % of the runs.

Run:  python benchmarks/coverage.py [--runs 300] [--seed 1]
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import stats

from odocov.params import ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import Method
from odocov.replay import replay
from odocov.simulate import parse_path, simulate_run

SEED_VEHICLE = RobotParams(4000, 0.0898, 0.0898, 0.7543, 2e-4, 2e-4, 5e-4)
MODELS = {
    "none": ModelUncertainty(),
    "increment 1e-6": ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
    "wheel 1e-6": ModelUncertainty(ModelForm.WHEEL, right=1e-6, left=1e-6),
}
PATHS = ["fb:4", "straight:2,arc:1:90,straight:2", "arc:1:90", "square:2:ccw"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=300)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    limit = stats.chi2.ppf(0.95, 2)
    lo, hi = stats.binom.interval(0.99, args.runs, 0.95)
    band = f"{lo / args.runs:.3f}-{hi / args.runs:.3f}"
    print(f"inside rate of the 95 % ellipse, {args.runs} runs per cell"
          f" (99 % binomial range for a correct method: {band})")  # fmt: skip
    print(f"{'path':34s} {'model':16s} {'exact':>7s} {'paper':>7s}")
    for spec in PATHS:
        for name, model in MODELS.items():
            params = SEED_VEHICLE.with_uncertainty(model=model)
            rng = np.random.default_rng(args.seed)
            inside = {m: 0 for m in Method}
            for _ in range(args.runs):
                run = simulate_run(parse_path(spec), params, rng)
                for method in Method:
                    result = replay(run.log, params, method)
                    e = run.log.fixes.pose[-1, :2] - result.end.pose[0, :2]
                    c = result.end.cov[0, :2, :2] + run.log.fixes.cov[-1, :2, :2]
                    inside[method] += float(e @ np.linalg.solve(c, e)) <= limit
            print(f"{spec:34s} {name:16s} {inside[Method.EXACT] / args.runs:7.3f}"
                  f" {inside[Method.PAPER] / args.runs:7.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
