"""Wall time of ``odocov verify`` on many short CSV logs, on one log, and of ``odocov --help``.

Targets (issue 14, benchmarks rather than timed tests): 1000 short CSV logs in <= 1.5 s
with ``--jobs 1`` and in <= 0.6x that with ``--jobs 2`` on an idle machine; a one-log
verify in <= 0.5 s.

The logs are made with ``odocov simulate`` (the paper's vehicle, a 1 m straight at
50 Hz: 170 encoder samples and two fixes each) in a temporary directory. Every figure
is the median of ``--repeats`` fresh processes, with the minimum and maximum beside it,
the CPU time (user + system, the worker processes included) and the 1-minute load
average before and after, since the machine may be shared. ``--load N`` runs N busy
processes during a second pass of the ``--jobs`` measurements, which shows what
parallel work costs when the cores are taken. ``--batches`` times the pool in this
process for several batch sizes (:data:`odocov.runner.MAX_BATCH`).

Run:  python benchmarks/bench_verify.py [--logs 1000] [--repeats 5] [--load 2] [--batches]
                                         [--write | --json PATH]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from _results import add_output_options, compile_bytecode, output_path, write_results

ROBOT = Path(__file__).resolve().parents[1] / "sample_logs" / "robot.toml"
ODOCOV = [sys.executable, "-m", "odocov"]
RESULTS = Path(__file__).parent / "results" / "verify.json"


def _load() -> float:
    return os.getloadavg()[0]


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _time(command: list[str], repeats: int) -> dict[str, Any]:
    """Median, min and max wall time [s] of ``command`` in fresh processes, and its CPU time."""
    walls, cpus = [], []
    load_before = _load()
    for _ in range(repeats):
        cpu = _children_cpu_s()
        start = time.perf_counter()
        done = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        walls.append(time.perf_counter() - start)
        cpus.append(_children_cpu_s() - cpu)
        if done.returncode not in (0, 1):
            raise SystemExit(f"{' '.join(command)} failed: {done.stderr.decode()}")
    return {
        "median_s": statistics.median(walls),
        "min_s": min(walls),
        "max_s": max(walls),
        "cpu_median_s": statistics.median(cpus),
        "load_before": load_before,
        "load_after": _load(),
        "runs": repeats,
    }


def _show(label: str, r: dict[str, Any]) -> None:
    print(
        f"  {label:<22} {r['median_s']:6.3f} s  (min {r['min_s']:.3f}, max {r['max_s']:.3f};"
        f" CPU {r['cpu_median_s']:.2f} s; load {r['load_before']:.2f} -> {r['load_after']:.2f})"
    )


@contextlib.contextmanager
def _busy(count: int) -> Iterator[None]:
    """``count`` processes spinning on a core each."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        time.sleep(1.0)
        yield
    finally:
        for p in spinners:
            p.kill()
            p.wait()


def _jobs(logs: Path, repeats: int, label: str, results: dict[str, Any], key: str) -> None:
    print(f"verify of {label}")
    for jobs in (1, 2):
        r = _time(
            [*ODOCOV, "verify", str(logs), "--params", str(ROBOT), "--jobs", str(jobs)], repeats
        )
        _show(f"--jobs {jobs}", r)
        results[f"{key}_jobs{jobs}"] = r
    one, two = results[f"{key}_jobs1"], results[f"{key}_jobs2"]
    ratio = two["median_s"] / one["median_s"]
    extra = two["cpu_median_s"] / one["cpu_median_s"] - 1.0
    print(f"  --jobs 2 / --jobs 1: {ratio:.2f} of the wall time, {100 * extra:+.0f} % CPU")
    results[f"{key}_ratio"] = ratio
    results[f"{key}_extra_cpu"] = extra


def _batches(logs: Path, repeats: int, results: dict[str, Any]) -> None:
    from odocov import runner
    from odocov.params import load_params

    params = load_params(ROBOT)
    paths = sorted(logs.glob("run_*"))
    print(f"pool in this process, {len(paths)} logs, 2 workers, by batch size")
    sweep = {}
    for size in (1, 4, 8, 16, 32, 64, 128):
        runner.MAX_BATCH = size
        walls = []
        for _ in range(repeats):
            start = time.perf_counter()
            runner.verify_paths(paths, params, jobs=2)
            walls.append(time.perf_counter() - start)
        sweep[size] = statistics.median(walls)
        print(f"  at most {size:3d} a batch: {sweep[size]:.3f} s (min {min(walls):.3f})")
    results["batch_sweep_s"] = sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--load", type=int, default=0, help="busy processes for a second pass")
    parser.add_argument("--batches", action="store_true", help="also sweep the batch size")
    add_output_options(parser, RESULTS)
    args = parser.parse_args()
    compile_bytecode()  # timed processes start as after pip install

    results: dict[str, Any] = {
        "logs": args.logs,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cores": len(os.sched_getaffinity(0)),
    }
    with tempfile.TemporaryDirectory() as tmp:
        logs = Path(tmp) / "logs"
        subprocess.run(
            [*ODOCOV, "simulate", str(logs), "--params", str(ROBOT), "--path", "straight:1",
             "--runs", str(args.logs), "--seed", "1"],
            check=True, stdout=subprocess.DEVNULL,
        )  # fmt: skip
        _jobs(logs, args.repeats, f"{args.logs} short CSV logs", results, "many")
        if args.load:
            with _busy(args.load):
                _jobs(logs, args.repeats, f"the same, {args.load} busy processes", results, "load")
            results["load_processes"] = args.load
        print("start-up")
        one = _time(
            [*ODOCOV, "verify", str(logs / "run_000"), "--params", str(ROBOT)], args.repeats
        )
        _show("one-log verify", one)
        results["one_log"] = one
        helped = _time([*ODOCOV, "--help"], args.repeats)
        _show("odocov --help", helped)
        results["help"] = helped
        if args.batches:
            _batches(logs, args.repeats, results)
    write_results(output_path(args, RESULTS), results)


if __name__ == "__main__":
    main()
