"""``odocov simulate``: synthetic runs with known truth, written as logs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click
import numpy as np

from odocov import __version__
from odocov.cli.options import FloatRange, IntRange, debug_option, force_option, params_option
from odocov.io.tables import ENCODER_SHAPES, LOG_FORMATS, write_run
from odocov.params import load_params
from odocov.report.document import json_text
from odocov.report.files import NewDirectory, plan_outputs
from odocov.simulate import (
    SEED_REFERENCE_SIGMA,
    PathSpecError,
    Segment,
    parse_path,
    simulate_run,
)

#: Control steps (or reference fixes) one simulated run may have at most: a run holds
#: about 200 bytes per step while it is made, so this bounds it to a few hundred MB.
MAX_STEPS = 2_000_000


@click.command()
@click.argument("out", type=click.Path(file_okay=False, path_type=Path))
@params_option
@click.option(
    "--path",
    "path_spec",
    required=True,
    help="Path pieces, comma-separated: straight:L (L < 0 drives backwards), arc:R:DEG"
    " (DEG > 0 turns left, counter-clockwise), spin:DEG (on the spot, > 0 left), fb:L"
    " (L forward, then back in reverse), square:SIDE[:cw|ccw] (default ccw), random:N"
    " (N random pieces). Lengths in m, angles in degrees; the run starts at x = y = 0"
    " facing +x.",
)
@click.option("--runs", type=IntRange(min=1), default=1, show_default=True,
              help="How many runs; more than one go to OUT/run_000, OUT/run_001, ...")  # fmt: skip
@click.option("--seed", type=IntRange(min=0), default=0, show_default=True,
              help="Seed of the random generator (the same seed, the same runs).")  # fmt: skip
@click.option("--rate", "rate_hz", type=FloatRange(min=0, min_open=True), default=50.0,
              show_default=True, help="Control rate [Hz].")  # fmt: skip
@click.option("--speed", "speed_mps", type=FloatRange(min=0, min_open=True), default=0.3,
              show_default=True, help="Cruise speed [m/s].")  # fmt: skip
@click.option("--turn-rate", "turn_rate_radps", type=FloatRange(min=0, min_open=True),
              default=0.5, show_default=True, help="Largest heading rate [rad/s].")  # fmt: skip
@click.option("--fix-every", "fix_every_s", type=FloatRange(min=0, min_open=True),
              help="Also take reference fixes every this many seconds.")  # fmt: skip
@click.option("--fixed-params", is_flag=True,
              help="Use the nominal parameters as the truth (no draw).")  # fmt: skip
@click.option("--no-model-noise", is_flag=True, help="No model noise on the true motion.")
@click.option("--format", "fmt", type=click.Choice(LOG_FORMATS), default="csv", show_default=True,
              help="How each run is written: a CSV log directory, an MCAP file, a ROS 2"
              " sqlite3 bag or a ROS 1 bag.")  # fmt: skip
@click.option("--encoder-shape", type=click.Choice(ENCODER_SHAPES), default="jointstate",
              show_default=True, help="Bags: a JointState or two Int32 tick topics.")  # fmt: skip
@force_option
@debug_option
def simulate(
    out: Path,
    params_path: Path,
    path_spec: str,
    runs: int,
    seed: int,
    rate_hz: float,
    speed_mps: float,
    turn_rate_radps: float,
    fix_every_s: float | None,
    fixed_params: bool,
    no_model_noise: bool,
    fmt: str,
    encoder_shape: str,
    force: bool,
) -> None:
    """Simulate runs with known truth and write them to OUT.

    One run is written into OUT itself; several go to OUT/run_000, OUT/run_001, ...
    Each holds the log (CSV: encoders.csv + fixes.csv) and truth.csv; OUT gets
    simulation.json with the settings and seed. OUT is written whole: built beside
    its place and moved there at the end; an OUT that exists is replaced only with
    --force, and only when odocov simulate wrote it.
    """
    params = load_params(params_path)
    seeds = np.random.SeedSequence(seed).spawn(runs + 1)
    segments = parse_path(path_spec, np.random.default_rng(seeds[-1]))
    _check_size(path_spec, segments, rate_hz, speed_mps, turn_rate_radps, fix_every_s)
    plan = plan_outputs(
        inputs=[params_path],
        new_directories=[NewDirectory(out, "simulation.json", "odocov simulate")],
        force=force,
    )
    manifest: dict[str, Any] = {
        "odocov_version": __version__,
        "params": str(params_path),
        "path": path_spec,
        "runs": runs,
        "seed": seed,
        "rate_hz": rate_hz,
        "speed_mps": speed_mps,
        "turn_rate_radps": turn_rate_radps,
        "fix_every_s": fix_every_s,
        "draw_parameters": not fixed_params,
        "model_noise": not no_model_noise,
        "reference_sigma": list(SEED_REFERENCE_SIGMA),
        "format": fmt,
        "logs": [],
    }
    with plan.directory(out) as building:  # becomes OUT when every run is written
        for i in range(runs):
            run = simulate_run(
                segments,
                params,
                np.random.default_rng(seeds[i]),
                rate_hz=rate_hz,
                speed_mps=speed_mps,
                turn_rate_radps=turn_rate_radps,
                draw_parameters=not fixed_params,
                model_noise=not no_model_noise,
                fix_interval_s=fix_every_s,
            )
            directory = building if runs == 1 else building / f"run_{i:03d}"
            log_path = write_run(
                directory,
                run.log,
                run.truth_t_s,
                run.truth_pose,
                fmt,
                counts_per_revolution=params.counts_per_revolution,
                encoder_shape=encoder_shape,
            )
            manifest["logs"].append(
                {
                    "log": str(out / log_path.relative_to(building)),
                    "steps": len(run.encoders) - 1,
                    "true_parameters": run.true_parameters,
                }
            )
        (building / "simulation.json").write_text(json_text(manifest), encoding="utf-8")
    click.echo(f"wrote {runs} run(s) to {out}")


def _check_size(
    spec: str,
    segments: list[Segment],
    rate_hz: float,
    speed_mps: float,
    turn_rate_radps: float,
    fix_every_s: float | None,
) -> None:
    """Refuse a run too long to simulate (``straight:1e308``) before any work.

    The steps are counted as :func:`odocov.simulate.simulate_run` makes them: each
    segment takes max(|length| / speed, |angle| / turn rate) seconds, at least one step.

    Raises:
        PathSpecError: more than MAX_STEPS control steps or reference fixes per run.
    """
    seconds = [
        max(abs(s.length_m) / speed_mps, abs(s.angle_rad) / turn_rate_radps) for s in segments
    ]
    steps = sum(max(1.0, t * rate_hz) for t in seconds)
    fixes = 0.0 if fix_every_s is None else sum(seconds) / fix_every_s
    if not (steps <= MAX_STEPS and fixes <= MAX_STEPS):
        count, what = (steps, "control steps") if fixes <= steps else (fixes, "reference fixes")
        raise PathSpecError(
            f"--path {spec!r}: a run would take {count:.3g} {what} (at most {MAX_STEPS:,} a run;"
            " shorten the path or lower --rate)"
        )
