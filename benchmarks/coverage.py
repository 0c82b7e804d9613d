"""How often the 95 % ellipse holds the simulated truth, for every method and integration scheme.

Each run is made by the simulator (:func:`odocov.simulate.simulate_run`): the vehicle draws
its true wheel radii and wheelbase once from the declared uncertainty, rolls on an exact
circular arc within each control step, is disturbed by model noise of the declared form,
and reports whole encoder counts; reference fixes at the start and the end carry the
paper's reference noise. Every run is then checked by :func:`odocov.verify.check_run`, the
code path of ``odocov verify`` (encoder counts, step grid, propagation, innovation against
C_odo + C_fix), with each method x scheme, on the same simulated runs. A cell gives the
share of runs whose endpoint lies inside the x-y ellipse (chi2_2) and the full-pose
ellipsoid (chi2_3) at 95 %; a correct method lies in the 99 % binomial band printed with
the table. Cells outside it are marked.

Run:  python benchmarks/coverage.py [--runs 1000] [--seed 1] [--jobs 2]
          [--paths arc,curve,random,fb,square] [--rates 10,50,200] [--models none,increment,wheel]
          [--markdown FILE] [--json FILE]

Paths whose straights and spins make every scheme the same (fb, square) are run at 50 Hz
only unless ``--rates-everywhere`` is given.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from odocov.params import ModelForm, ModelUncertainty, RobotParams, load_params
from odocov.propagation import Integration, Method
from odocov.runner import default_jobs, run_in_processes
from odocov.simulate import parse_path, simulate_run
from odocov.stats import binomial_sf
from odocov.verify import check_run

ROBOT_TOML = Path(__file__).resolve().parents[1] / "sample_logs" / "robot.toml"

#: Paths by name: (spec, whether the integration scheme can matter on it).
PATHS = {
    "arc": ("arc:1:90", True),
    "curve": ("straight:2,arc:1:90,straight:2", True),
    "random": ("random:6", True),
    "fb": ("fb:4", False),
    "square": ("square:2:ccw", False),
}
LABELS = {
    "arc": "90° arc of 1 m radius",
    "curve": "2 m + 90° arc (1 m) + 2 m",
    "random": "random: 6 straights, arcs, spins",
    "fb": "forward and back 4 m",
    "square": "2 m square, spins at corners",
}
MODELS = {
    "none": ModelUncertainty(),
    "increment": ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
    "wheel": ModelUncertainty(ModelForm.WHEEL, right=1e-6, left=1e-6),
}
MODEL_LABELS = {"none": "none", "increment": "increment 1e-6", "wheel": "wheel 1e-6 m²/m"}
#: The method x scheme columns: the default (sigma arc) first, each method's default scheme
#: first among its own.
COMBOS = [
    (Method.SIGMA, Integration.ARC),
    (Method.SIGMA, Integration.MIDPOINT),
    (Method.SIGMA, Integration.EULER),
    (Method.EXACT, Integration.ARC),
    (Method.EXACT, Integration.MIDPOINT),
    (Method.EXACT, Integration.EULER),
    (Method.PAPER, Integration.EULER),
    (Method.PAPER, Integration.MIDPOINT),
    (Method.PAPER, Integration.ARC),
]
#: Column of the linearisation check's warning (after inside x-y and inside full pose).
_FLAG = 2
#: The first-order column whose inside rate is split by the check's warning.
_EXACT_ARC = COMBOS.index((Method.EXACT, Integration.ARC))


@dataclass(frozen=True)
class Task:
    """A chunk of runs of one cell row (picklable: it crosses into a worker process)."""

    path: str
    rate_hz: float
    model: str
    seed: int
    first: int
    count: int


def _vehicle(model: str) -> RobotParams:
    return load_params(ROBOT_TOML).with_uncertainty(model=MODELS[model])


def run_chunk(task: Task) -> np.ndarray:
    """(count, len(COMBOS), 3) flags of the chunk's runs: inside x-y, inside full pose, and
    whether the endpoint's linearisation check says first order and sigma points disagree."""
    params = _vehicle(task.model)
    spec, _ = PATHS[task.path]
    out = np.zeros((task.count, len(COMBOS), 3), dtype=bool)
    row = (list(PATHS).index(task.path), int(task.rate_hz), list(MODELS).index(task.model))
    for i in range(task.count):
        # One generator per run, from the run's own numbers: chunking does not matter.
        rng = np.random.default_rng([task.seed, *row, task.first + i])
        run = simulate_run(parse_path(spec, rng), params, rng, rate_hz=task.rate_hz)
        for j, (method, scheme) in enumerate(COMBOS):
            checked = check_run(run.log, params, method, integration=scheme)
            end = checked.endpoint
            out[i, j] = end.inside, end.inside_pose, checked.linearisation.disagree
    return out


