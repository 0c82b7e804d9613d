"""Throughput of the propagation: batch (endpoint only, every step) and streaming.

Targets (issue 2): batch endpoint-only >= 10 M steps/s on 10^6 steps, streaming
<= 20 us per step. Each method runs in its default integration scheme (arc; euler for
the paper's method), the exact method also with euler to show what the arc costs. The
baseline is the straightforward loop a newcomer would write (the paper's eq. 1, one numpy 3x3
update per step), timed in the same process, so the ratio says what the vectorised
form buys on this machine.

Every figure is the median of ``--repeats`` runs (default 5) with its range and the
1-minute load average. The cosine and sine of as many headings are timed too, to show
their share of a batch step.

Run:  python benchmarks/bench_propagation.py [--steps 1000000] [--write | --json out.json]
"""

from __future__ import annotations

import argparse
import math
import platform
from pathlib import Path

import numpy as np
from _results import add_output_options, output_path, timed_runs, write_results

from odocov.params import ModelForm, ModelUncertainty, RobotParams
from odocov.propagation import Integration, Method, default_integration, make_propagator, propagate

RESULTS = Path(__file__).parent / "results" / "propagation.json"


def _params() -> RobotParams:
    return RobotParams(
        counts_per_revolution=4000,
        right_wheel_radius_m=0.0898,
        left_wheel_radius_m=0.0898,
        wheelbase_m=0.7543,
        sigma_right_wheel_radius_m=2e-4,
        sigma_left_wheel_radius_m=2e-4,
        sigma_wheelbase_m=5e-4,
        model=ModelUncertainty(ModelForm.INCREMENT, xy=1e-6, heading=1e-6),
    )


