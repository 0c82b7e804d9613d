r"""The README's performance table, made from the figures in ``benchmarks/results/``.

Each row is one figure of a benchmark script (the median of its runs, the range of the
runs, the 1-minute load average around them) beside its target (issue 14), read from
the JSON files the scripts write with ``--write``:

    python benchmarks/bench_verify.py --load 2 --write
    python benchmarks/bench_readers.py --messages 1000000 --no-baseline --raw --write
    python benchmarks/bench_readers.py --messages 1000000 \
        --json benchmarks/results/readers_baseline.json
    python benchmarks/bench_readers.py --messages 10000000 --no-baseline --write
    python benchmarks/bench_csv.py --write
    python benchmarks/bench_propagation.py --write
    python benchmarks/bench_calibrate.py --write
    python benchmarks/table.py            # prints the table
    python benchmarks/table.py --write    # and puts it into README.md between its markers

A figure whose file is missing is left out (and named on stderr).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
README = HERE.parent / "README.md"
BEGIN = "<!-- performance table: made by benchmarks/table.py from its results; do not edit -->"
END = "<!-- end of the performance table -->"
STORAGES = {"mcap": "ROS 2 `.mcap`", "sqlite3": "ROS 2 sqlite3", "ros1": "ROS 1 `.bag`"}

Row = tuple[str, str, str, str, str, Any]  # figure, target, median (range), load, script, runs


def _load(name: str) -> Any:
    path = RESULTS / name
    if not path.exists():
        print(f"table: {path} is missing; its rows are left out", file=sys.stderr)
        return None
    return json.loads(path.read_text(encoding="utf-8"))


def _s(value: float) -> str:
    """Seconds with three significant digits (ms below 0.1 s)."""
    if value < 0.1:
        return f"{value * 1e3:.3g} ms"
    return f"{value:.3g} s"


def _range(low: float, high: float, unit: Callable[[float], str] = _s) -> str:
    return f"{unit(low)}–{unit(high)}"


def _load_range(a: float, b: float) -> str:
    low, high = min(a, b), max(a, b)
    return f"{low:.1f}" if f"{low:.1f}" == f"{high:.1f}" else f"{low:.1f}–{high:.1f}"


def _mb(value: float) -> str:
    return f"{value:.0f} MB"


def _verify_rows(doc: Any) -> list[Row]:
    rows: list[Row] = []
    n = doc["logs"]
    targets = {"many_jobs1": "≤ 1.5 s", "many_jobs2": "≤ 0.6× `--jobs 1`"}
    labels = {
        "many_jobs1": f"`verify` of {n} short CSV logs, `--jobs 1`",
        "many_jobs2": "the same, `--jobs 2`",
        "halves_together": "baseline: two `--jobs 1` processes at once, half the logs each",
        "load_jobs1": f"the same, {doc.get('load_processes', 2)} busy processes, `--jobs 1`",
        "load_jobs2": f"the same, {doc.get('load_processes', 2)} busy processes, `--jobs 2`",
        "one_log": "`verify` of one short CSV log (whole process)",
        "help": "`odocov --help` (whole process)",
    }
    ratio_of = {
        "many_jobs2": "many_ratio",
        "load_jobs2": "load_ratio",
        "halves_together": "halves_ratio",
    }
    for key, label in labels.items():
        r = doc.get(key)
        if r is None:
            continue
        text = f"{_s(r['median_s'])} ({_range(r['min_s'], r['max_s'])})"
        if key in ratio_of:
            text += f"; {doc[ratio_of[key]]:.2f}× `--jobs 1`"
        target = targets.get(key, "≤ 0.5 s" if key == "one_log" else "")
        rows.append(
            (label, target, text,
             _load_range(r["load_before"], r["load_after"]), "bench_verify.py", r["runs"])
        )  # fmt: skip
    return rows


def _reader_rows(doc: Any, big: bool) -> list[Row]:
    rows: list[Row] = []
    n = doc["messages"]
    count = f"{n / 1e6:g} M"
    for fmt, entry in doc["results"].items():
        ours, cat = entry["odocov"], entry["cat"]
        t = ours["seconds"]
        load = ours.get("load1")
        load_text = _load_range(load["min"], load["max"]) if load else "see file"
        name = STORAGES.get(fmt, fmt)
        if big:
            peak = ours["peak_rss_mb"]
            rows.append(
                (f"`replay` of a {count}-message {name} ({entry['bytes'] / 1e9:.2f} GB): peak RSS",
                 "≤ 300 MB", f"{_mb(peak['median'])} ({_range(peak['min'], peak['max'], _mb)})",
                 load_text, "bench_readers.py", len(entry["runs"]["odocov"]))
            )  # fmt: skip
            rows.append(
                (f"… its time (after imports; `cat` {_s(cat['seconds']['median'])})", "",
                 f"{_s(t['median'])} ({_range(t['min'], t['max'])})", load_text,
                 "bench_readers.py", len(entry["runs"]["odocov"]))
            )  # fmt: skip
            continue
        over = entry["odocov_over_cat"]
        target = "≤ 10× `cat`" if fmt == "mcap" else ""
        text = f"{_s(t['median'])} ({_range(t['min'], t['max'])}); {over['median']:.1f}× `cat`"
        if "speedup" in entry:
            text += f", {entry['speedup']['median']:.1f}× faster than the rosbags script"
        rows.append(
            (f"`replay` of a {count}-message {name} (after imports; `cat`"
             f" {_s(cat['seconds']['median'])})", target, text, load_text, "bench_readers.py",
             len(entry["runs"]["odocov"]))
        )  # fmt: skip
    return rows


def _baseline_rows(doc: Any) -> list[Row]:
    """The plain rosbags script against ``odocov replay``, taking turns with it."""
    rows: list[Row] = []
    for fmt, entry in doc["results"].items():
        if "speedup" not in entry:
            continue
        up, base, load = entry["speedup"], entry["baseline"], entry["odocov"].get("load1")
        t = base["seconds"]
        text = (
            f"{_s(t['median'])} ({_range(t['min'], t['max'])});"
            f" {up['median']:.1f}× ({up['min']:.1f}–{up['max']:.1f}); peak"
            f" {_mb(base['peak_rss_mb']['median'])} against"
            f" {_mb(entry['odocov']['peak_rss_mb']['median'])}"
        )
        label = (
            f"the rosbags script (AnyReader, deserialise each message) on the 1 M-message"
            f" {STORAGES.get(fmt, fmt)}, in a series of its own: its time; `replay`'s"
            " speed-up and peak RSS against it"
        )
        rows.append(
            (label, "", text, _load_range(load["min"], load["max"]) if load else "",
             "bench_readers.py", len(entry["runs"]["baseline"]))
        )  # fmt: skip
    return rows


def _csv_rows(doc: Any) -> list[Row]:
    rows: list[Row] = []
    long = doc.get("long_log")
    if long is not None:
        m = long["odocov-replay"]
        t, load = m["seconds"], m.get("load1")
        load_text = (
            _load_range(load["min"], load["max"])
            if load
            else str(doc.get("load_before", "")).split(" ", 1)[0]
        )
        peak = m.get("peak_rss_mb_range")
        peak_text = _mb(m["peak_rss_mb"]) + (
            f" ({_range(peak['min'], peak['max'], _mb)})" if peak else ""
        )
        rows.append(
            (f"`replay` of a {long['rows'] / 1e6:g} M-row CSV log ({long['file_mb']:.0f} MB)",
             "≤ 5 s, ≤ 1 GB", f"{_s(t['median'])} ({_range(t['min'], t['max'])}), {peak_text}",
             load_text, "bench_csv.py", m.get("runs", 3))
        )  # fmt: skip
    if long is not None and "odocov-read" in long:
        m, base = long["odocov-read"], long["loadtxt"]
        t, load = m["seconds"], m.get("load1")
        rows.append(
            (f"… reading it alone (`np.loadtxt`: {_s(base['seconds']['median'])},"
             f" {_mb(base['peak_rss_mb'])})", "",
             f"{_s(t['median'])} ({_range(t['min'], t['max'])}), {_mb(m['peak_rss_mb'])}",
             _load_range(load["min"], load["max"]) if load else "", "bench_csv.py",
             m.get("runs", 3))
        )  # fmt: skip
    short = doc.get("short_log")
    if short is not None:
        ours, numpy_, pandas = (
            short[k] for k in ("odocov read_csv_log", "np.loadtxt", "pandas.read_csv")
        )
        load_text = (
            _load_range(ours["load1_before"], ours["load1_after"]) if "load1_before" in ours else ""
        )
        rows.append(
            ("reading a short CSV log (931 rows, 2 fixes), in process", "",
             f"{_s(ours['median'])} ({_range(ours['min'], ours['max'])}); `np.loadtxt`"
             f" {_s(numpy_['median'])}, pandas {_s(pandas['median'])}", load_text,
             "bench_csv.py", ours.get("runs", ""))
        )  # fmt: skip
    return rows


def _propagation_rows(doc: Any) -> list[Row]:
    rows: list[Row] = []
    steps = doc["steps"]
    for key, label, target in (
        ("batch_exact_arc_endpoint", "batch propagation, exact method, arc, endpoint only",
         "≥ 10 M steps/s"),
        ("batch_paper_euler_endpoint", "batch propagation, the paper's method, euler", ""),
        ("batch_sigma_arc_endpoint", "batch propagation, sigma points, arc", ""),
    ):  # fmt: skip
        r = doc.get(key)
        if r is None:
            continue
        rate = steps / r["median_s"] / 1e6
        rows.append(
            (f"{label} ({steps / 1e6:g} M steps)", target,
             f"{rate:.1f} M steps/s ({steps / r['max_s'] / 1e6:.1f}–"
             f"{steps / r['min_s'] / 1e6:.1f})", _load_range(r["load1_before"], r["load1_after"]),
             "bench_propagation.py", r["runs"])
        )  # fmt: skip
    trig, exact = doc.get("cos_sin"), doc.get("batch_exact_arc_endpoint")
    if trig is not None and exact is not None:
        rows.append(
            (f"numpy's cos and sin of {steps / 1e6:g} M headings alone", "",
             f"{_s(trig['median_s'])} ({_range(trig['min_s'], trig['max_s'])}): "
             f"{100 * trig['median_s'] / exact['median_s']:.0f} % of the exact arc time",
             _load_range(trig["load1_before"], trig["load1_after"]), "bench_propagation.py",
             trig["runs"])
        )  # fmt: skip
    for method, target in (("exact", "≤ 20 µs"), ("sigma", "≤ 20 µs")):
        r = doc.get(f"stream_{method}")
        if r is None:
            continue
        us = doc[f"stream_{method}_us_per_step"]
        scale = us / r["median_s"]
        text = f"{us:.1f} µs ({r['min_s'] * scale:.1f}–{r['max_s'] * scale:.1f})"
        rows.append(
            (f"streaming propagation, {method} method, a step", target, text,
             _load_range(r["load1_before"], r["load1_after"]), "bench_propagation.py", r["runs"])
        )  # fmt: skip
    loop, batch = doc.get("baseline_loop"), doc.get("baseline_batch")
    if loop is not None and batch is not None:
        rows.append(
            ("batch against the textbook numpy loop (same process)", "",
             f"{doc['batch_over_loop']:.0f}× faster", _load_range(
                 loop["load1_before"], batch["load1_after"]), "bench_propagation.py", loop["runs"])
        )  # fmt: skip
    return rows


def _calibrate_rows(doc: Any) -> list[Row]:
    rows: list[Row] = []
    for r in doc["series"]:
        label = (
            f"`calibrate` of {doc['runs']} simulated runs, a fix every {r['fix_every_s']:g} s"
            f" ({r['fixes']} fixes; whole process)"
        )
        text = f"{_s(r['median_s'])} ({_range(r['min_s'], r['max_s'])})"
        load = _load_range(r["load1_before"], r["load1_after"])
        rows.append((label, "", text, load, "bench_calibrate.py", r["runs"]))
    return rows


def table() -> str:
    """The table, in Markdown."""
    sections: list[tuple[str, Callable[[Any], list[Row]]]] = [
        ("verify.json", _verify_rows),
        ("readers.json", lambda doc: _reader_rows(doc, big=False)),
        ("readers_baseline.json", _baseline_rows),
        ("readers_10000000.json", lambda doc: _reader_rows(doc, big=True)),
        ("csv.json", _csv_rows),
        ("propagation.json", _propagation_rows),
        ("calibrate.json", _calibrate_rows),
    ]
    rows: list[Row] = []
    for name, rows_of in sections:  # a results file not written yet adds no rows
        doc = _load(name)
        if doc is not None:
            rows += rows_of(doc)
    lines = [
        "| figure | target | median (min–max) | runs | load | script |",
        "| --- | --- | --- | ---: | ---: | --- |",
    ]
    lines += [f"| {a} | {b} | {c} | {f} | {d} | `{e}` |" for a, b, c, d, e, f in rows]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help=f"replace the table in {README}")
    args = parser.parse_args()
    text = table()
    print(text, end="")
    if args.write:
        readme = README.read_text(encoding="utf-8")
        if BEGIN not in readme or END not in readme:
            raise SystemExit(f"{README}: no markers {BEGIN!r} ... {END!r}")
        head, rest = readme.split(BEGIN, 1)
        _, tail = rest.split(END, 1)
        README.write_text(f"{head}{BEGIN}\n{text}{END}{tail}", encoding="utf-8")
        print(f"table written to {README}", file=sys.stderr)


if __name__ == "__main__":
    main()
