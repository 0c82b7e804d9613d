"""CSV reader speed and memory: a short log, 1000 short logs verified, and a 10 M-row log.

Three figures, each against baselines measured the same way on the same machine:

- **short log** (``sample_logs/curve_90``: 931 encoder rows, 2 fixes), in this process:
  ``read_csv_log`` against ``np.loadtxt`` and ``pandas.read_csv`` of the same two files
  (numbers only: neither checks a cell, names a line or drops a duplicate). Median of
  ``--repeat`` runs (at least 5) with the range;
- **1000 short logs** (copies of that log): ``verify_paths(..., jobs=1)`` (what
  ``odocov verify --jobs 1`` does after its imports), and reading alone, in a fresh
  process after the imports;
- **a long log** (``--rows``, default 10 M rows at 1 kHz, written by ``write_csv_log``):
  ``read_csv_log``, ``odocov replay`` and the two baselines, each in a fresh process
  (time after the imports, peak resident memory of that process).

    python benchmarks/bench_csv.py                  # about 2 minutes on 2 cores
    python benchmarks/bench_csv.py --rows 1000000 --write

Figures are printed; ``--write`` also writes them to ``benchmarks/results/csv.json``.
The machine's load (``/proc/loadavg``) is recorded before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from _results import add_output_options, compile_bytecode, output_path, write_results

REPO = Path(__file__).resolve().parents[1]
SHORT_LOG = REPO / "sample_logs" / "curve_90"
ROBOT_TOML = REPO / "sample_logs" / "robot.toml"
RESULTS = Path(__file__).parent / "results" / "csv.json"
ENCODER_DTYPE = [("t", "f8"), ("left", "i8"), ("right", "i8")]


def load() -> str:
    try:
        return Path("/proc/loadavg").read_text(encoding="ascii").strip()
    except OSError:
        return "unknown"


def timed(run: Callable[[], object], repeat: int) -> dict[str, float]:
    """Median, min and max seconds of ``repeat`` runs (after one warm-up run)."""
    run()
    seconds = []
    before = load1()
    for _ in range(repeat):
        started = time.perf_counter()
        run()
        seconds.append(time.perf_counter() - started)
    return {**spread(seconds), "load1_before": before, "load1_after": load1(), "runs": repeat}


# -- baselines ---------------------------------------------------------------------------


def loadtxt_log(root: Path) -> object:
    encoders = np.loadtxt(root / "encoders.csv", delimiter=",", skiprows=1, dtype=ENCODER_DTYPE)
    fixes_path = root / "fixes.csv"
    fixes = np.loadtxt(fixes_path, delimiter=",", skiprows=1) if fixes_path.exists() else None
    return encoders, fixes


def pandas_log(root: Path) -> object:
    import pandas as pd

    encoders = pd.read_csv(root / "encoders.csv")
    fixes_path = root / "fixes.csv"
    return encoders, pd.read_csv(fixes_path) if fixes_path.exists() else None


# -- workers (each run in a fresh process) -----------------------------------------------


def peak_mb() -> float:
    """VmHWM of this process [MB] (not ru_maxrss, which Linux carries over through exec)."""
    with open("/proc/self/status", encoding="ascii") as handle:
        for line in handle:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1e3
    return float("nan")


def worker(which: str, path: Path) -> None:
    # Each worker imports what it needs before the clock starts (pandas only its own).
    if which == "pandas":
        import pandas  # noqa: F401
    import odocov.cli.main
    from odocov.io.csvdir import read_csv_log
    from odocov.params import load_params
    from odocov.runner import verify_paths

    started = time.perf_counter()
    result: Any = None
    if which == "odocov-read":
        result = len(read_csv_log(path).wheels)
    elif which == "loadtxt":
        result = len(loadtxt_log(path)[0])  # type: ignore[index]
    elif which == "pandas":
        result = len(pandas_log(path)[0])  # type: ignore[index]
    elif which == "odocov-replay":
        with tempfile.TemporaryDirectory() as out:
            doc = Path(out) / "replay.json"
            args = ["replay", str(path), "--params", str(ROBOT_TOML), "--json", str(doc)]
            odocov.cli.main.cli.main(args, standalone_mode=False)
            result = json.loads(doc.read_text())["steps"]
    elif which == "verify-1000":
        result = verify_paths([path], load_params(ROBOT_TOML), jobs=1).verdict.value
    elif which == "read-1000":
        result = sum(len(read_csv_log(p).wheels) for p in sorted(path.iterdir()))
    seconds = time.perf_counter() - started
    print(json.dumps({"seconds": seconds, "peak_rss_mb": peak_mb(), "result": result}))


def load1() -> float:
    """The 1-minute load average."""
    return os.getloadavg()[0]


def spread(values: list[float]) -> dict[str, float]:
    """Median, minimum and maximum."""
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def measure(which: str, path: Path, repeat: int) -> dict[str, Any]:
    """``repeat`` runs of one figure, each in a fresh process, with the load before each."""
    runs = []
    for _ in range(repeat):
        before = load1()
        proc = subprocess.run(
            [sys.executable, __file__, "--worker", which, str(path)],
            check=True,
            capture_output=True,
            text=True,
        )
        runs.append({**json.loads(proc.stdout.strip().splitlines()[-1]), "load1": before})
    return {
        "seconds": spread([r["seconds"] for r in runs]),
        "peak_rss_mb": statistics.median(r["peak_rss_mb"] for r in runs),
        "peak_rss_mb_range": spread([r["peak_rss_mb"] for r in runs]),
        "load1": spread([r["load1"] for r in runs]),
        "runs": repeat,
        "result": runs[0]["result"],
    }


# -- the figures --------------------------------------------------------------------------


def short_log(repeat: int) -> dict[str, Any]:
    from odocov.io.csvdir import read_csv_log

    figures = {
        "odocov read_csv_log": timed(lambda: read_csv_log(SHORT_LOG), repeat),
        "np.loadtxt": timed(lambda: loadtxt_log(SHORT_LOG), repeat),
        "pandas.read_csv": timed(lambda: pandas_log(SHORT_LOG), repeat),
    }
    print(f"short log ({SHORT_LOG.name}: 931 encoder rows, 2 fixes), {repeat} runs in-process")
    for name, t in figures.items():
        print(
            f"  {name:20s} {t['median'] * 1e3:7.3f} ms  (min {t['min'] * 1e3:.3f},"
            f" max {t['max'] * 1e3:.3f})"
        )
    return figures


def many_logs(root: Path, repeat: int) -> dict[str, Any]:
    logs = root / "logs"
    for i in range(1000):
        shutil.copytree(SHORT_LOG, logs / f"run_{i:04d}")
    figures = {
        "verify --jobs 1": measure("verify-1000", logs, repeat),
        "read only": measure("read-1000", logs, repeat),
    }
    print(f"1000 short logs, fresh process each ({repeat} runs), after the imports")
    for name, m in figures.items():
        s = m["seconds"]
        print(f"  {name:20s} {s['median']:7.3f} s   (min {s['min']:.3f}, max {s['max']:.3f})"
              f"   load {m['load1']['min']:.1f}-{m['load1']['max']:.1f}")  # fmt: skip
    return figures


def long_log(root: Path, rows: int, repeat: int) -> dict[str, Any]:
    from odocov.io.csvdir import write_csv_log

    log = root / "long"
    t = np.arange(rows) * 1e-3
    k = np.arange(rows)
    left = np.floor(np.cumsum(28.0 * (1 + 0.2 * np.sin(k / 5000.0)))).astype(np.int64)
    right = np.floor(np.cumsum(28.0 * (1 + 0.2 * np.cos(k / 7000.0)))).astype(np.int64)
    started = time.perf_counter()
    write_csv_log(log, t, left, right)
    written = time.perf_counter() - started
    size_mb = (log / "encoders.csv").stat().st_size / 1e6
    del t, k, left, right
    print(f"long log: {rows:,} rows, {size_mb:.0f} MB (written in {written:.1f} s),"
          f" fresh process each ({repeat} runs)")  # fmt: skip
    figures: dict[str, Any] = {"rows": rows, "file_mb": size_mb, "write_s": written}
    for which in ("odocov-read", "odocov-replay", "loadtxt", "pandas"):
        m = measure(which, log, repeat)
        figures[which] = m
        s = m["seconds"]
        print(f"  {which:14s} {s['median']:7.2f} s (min {s['min']:.2f}, max {s['max']:.2f})"
              f"   peak RSS {m['peak_rss_mb']:6.0f} MB   load {m['load1']['min']:.1f}-"
              f"{m['load1']['max']:.1f}")  # fmt: skip
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, default=10_000_000, help="rows of the long log")
    parser.add_argument("--repeat", type=int, default=200, help="runs of the short-log figure")
    parser.add_argument("--repeat-process", type=int, default=5, help="fresh processes a figure")
    add_output_options(parser, RESULTS)
    parser.add_argument("--worker", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    compile_bytecode()  # timed processes start as after pip install
    if args.worker:
        worker(args.worker[0], Path(args.worker[1]))
        return
    report: dict[str, Any] = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_before": load(),
    }
    report["short_log"] = short_log(max(args.repeat, 5))
    with tempfile.TemporaryDirectory(prefix="odocov-bench-csv-") as tmp:
        report["thousand_short_logs"] = many_logs(Path(tmp), args.repeat_process)
        report["long_log"] = long_log(Path(tmp), args.rows, args.repeat_process)
    report["load_after"] = load()
    print(f"load average before: {report['load_before']}; after: {report['load_after']}")
    write_results(output_path(args, RESULTS), report)


if __name__ == "__main__":
    main()