def binomial_band(n: int, p: float = 0.95, level: float = 0.99) -> tuple[float, float]:
    """The central ``level`` range of X / n for X ~ Binomial(n, p)."""
    tail = 0.5 * (1.0 - level)
    lo = max(k for k in range(n + 1) if binomial_sf(k, n, p) >= 1.0 - tail)  # P(X < k) <= tail
    hi = min(k for k in range(n + 1) if binomial_sf(k + 1, n, p) <= tail)  # P(X > k) <= tail
    return lo / n, hi / n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=default_jobs())
    parser.add_argument("--paths", default=",".join(PATHS))
    parser.add_argument("--rates", default="10,50,200")
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--rates-everywhere", action="store_true")
    parser.add_argument("--chunk", type=int, default=100, help="runs per worker task")
    parser.add_argument("--markdown", type=Path, help="also write the table here")
    parser.add_argument("--json", type=Path, help="also write the rates here")
    args = parser.parse_args()

    rates = [float(r) for r in args.rates.split(",")]
    rows = []
    for path in args.paths.split(","):
        _, scheme_matters = PATHS[path]
        for rate in rates if scheme_matters or args.rates_everywhere else [50.0]:
            for model in args.models.split(","):
                rows.append((path, rate, model))
    tasks = [
        Task(path, rate, model, args.seed, first, min(args.chunk, args.runs - first))
        for path, rate, model in rows
        for first in range(0, args.runs, args.chunk)
    ]
    t0 = time.perf_counter()
    chunks = run_in_processes(run_chunk, tasks, args.jobs)
    seconds = time.perf_counter() - t0
    per_row = len(range(0, args.runs, args.chunk))
    lo, hi = binomial_band(args.runs)

    header = ["path", "Hz", "model noise"] + [f"{m.value} {s.value}" for m, s in COMBOS]
    header += ["check warns", "exact arc if warned / not"]
    lines = [
        f"inside rate of the 95 % ellipse, x-y / full pose, {args.runs} runs a cell; a correct"
        f" method lies in {lo:.3f}-{hi:.3f} with 99 % probability (* outside); check warns:"
        " share of runs where the arc scheme's linearisation check finds first order and"
        " sigma points disagreeing, and exact arc's x-y inside rate on those runs and on"
        f" the others; {len(rows) * len(COMBOS)} cells in {seconds:.0f} s on"
        f" {args.jobs} process(es)",
        "",
        "| " + " | ".join(header) + " |",
        "| --- | ---: | --- |" + " --- |" * len(COMBOS) + " ---: | --- |",
    ]
    results = []
    for r, (path, rate, model) in enumerate(rows):
        flags = np.concatenate(chunks[r * per_row : (r + 1) * per_row])
        shares = flags.mean(axis=0)  # (combos, 3)
        cells = []
        for (xy, pose, warns), (method, scheme) in zip(shares, COMBOS, strict=True):
            mark = ["*" if not lo <= v <= hi else "" for v in (xy, pose)]
            cells.append(f"{xy:.3f}{mark[0]} / {pose:.3f}{mark[1]}")
            results.append(
                {"path": path, "rate_hz": rate, "model": model, "method": method.value,
                 "integration": scheme.value, "runs": args.runs, "inside_xy": xy,
                 "inside_pose": pose, "check_warns": warns}
            )  # fmt: skip
        warned = flags[:, _EXACT_ARC, _FLAG]  # the check with the arc scheme
        cells.append(f"{warned.mean():.2f}")
        split = [
            flags[w, _EXACT_ARC, 0].mean() if np.any(w) else float("nan") for w in (warned, ~warned)
        ]
        cells.append(" / ".join("-" if np.isnan(v) else f"{v:.3f}" for v in split))
        lines.append(
            f"| {LABELS[path]} | {rate:g} | {MODEL_LABELS[model]} | " + " | ".join(cells) + " |"
        )
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n", encoding="utf-8")
    if args.json:
        summary = {"runs": args.runs, "seed": args.seed, "band_99": [lo, hi], "seconds": seconds}
        args.json.write_text(json.dumps({**summary, "cells": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
