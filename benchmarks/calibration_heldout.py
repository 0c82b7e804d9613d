"""Held-out coverage of calibrated params: does ``calibrate`` give ellipses that hold 95 %?

Vehicles are drawn from the prior of ``sample_logs/robot.toml`` (their radii and
wheelbase differ from the nominal ones as its uncertainty says; its model noise is the
truth). Each is calibrated (``--fit all``) on a set of test drives -- the paper's
forward-and-back runs of 2, 4, 6 and 8 m, two UMBmark squares each way, two 4 m
straights, ``--repeat`` times -- and the calibrated params are verified on 8 other runs of
the vehicle (the paper's 90 degree curve): the share of their endpoints inside the 95 %
ellipse, and how often the stacked test of the 8 runs as one vehicle's rejects at 5 %.

    python benchmarks/calibration_heldout.py --vehicles 100 --repeat 1 --seed 7
    python benchmarks/calibration_heldout.py --vehicles 60 --repeat 3 --seed 8

Prints one line per setting.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from odocov.calibrate import calibrate
from odocov.params import load_params
from odocov.simulate import parse_path, simulate_run
from odocov.verify import check_run, summarize, with_same_robot

ROBOT = Path(__file__).resolve().parent.parent / "sample_logs" / "robot.toml"
DRIVES = [f"fb:{length}" for length in (2, 4, 6, 8)] + ["square:2:cw", "square:2:ccw"] * 2
DRIVES += ["straight:4"] * 2
HELD_OUT = "straight:2,arc:1:90,straight:2"
OTHER_RUNS = 8


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=1, help="the set of drives this many times")
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    params = load_params(ROBOT)
    rng = np.random.default_rng(args.seed)
    inside = total = rejected = rejected_prior = 0
    for _ in range(args.vehicles):
        truth = rng.multivariate_normal(params.nominal, params.cov_params)
        drives = [
            simulate_run(
                parse_path(spec), params, rng, rate_hz=10.0, true_parameters=truth,
                start_pose=(0.0, 0.0, rng.uniform(0.0, 2.0 * math.pi)),
            ).log
            for spec in DRIVES * args.repeat
        ]  # fmt: skip
        out = calibrate(drives, params).params
        other = [
            simulate_run(parse_path(HELD_OUT), params, rng, rate_hz=10.0, true_parameters=truth).log
            for _ in range(OTHER_RUNS)
        ]
        for p in (out, params):
            result = with_same_robot(
                summarize([check_run(log, p, index=i) for i, log in enumerate(other)]), p
            )
            assert result.statistics is not None and result.same_robot is not None
            if p is out:
                inside += result.statistics.inside
                total += result.statistics.runs
                rejected += result.same_robot.endpoints.rejected
            else:
                rejected_prior += result.same_robot.endpoints.rejected
    print(
        f"{args.vehicles} vehicles, {len(DRIVES) * args.repeat} drives each, {OTHER_RUNS}"
        f" held-out runs: inside {inside}/{total} = {inside / total:.4f}; the stacked test"
        f" rejects {rejected}/{args.vehicles} with the calibrated params,"
        f" {rejected_prior}/{args.vehicles} with robot.toml"
    )


if __name__ == "__main__":
    main()