def _counts(steps: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A wandering 1 kHz drive: ~0.3 m/s with slowly varying curvature."""
    base = 4.0 + np.cumsum(rng.normal(0, 0.05, steps)).clip(-3, 3)
    turn = 2.0 * np.sin(np.arange(steps) / 5000.0)
    return np.round(base + turn), np.round(base - turn)


def _rate(steps: int, r: dict[str, float]) -> str:
    """M steps/s at the median, and over the range of runs."""
    return (
        f"{steps / r['median_s'] / 1e6:5.1f} M steps/s"
        f" ({steps / r['max_s'] / 1e6:.1f}-{steps / r['min_s'] / 1e6:.1f})"
    )


def _naive_exact(nr: np.ndarray, nl: np.ndarray, p: RobotParams) -> np.ndarray:
    """The textbook loop: A, P and C as 3x3 numpy matrices updated every step."""
    rr, rl, b, n0 = p.right_wheel_radius_m, p.left_wheel_radius_m, p.wheelbase_m, 4000.0
    a = np.zeros((3, 3))
    big_p = np.zeros((3, 3))
    xi = np.diag([p.model.xy, p.model.xy, p.model.heading])
    h = 0.0
    for n_r, n_l in zip(nr, nl, strict=True):
        a_r, a_l = 2 * math.pi * n_r / n0, 2 * math.pi * n_l / n0
        s_r, s_l = rr * a_r, rl * a_l
        ds, dth = 0.5 * (s_r + s_l), (s_r - s_l) / b
        c, s = math.cos(h), math.sin(h)
        g = np.array(
            [[a_r / 2 * c, a_l / 2 * c, 0.0], [a_r / 2 * s, a_l / 2 * s, 0.0],
             [a_r / b, -a_l / b, -dth / b]]
        )  # fmt: skip
        f = np.eye(3)
        f[0, 2], f[1, 2] = -ds * s, ds * c
        a = f @ a + g
        big_p = f @ big_p @ f.T + math.sqrt(ds * ds + dth * dth) * xi
        h += dth
    return a @ p.cov_params @ a.T + big_p


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--stream-steps", type=int, default=50_000)
    parser.add_argument("--baseline-steps", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5, help="runs of each figure (median)")
    add_output_options(parser, RESULTS)
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    p = _params()
    nr, nl = _counts(args.steps, rng)
    results: dict[str, object] = {
        "steps": args.steps,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "repeats": args.repeats,
    }
    print(f"batch propagation, {args.steps:,} steps (median of {args.repeats}, min-max)")
    runs = [(m, default_integration(m)) for m in Method] + [(Method.EXACT, Integration.EULER)]
    for method, scheme in runs:
        name = f"{method.value} {scheme.value}"
        t_end = timed_runs(
            lambda m=method, s=scheme: propagate(nr, nl, p, method=m, integration=s),
            args.repeats,
        )
        every = np.arange(args.steps + 1)
        t_all = timed_runs(
            lambda m=method, s=scheme, at=every: propagate(
                nr, nl, p, method=m, integration=s, at=at
            ),
            args.repeats,
        )
        print(f"  {name:14s} endpoint only {_rate(args.steps, t_end)}"
              f"   every step's C {_rate(args.steps, t_all)}"
              f"   load {t_end['load1_before']:.1f}-{t_all['load1_after']:.1f}")  # fmt: skip
        results[f"batch_{method.value}_{scheme.value}_endpoint"] = t_end
        results[f"batch_{method.value}_{scheme.value}_all_steps"] = t_all

    # What the headings' cosine and sine alone cost, for the same number of steps.
    heading = np.cumsum((nr - nl) * 1e-4)
    trig = timed_runs(lambda: (np.cos(heading), np.sin(heading)), args.repeats)
    share = trig["median_s"] / results["batch_exact_arc_endpoint"]["median_s"]  # type: ignore[index]
    print(f"  cos and sin of {args.steps:,} headings: {trig['median_s'] * 1e3:.0f} ms"
          f" ({trig['min_s'] * 1e3:.0f}-{trig['max_s'] * 1e3:.0f}), {100 * share:.0f} % of"
          " the exact arc endpoint-only time")  # fmt: skip
    results["cos_sin"] = trig

    print(f"streaming propagation, {args.stream_steps:,} steps")
    sr, sl = nr[: args.stream_steps].tolist(), nl[: args.stream_steps].tolist()
    for method in Method:
        prop = make_propagator(p, method)

        def run(prop: object = prop) -> None:
            step = prop.step  # type: ignore[attr-defined]
            for a, b in zip(sr, sl, strict=True):
                step(a, b)

        r = timed_runs(run, args.repeats)
        us = r["median_s"] / args.stream_steps * 1e6
        low, high = (r[k] / args.stream_steps * 1e6 for k in ("min_s", "max_s"))
        print(f"  {method.value} {default_integration(method).value:8s} {us:5.2f} us per step"
              f" ({low:.2f}-{high:.2f})")  # fmt: skip
        results[f"stream_{method.value}"] = r
        results[f"stream_{method.value}_us_per_step"] = us

    k = args.baseline_steps
    euler = Integration.EULER
    t_naive = timed_runs(lambda: _naive_exact(nr[:k], nl[:k], p), args.repeats)
    t_batch = timed_runs(lambda: propagate(nr[:k], nl[:k], p, integration=euler), args.repeats)
    naive_c = _naive_exact(nr[:k], nl[:k], p)
    batch_c = propagate(nr[:k], nl[:k], p, integration=euler).cov[0]
    agree = float(np.abs(naive_c - batch_c).max() / np.abs(batch_c).max())
    ratio = t_naive["median_s"] / t_batch["median_s"]
    print(f"baseline: textbook numpy loop (exact method, euler), {k:,} steps, same process")
    print(f"  loop {_rate(k, t_naive)}, batch {_rate(k, t_batch)}:"
          f" batch is {ratio:.0f}x faster (results agree to {agree:.1e})")  # fmt: skip
    results["baseline_loop"] = t_naive
    results["baseline_batch"] = t_batch
    results["batch_over_loop"] = ratio
    write_results(output_path(args, RESULTS), results)


if __name__ == "__main__":
    main()
