"""Wall time of ``odocov calibrate`` as the fixes per run grow.

Ten simulated runs of one path (straight, 90 deg arc, straight, -90 deg arc, straight:
about 35 s at 10 Hz) with a reference fix every 2, 1 and 0.5 s, calibrated with
``--fit all`` against ``sample_logs/robot.toml``, each in a fresh process (after one
untimed run: the median of ``--repeats``, with the range and the 1-minute load). The cost
grows with the fixes of a run: every run's innovations are one correlated block of the
stacked likelihood.

Run:  python benchmarks/bench_calibrate.py [--repeats 5] [--write | --json PATH]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from _results import (
    add_output_options,
    compile_bytecode,
    output_path,
    timed_runs,
    write_results,
)

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "calibrate.json"
TRUTH = HERE.parent / "sample_logs" / "vehicle_truth.toml"
PRIOR = HERE.parent / "sample_logs" / "robot.toml"
ODOCOV = [sys.executable, "-m", "odocov"]
PATH = "straight:3,arc:1:90,straight:2,arc:1:-90,straight:2"
RUNS = 10
FIX_EVERY_S = (2.0, 1.0, 0.5)


def _fixes(folder: Path) -> int:
    """Reference fixes in the logs of a folder (rows of their fixes.csv)."""
    return sum(
        sum(1 for _ in f.open(encoding="utf-8")) - 1 for f in sorted(folder.glob("*/fixes.csv"))
    )


def _calibrate(logs: Path, out: Path, repeats: int) -> dict[str, Any]:
    """``odocov calibrate`` of ``logs`` in fresh processes (:func:`timed_runs`)."""

    def once() -> None:
        out.unlink(missing_ok=True)
        done = subprocess.run(
            [*ODOCOV, "calibrate", str(logs), "--params", str(PRIOR), "--out", str(out)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        if done.returncode != 0:
            raise SystemExit(f"calibrate of {logs} failed: {done.stderr.decode()}")

    return timed_runs(once, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    add_output_options(parser, RESULTS)
    args = parser.parse_args()
    compile_bytecode()  # timed processes start as after pip install

    results: dict[str, Any] = {"runs": RUNS, "path": PATH, "series": []}
    print(f"calibrate of {RUNS} simulated runs ({PATH}), --fit all, fresh process each")
    with tempfile.TemporaryDirectory(prefix="odocov-bench-calibrate-") as tmp:
        root = Path(tmp)
        for every in FIX_EVERY_S:
            logs = root / f"every_{every:g}"
            subprocess.run(
                [*ODOCOV, "simulate", str(logs), "--params", str(TRUTH), "--fixed-params",
                 "--path", PATH, "--runs", str(RUNS), "--seed", "5", "--rate", "10",
                 "--fix-every", f"{every:g}"],
                check=True, stdout=subprocess.DEVNULL,
            )  # fmt: skip
            fixes = _fixes(logs)
            r = _calibrate(logs, root / f"every_{every:g}.toml", args.repeats)
            r.update(fix_every_s=every, fixes=fixes)
            results["series"].append(r)
            print(
                f"  a fix every {every:g} s ({fixes} fixes): {r['median_s']:.2f} s"
                f" (min {r['min_s']:.2f}, max {r['max_s']:.2f}; load"
                f" {r['load1_before']:.2f} -> {r['load1_after']:.2f})"
            )
    write_results(output_path(args, RESULTS), results, indent="  ")


if __name__ == "__main__":
    main()
