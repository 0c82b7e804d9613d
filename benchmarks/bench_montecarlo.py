"""Throughput of the Monte Carlo kernel against the straightforward numpy implementation.

Target (issue 12): M = 1e5 runs over a log of a few thousand steps in a few seconds on
2 cores, and >= 5x the straightforward numpy implementation -- one (chunk x steps)
array of headings, their cosine and sine, and sums -- timed here in the same process on
the same draws. Two logs: the sample 90 degree curve (930 steps) and a simulated random
path of a few thousand steps. Also timed: the library's direct re-integration
(``dead_reckon``), and the step-by-step kernel with model noise that
``verify --method montecarlo`` and ``--model-noise`` use. Every run's endpoint from the
series is checked against the baseline's (largest difference relative to the distance
travelled). Times are medians of --repeats runs with their min-max; CPU time is given
too, since other work on the machine (the load average is printed) stretches wall time.

Run:  python benchmarks/bench_montecarlo.py [--samples 100000] [--repeats 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt

from odocov.io import read_log
from odocov.log import steps_from
from odocov.montecarlo.sampling import STREAM_RUNS, draw_parameters, sample_runs
from odocov.params import DEFAULT_EFFECTS, RobotParams, load_params
from odocov.propagation.kinematics import Integration, dead_reckon
from odocov.simulate import random_path, simulate_run
from odocov.wheels import encoder_counts

FloatArray = npt.NDArray[np.float64]
ROOT = Path(__file__).resolve().parents[1]


def straightforward(
    n_right: FloatArray, n_left: FloatArray, rows: FloatArray, n0: float, chunk: int = 256
) -> FloatArray:
    """Arc endpoints of many parameter sets, the way a newcomer would write it in numpy:
    a (chunk x steps) array of headings, cos and sin, sums (the paper's eq. 1 with the chord).

    The chunk is the baseline's best of those tried: 2e4 runs over the 6051-step path
    took 22.1, 16.4, 25.0 and 30.1 s in chunks of 64, 256, 1024 and 4096 runs (one-off,
    load average about 5).
    """
    scale = 2.0 * math.pi / n0
    turn_r = scale * np.concatenate(([0.0], np.cumsum(n_right)))
    turn_l = scale * np.concatenate(([0.0], np.cumsum(n_left)))
    a_r, a_l = scale * n_right, scale * n_left
    out = np.empty((rows.shape[0], 3))
    for first in range(0, rows.shape[0], chunk):
        p = rows[first : first + chunk]
        rr, rl, b = p[:, 0:1], p[:, 1:2], p[:, 2:3]
        heading = (rr * turn_r[:-1] - rl * turn_l[:-1]) / b
        s_r, s_l = rr * a_r, rl * a_l
        ds, dtheta = 0.5 * (s_r + s_l), (s_r - s_l) / b
        chord = ds * np.sinc(dtheta / (2.0 * math.pi))  # ds sin(dtheta/2) / (dtheta/2)
        direction = heading + 0.5 * dtheta
        out[first : first + chunk, 0] = np.sum(chord * np.cos(direction), axis=1)
        out[first : first + chunk, 1] = np.sum(chord * np.sin(direction), axis=1)
        out[first : first + chunk, 2] = ((rr * turn_r[-1] - rl * turn_l[-1]) / b)[:, 0]
    return out


def timed(fn: Callable[[], object], repeats: int) -> dict[str, float]:
    """Median, min and max wall time [s], and the median CPU time of this process."""
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return {
        "median_s": float(np.median(wall)),
        "min_s": float(np.min(wall)),
        "max_s": float(np.max(wall)),
        "cpu_median_s": float(np.median(cpu)),
    }


def _draws(params: RobotParams, samples: int, seed: int) -> FloatArray:
    """The parameter sets sample_runs draws for this seed (stream by stream)."""
    streams = math.ceil(samples / STREAM_RUNS)
    children = np.random.default_rng(seed).spawn(streams)
    sizes = [min(STREAM_RUNS, samples - j * STREAM_RUNS) for j in range(streams)]
    return np.concatenate(
        [
            draw_parameters(params, DEFAULT_EFFECTS, s, c)
            for c, s in zip(children, sizes, strict=True)
        ]
    )


def bench_log(
    name: str, nr: FloatArray, nl: FloatArray, params: RobotParams, samples: int, repeats: int
) -> dict[str, object]:
    n0 = params.counts_per_revolution
    rows = _draws(params, samples, seed=1)
    travelled = float(np.sum(np.abs(nr) + np.abs(nl)) * math.pi * params.right_wheel_radius_m / n0)

    def series(threads: int) -> Callable[[], object]:
        return lambda: sample_runs(
            nr, nl, params, rng=np.random.default_rng(1), samples=samples,
            integration=Integration.ARC, threads=threads, keep=samples,
        )  # fmt: skip

    result: dict[str, object] = {"log": name, "steps": int(nr.shape[0]), "samples": samples}
    result["series_1_thread"] = timed(series(1), repeats)
    result["series_2_threads"] = timed(series(2), repeats)
    result["baseline"] = timed(lambda: straightforward(nr, nl, rows, n0), repeats)
    result["dead_reckon"] = timed(
        lambda: dead_reckon(nr, nl, rows, n0, integration=Integration.ARC), max(1, repeats // 2)
    )
    # the same endpoints, to rounding
    got = sample_runs(nr, nl, params, rng=np.random.default_rng(1), samples=samples,
                      integration=Integration.ARC, keep=samples)  # fmt: skip
    ends = got.kept_at(int(nr.shape[0])) + got.nominal[0]
    result["largest_difference_per_m_travelled"] = float(
        np.max(np.abs(ends - straightforward(nr, nl, rows, n0))) / travelled
    )
    base = result["baseline"]["median_s"]  # type: ignore[index]
    for key in ("series_1_thread", "series_2_threads", "dead_reckon"):
        result[f"baseline_over_{key}"] = base / result[key]["median_s"]  # type: ignore[index]
    return result


def bench_noise(
    nr: FloatArray, nl: FloatArray, params: RobotParams, samples: int, repeats: int
) -> dict[str, object]:
    def noisy(threads: int) -> Callable[[], object]:
        return lambda: sample_runs(
            nr, nl, params, rng=np.random.default_rng(2), samples=samples,
            integration=Integration.ARC, model_noise=True, threads=threads,
        )  # fmt: skip

    out: dict[str, object] = {"steps": int(nr.shape[0]), "samples": samples}
    out["1_thread"] = timed(noisy(1), repeats)
    out["2_threads"] = timed(noisy(2), repeats)
    one = out["1_thread"]["median_s"]  # type: ignore[index]
    out["ns_per_run_step"] = 1e9 * one / (samples * nr.shape[0])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()

    params = load_params(ROOT / "sample_logs" / "robot.toml")
    log = read_log(ROOT / "sample_logs" / "curve_90")
    curve = steps_from(encoder_counts(log.wheels, params), float(log.fixes.t_s[0]))
    rng = np.random.default_rng(12)
    sim = simulate_run(random_path(rng, 14), params, rng)
    wander = steps_from(sim.encoders)

    report: dict[str, object] = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cores": len(os.sched_getaffinity(0)),
        "load_average_before": os.getloadavg(),
    }
    report["logs"] = [
        bench_log("sample_logs/curve_90", curve.n_right, curve.n_left, params, args.samples,
                  args.repeats),
        bench_log("random path (seed 12)", wander.n_right, wander.n_left, params, args.samples,
                  args.repeats),
    ]  # fmt: skip
    report["model_noise"] = bench_noise(
        curve.n_right, curve.n_left, params, args.samples // 10, max(3, args.repeats // 2)
    )
    report["load_average_after"] = os.getloadavg()
    for entry in report["logs"]:  # type: ignore[attr-defined]
        s1, s2, b = entry["series_1_thread"], entry["series_2_threads"], entry["baseline"]
        print(
            f"{entry['log']}: {entry['steps']} steps, {entry['samples']} runs\n"
            f"  series      1 thread {s1['median_s']:.3f} s ({s1['min_s']:.3f}-{s1['max_s']:.3f}),"
            f" 2 threads {s2['median_s']:.3f} s ({s2['min_s']:.3f}-{s2['max_s']:.3f})\n"
            f"  baseline    {b['median_s']:.3f} s ({b['min_s']:.3f}-{b['max_s']:.3f});"
            f" dead_reckon {entry['dead_reckon']['median_s']:.3f} s\n"
            f"  ratio       baseline / series = {entry['baseline_over_series_1_thread']:.1f}x"
            f" (1 thread), {entry['baseline_over_series_2_threads']:.1f}x (2 threads);"
            f" endpoints agree to {entry['largest_difference_per_m_travelled']:.1e} per m"
        )
    noise = report["model_noise"]
    print(
        f"model noise, {noise['samples']} runs x {noise['steps']} steps:"  # type: ignore[index]
        f" 1 thread {noise['1_thread']['median_s']:.3f} s,"  # type: ignore[index]
        f" 2 threads {noise['2_threads']['median_s']:.3f} s,"  # type: ignore[index]
        f" {noise['ns_per_run_step']:.0f} ns per run and step"  # type: ignore[index]
    )
    print(
        f"load average before {report['load_average_before']}, after {report['load_average_after']}"
    )
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
