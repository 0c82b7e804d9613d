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
parallel work costs when the cores are taken. The baseline of ``--jobs 2`` is the
same logs split in two folders by hand and verified by two ``--jobs 1`` processes at
once (what two processes give on this machine, with no pool: ``halves_ratio``, their
wall time against ``--jobs 1``'s). ``--batches`` times the pool in this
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


def _run(commands: list[list[str]]) -> tuple[float, float]:
    """Wall time [s] of ``commands`` started at once, until the last one ends, and their
    CPU time (user + system, their children included)."""
    cpu = _children_cpu_s()
    start = time.perf_counter()
    running = [
        subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for c in commands
    ]
    for process, command in zip(running, commands, strict=True):
        _, err = process.communicate()
        if process.returncode not in (0, 1):
            raise SystemExit(f"{' '.join(command)} failed: {err.decode()}")
    return time.perf_counter() - start, _children_cpu_s() - cpu


def _turns(runs: dict[str, list[list[str]]], repeats: int) -> dict[str, dict[str, Any]]:
    """Median, min and max wall time [s] of each entry's commands (started together) in
    fresh processes, with its CPU time and the load before and after; the entries take
    turns, so that a busy moment of the machine hits them alike."""
    walls: dict[str, list[float]] = {name: [] for name in runs}
    cpus: dict[str, list[float]] = {name: [] for name in runs}
    load_before = _load()
    for _ in range(repeats):
        for name, commands in runs.items():
            wall, cpu = _run(commands)
            walls[name].append(wall)
            cpus[name].append(cpu)
    load_after = _load()
    return {
        name: {
            "median_s": statistics.median(walls[name]),
            "min_s": min(walls[name]),
            "max_s": max(walls[name]),
            "cpu_median_s": statistics.median(cpus[name]),
            "load_before": load_before,
            "load_after": load_after,
            "runs": repeats,
        }
        for name in runs
    }


def _time(command: list[str], repeats: int) -> dict[str, Any]:
    """:func:`_turns` of one command."""
    return _turns({"it": [command]}, repeats)["it"]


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


def _verify(logs: Path, jobs: int) -> list[str]:
    return [*ODOCOV, "verify", str(logs), "--params", str(ROBOT), "--jobs", str(jobs)]


def _halves(logs: Path) -> list[Path]:
    """The logs split in two folders (of links) by hand, beside ``logs``."""
    paths = sorted(logs.glob("run_*"))
    halves = [logs.parent / "half_a", logs.parent / "half_b"]
    middle = len(paths) // 2
    for half, part in zip(halves, (paths[:middle], paths[middle:]), strict=True):
        half.mkdir(exist_ok=True)
        for path in part:
            (half / path.name).symlink_to(path)
    return halves


def _jobs(
    logs: Path, repeats: int, label: str, results: dict[str, Any], key: str, halves: bool
) -> None:
    """``--jobs 1`` and ``--jobs 2`` in turns; with ``halves`` also the baseline of
    ``--jobs 2``: the two halves of the logs each verified by a ``--jobs 1`` process of
    its own, the two at once (no pool: each pays its own imports, nothing crosses
    between them), and one half alone."""
    print(f"verify of {label}")
    runs = {"jobs1": [_verify(logs, 1)], "jobs2": [_verify(logs, 2)]}
    if halves:
        a, b = _halves(logs)
        runs["halves_alone"] = [_verify(a, 1)]
        runs["halves_together"] = [_verify(a, 1), _verify(b, 1)]
    timed = _turns(runs, repeats)
    shown = {
        "jobs1": "--jobs 1",
        "jobs2": "--jobs 2",
        "halves_alone": "one half, --jobs 1",
        "halves_together": "both halves at once",
    }
    for name, r in timed.items():
        _show(shown[name], r)
    one, two = timed["jobs1"], timed["jobs2"]
    ratio = two["median_s"] / one["median_s"]
    extra = two["cpu_median_s"] / one["cpu_median_s"] - 1.0
    print(f"  --jobs 2 / --jobs 1: {ratio:.2f} of the wall time, {100 * extra:+.0f} % CPU")
    results[f"{key}_jobs1"], results[f"{key}_jobs2"] = one, two
    results[f"{key}_ratio"] = ratio
    results[f"{key}_extra_cpu"] = extra
    if halves:
        together = timed["halves_together"]
        results["halves_alone"], results["halves_together"] = timed["halves_alone"], together
        results["halves_ratio"] = together["median_s"] / one["median_s"]
        print(
            f"  both halves at once / --jobs 1: {results['halves_ratio']:.2f} of the wall time"
            " (what two processes give here)"
        )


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
        _jobs(logs, args.repeats, f"{args.logs} short CSV logs", results, "many", halves=True)
        if args.load:
            with _busy(args.load):
                label = f"the same, {args.load} busy processes"
                _jobs(logs, args.repeats, label, results, "load", halves=False)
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
