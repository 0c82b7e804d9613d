"""Short runs checked one by one against in stacks: the propagation and the linearisation check.

verify propagates the short logs of a set in stacks (:mod:`odocov.propagation.stacked`)
and makes their linearisation checks at once
(:func:`odocov.propagation.sigma.check_linearisations`), with the numbers each has alone.
This script times both ways in one process on the same runs: ``--runs`` simulated
straight runs of ``--steps`` steps (a short CSV log of ``bench_verify.py`` has 168), each
a :class:`~odocov.propagation.BlockPropagation` of the sigma method against
:func:`~odocov.propagation.stacked.propagate_stacked` of them all, and each run's
:func:`~odocov.propagation.sigma.check_linearisation` against one call for all; it
checks that the answers are the same, bit for bit.

Run:  python benchmarks/bench_stacked.py [--runs 1000] [--steps 168] [--repeats 5]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from _results import add_output_options, output_path, timed_runs, write_results

from odocov.params import load_params
from odocov.propagation import BlockPropagation, Integration, Method, Propagation
from odocov.propagation.sigma import Comparison, check_linearisation, check_linearisations
from odocov.propagation.stacked import StackedRun, propagate_stacked

ROBOT = Path(__file__).resolve().parents[1] / "sample_logs" / "robot.toml"
RESULTS = Path(__file__).parent / "results" / "stacked.json"


def _runs(count: int, steps: int) -> list[StackedRun]:
    """Runs of a vehicle going nearly straight at 40 counts a step, two poses kept."""
    rng = np.random.default_rng(1)
    runs = []
    for _ in range(count):
        n_right = np.round(40.0 + rng.integers(-2, 3, steps)).astype(np.float64)
        n_left = np.round(40.0 + rng.integers(-2, 3, steps)).astype(np.float64)
        keep = np.array([steps // 2, steps], dtype=np.intp)
        runs.append(StackedRun(n_right, n_left, keep, np.zeros(3), np.eye(3) * 1e-6))
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=168)
    parser.add_argument("--repeats", type=int, default=5)
    add_output_options(parser, RESULTS)
    args = parser.parse_args()
    params = load_params(ROBOT)
    runs = _runs(args.runs, args.steps)

    def one_by_one() -> list[Propagation]:
        out = []
        for run in runs:
            prop = BlockPropagation(
                params, method=Method.SIGMA, integration=Integration.ARC, pose0=run.pose0,
                cov0=run.cov0,
            )  # fmt: skip
            prop.add(run.n_right, run.n_left, run.keep)
            out.append(prop.finish())
        return out

    def stacked() -> list[Propagation]:
        return propagate_stacked(runs, params, Integration.ARC)

    alone, together = one_by_one(), stacked()
    same = all(
        a.cov.tobytes() == b.cov.tobytes() and a.mean_shift.tobytes() == b.mean_shift.tobytes()
        for a, b in zip(alone, together, strict=True)
        if a.mean_shift is not None and b.mean_shift is not None
    )
    pairs = [p.comparison(p.pose.shape[0] - 1) for p in alone]
    extra = np.eye(3) * 2.5e-7

    def checks_one_by_one() -> list[object]:
        return [check_linearisation(pair, extra_cov=extra) for pair in pairs]

    def checks_at_once() -> list[object]:
        out: list[object] = []
        for first in range(0, len(pairs), 256):  # verify's batches in one process
            part: list[Comparison] = pairs[first : first + 256]
            out += check_linearisations(part, np.broadcast_to(extra, (len(part), 3, 3)))
        return out

    results = {
        "runs": args.runs,
        "steps": args.steps,
        "same_numbers": same,
        "propagation_one_by_one": timed_runs(one_by_one, args.repeats),
        "propagation_stacked": timed_runs(stacked, args.repeats),
        "checks_one_by_one": timed_runs(checks_one_by_one, args.repeats),
        "checks_at_once": timed_runs(checks_at_once, args.repeats),
    }
    print(f"{args.runs} runs of {args.steps} steps, in process, median of {args.repeats}")
    for what, alone_key, stack_key in (
        ("sigma-method propagation", "propagation_one_by_one", "propagation_stacked"),
        ("linearisation checks", "checks_one_by_one", "checks_at_once"),
    ):
        a, b = results[alone_key], results[stack_key]
        print(
            f"  {what:26s} one by one {1e3 * a['median_s']:7.1f} ms"
            f" ({1e3 * a['min_s']:.1f}-{1e3 * a['max_s']:.1f}),"
            f" together {1e3 * b['median_s']:7.1f} ms ({1e3 * b['min_s']:.1f}-"
            f"{1e3 * b['max_s']:.1f}): {a['median_s'] / b['median_s']:.1f}x"
            f"   load {a['load1_before']:.1f}-{b['load1_after']:.1f}"
        )
    print(f"  the same numbers, bit for bit: {same}")
    write_results(output_path(args, RESULTS), results, indent="  ")


if __name__ == "__main__":
    main()
