"""What a compiled loop would give the sigma method's ten dead reckonings (a probe, not odocov).

The default method re-integrates the counts with ten parameter sets (the nominal one and
the nine sigma points, :mod:`odocov.propagation.sigma`): on long logs that is most of a
replay. odocov does it with numpy, with one cosine and sine a step (the nominal's) and
about fifty passes over (9, block) arrays (:func:`odocov.propagation.kinematics.
_relative_moves`). This script times that against the straightforward recursion, a
cosine and sine per parameter set and step, written as one loop and compiled with numba
(not a dependency of odocov: ``pip install numba`` to run it), on the same counts, and
checks that the two agree. It answers how far the README's "a compiled kernel" would
go, and what it costs (numba's import and the first call's compilation).

The loop does per step and parameter set what :class:`odocov.propagation.kinematics.
BlockReckoning` does for the arc scheme: the heading from the counts summed since the
start, the chord factor sin(u)/u, and the difference from the nominal set's increment,
summed with its rounding error (two-sum) as the streaming form does.

Measured (2 cores, 10 M steps): numpy 2.16 s (2.05-2.41), the numba loop 2.54 s
(2.47-2.68), 0.9x as fast, at load 1.1 (2026-12-17); numpy's cosine and sine of as many
headings alone 1.52 s. With a cosine and sine per set and step numpy took 2.92 s
(2.90-3.06) and the loop 2.44 s (2.42-2.47) at load 0.7-0.8 a round earlier: libm's
cosines and sines are most of the loop; a loop of numpy's anchored form would drop them.

Run:  python benchmarks/bench_kernel.py [--steps 10000000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np
from _results import timed_runs

from odocov.params import load_params
from odocov.propagation.kinematics import BlockReckoning, Integration
from odocov.propagation.sigma import sigma_points

ROBOT = os.path.join(os.path.dirname(__file__), "..", "sample_logs", "robot.toml")


def _counts(steps: int) -> tuple[np.ndarray, np.ndarray]:
    """A 1 kHz drive that keeps turning, like the 10 M-row CSV of bench_csv.py."""
    rng = np.random.default_rng(3)
    right = 33.0 + rng.integers(-2, 3, steps)
    left = 28.0 + rng.integers(-2, 3, steps)
    return right.astype(np.float64), left.astype(np.float64)


def _numpy(rows: np.ndarray, n0: float, nr: np.ndarray, nl: np.ndarray) -> np.ndarray:
    reckoning = BlockReckoning(rows, n0, Integration.ARC, 0.0, relative=True)
    for i in range(0, nr.shape[0], 1 << 16):  # as a replay feeds it: blocks of a log
        reckoning.add(nr[i : i + (1 << 16)], nl[i : i + (1 << 16)])
    return reckoning.finish([nr.shape[0]])[1][:, 0, :2]


def _compiled() -> object:
    # numba imports ``coverage`` if it can: not this directory's coverage.py benchmark.
    here = os.path.dirname(os.path.abspath(__file__))
    sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != here]
    import numba  # only here: not a dependency

    @numba.njit(cache=False, fastmath=False)
    def reckon(rows: np.ndarray, scale: float, nr: np.ndarray, nl: np.ndarray) -> np.ndarray:
        m = rows.shape[0]
        sums = np.zeros((m, 4))  # x, its error, y, its error: row j minus row 0
        cum_r = 0.0
        cum_l = 0.0
        dxs = np.empty(m)
        dys = np.empty(m)
        for k in range(nr.shape[0]):
            a_r = scale * nr[k]
            a_l = scale * nl[k]
            turn_r = scale * cum_r
            turn_l = scale * cum_l
            for j in range(m):
                rr, rl, b = rows[j, 0], rows[j, 1], rows[j, 2]
                heading = (rr * turn_r - rl * turn_l) / b
                s_r = rr * a_r
                s_l = rl * a_l
                ds = 0.5 * (s_r + s_l)
                half = 0.5 * ((s_r - s_l) / b)
                if abs(half) < 0.1:  # sin(u)/u by its series: below 1e-17 relative here
                    v = half * half
                    f = 1.0 - v / 6.0 * (1.0 - v / 20.0 * (1.0 - v / 42.0 * (1.0 - v / 72.0)))
                else:
                    f = math.sin(half) / half
                length = ds * f
                direction = heading + half
                dxs[j] = length * math.cos(direction)
                dys[j] = length * math.sin(direction)
            for j in range(1, m):
                for c, value in ((0, dxs[j] - dxs[0]), (2, dys[j] - dys[0])):
                    total = sums[j, c]
                    new = total + value
                    back = new - total
                    sums[j, c + 1] += (total - (new - back)) + (value - back)
                    sums[j, c] = new
            cum_r += nr[k]
            cum_l += nl[k]
        out = np.empty((m - 1, 2))
        for j in range(1, m):
            out[j - 1, 0] = sums[j, 0] + sums[j, 1]
            out[j - 1, 1] = sums[j, 2] + sums[j, 3]
        return out

    return reckon


#: glibc gives the freed top of its heap back to the system after each large temporary,
#: so in a process like this one every numpy pass over a (10, block) array pays page
#: faults (5.7 s instead of 3.1 s here); a replay does not meet it (85 000 faults in all
#: for the 10 M-row CSV). This keeps 256 MB of the heap, as a replay in effect does.
_HEAP_PAD = "MALLOC_TOP_PAD_"


def main() -> None:
    if _HEAP_PAD not in os.environ:
        os.execve(
            sys.executable, [sys.executable, *sys.argv], {**os.environ, _HEAP_PAD: "268435456"}
        )
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000_000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    params = load_params(ROBOT)
    rows = np.vstack((params.nominal, params.nominal + sigma_points(params.cov_params)))
    n0 = float(params.counts_per_revolution)
    nr, nl = _counts(args.steps)
    print(f"ten dead reckonings (arc) of {args.steps:,} steps, median of {args.repeats} (min-max)")
    ends: dict[str, np.ndarray] = {}  # each way's answer, from its last timed run

    def by_numpy() -> None:
        ends["numpy"] = _numpy(rows, n0, nr, nl)

    t = timed_runs(by_numpy, args.repeats)
    print(f"  odocov (numpy)     {_spread(t)}")
    try:
        start = time.perf_counter()
        kernel = _compiled()
        imported = time.perf_counter() - start
    except ImportError:
        sys.exit("numba is not installed (pip install numba): only the numpy figure above")
    scale = 2.0 * math.pi / n0
    start = time.perf_counter()
    kernel(rows, scale, nr[:10], nl[:10])  # type: ignore[operator]
    compiled = time.perf_counter() - start

    def by_loop() -> None:
        ends["loop"] = kernel(rows, scale, nr, nl)  # type: ignore[operator]

    tc = timed_runs(by_loop, args.repeats)
    print(f"  numba loop         {_spread(tc)} = {t['median_s'] / tc['median_s']:.1f}x faster;"
          f" import {imported:.2f} s, first call's compilation {compiled:.2f} s")  # fmt: skip
    headings = np.cumsum(np.full(1 << 16, 1e-3))  # smooth angles, in cache-sized blocks
    start = time.perf_counter()
    for _ in range(args.steps * rows.shape[0] >> 16):
        np.cos(headings), np.sin(headings)
    trig = time.perf_counter() - start
    print(f"  numpy's cos and sin of as many smooth headings alone: {trig:.2f} s")
    rr, rl, _ = params.nominal
    path = float(np.sum(0.5 * scale * (rr * nr + rl * nl)))
    gap = float(np.max(np.abs(ends["numpy"] - ends["loop"]))) / path
    print(f"  the two agree to {gap:.1e} of the path length ({path:.0f} m)")
    print(f"  load {t['load1_before']:.2f} before, {tc['load1_after']:.2f} after")


def _spread(r: dict[str, float]) -> str:
    return f"{r['median_s']:6.2f} s ({r['min_s']:.2f}-{r['max_s']:.2f})"


if __name__ == "__main__":
    main()
