"""Where a benchmark's figures go (printed always, written only when asked), and a timer.

``--write`` writes them to the script's file in ``benchmarks/results/`` (what
``table.py`` reads), ``--json PATH`` to a file of your choice; without either nothing
tracked is overwritten.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def compile_bytecode() -> None:
    """Compile odocov's modules to bytecode, as ``pip install`` leaves them.

    A timed process that finds a module's bytecode missing or older than its source
    compiles it first, and with PYTHONDONTWRITEBYTECODE set (as on the machine these
    figures come from) it does so in every process: 10-20 ms a changed module, part of
    no user's start-up. Benchmarks that time whole processes call this first.
    """
    import compileall

    import odocov

    compileall.compile_dir(Path(odocov.__file__).parent, quiet=1)


def add_output_options(parser: argparse.ArgumentParser, default: Path) -> None:
    """Add ``--write`` (to ``default``) and ``--json PATH`` to a benchmark's parser."""
    parser.add_argument("--write", action="store_true", help=f"write the figures to {default}")
    parser.add_argument("--json", type=Path, help="write the figures to this file")


def output_path(args: argparse.Namespace, default: Path) -> Path | None:
    """The file the figures go to, or None (print only)."""
    target: Path | None = args.json or (default if args.write else None)
    return target


def write_results(target: Path | None, results: Any, indent: str = "") -> None:
    """Write the figures as JSON to ``target`` (nothing when None) and say where."""
    if target is None:
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    print(f"{indent}figures written to {target}")


def timed_runs(fn: Callable[[], object], repeats: int) -> dict[str, float]:
    """Median, min and max seconds of ``repeats`` runs (after one warm-up), and the
    1-minute load average before and after."""
    fn()
    load_before = os.getloadavg()[0]
    seconds = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        seconds.append(time.perf_counter() - t0)
    return {
        "median_s": statistics.median(seconds),
        "min_s": min(seconds),
        "max_s": max(seconds),
        "load1_before": load_before,
        "load1_after": os.getloadavg()[0],
        "runs": repeats,
    }
