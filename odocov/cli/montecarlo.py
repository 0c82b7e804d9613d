"""``odocov montecarlo``: Monte Carlo of a log against its propagations (the paper's sec. III)."""

from __future__ import annotations

import math
import secrets
from pathlib import Path

import click
import numpy as np

from odocov import __version__
from odocov.cli.options import (
    FloatRange,
    IntRange,
    debug_option,
    debugging,
    dir_option,
    effects_option,
    flag_notes,
    force_option,
    integration_option,
    json_option,
    log_options,
    method_option,
    no_reference_option,
    params_option,
    start_options,
    without_reference,
)
from odocov.errors import OdocovError
from odocov.guard import check_log_values, collected_warnings
from odocov.io import ReadOptions, read_log
from odocov.montecarlo import montecarlo as run_montecarlo
from odocov.params import DEFAULT_EFFECTS, EffectName, check_effects, load_params
from odocov.propagation import Integration, Method
from odocov.replay import StartSpec
from odocov.report.document import montecarlo_document
from odocov.report.files import plan_outputs
from odocov.report.text import montecarlo_notes, montecarlo_summary

#: Points along the run of the track figure.
TRACK_POINTS = 400


def parse_times(
    _ctx: click.Context, _param: click.Parameter, value: str | None
) -> tuple[float, ...]:
    """Callback: ``t1,t2`` (seconds) into times; none when the flag is absent."""
    if value is None:
        return ()
    try:
        times = tuple(float(p) for p in value.split(","))
    except ValueError:
        times = ()
    if not times or not all(math.isfinite(t) for t in times):
        from odocov.cli.options import FlagValueError

        raise FlagValueError(f"{value!r} is not a list of times in seconds (t1,t2,...)")
    return times


@click.command()
@click.argument("log", type=click.Path(path_type=Path))
@params_option
@click.option(
    "--samples",
    type=IntRange(min=10),
    default=100_000,
    show_default=True,
    help="Monte Carlo runs M.",
)
@click.option(
    "--seed",
    type=IntRange(min=0),
    help="Seed of the runs (written into the report); default: a new one each time.",
)
@effects_option
@method_option
@integration_option
@click.option(
    "--at",
    "at_times",
    metavar="T1,T2",
    callback=parse_times,
    help="Also compare at these times [s] of the log, besides the endpoint.",
)
@click.option(
    "--model-noise",
    is_flag=True,
    help="Also draw the model uncertainty (C_xi) on every step and the start pose from the"
    " first fix's covariance, and keep both in the propagations.",
)
@click.option(
    "--envelope",
    is_flag=True,
    help="Also run the paper's deterministic check: each parameter alone at +-k sigma.",
)
@click.option(
    "--k",
    "k",
    type=FloatRange(min=0.0, min_open=True),
    default=2.0,
    show_default=True,
    help="Coverage factor of --envelope.",
)
@json_option
@dir_option(
    "--out",
    "out_dir",
    "Write report.json and the figures (cloud.png, track.png, envelope.png) here.",
)
@click.option(
    "--jobs",
    "-j",
    type=IntRange(min=1),
    help="Chunks of runs worked on at once (default: every core).",
)
@start_options(given=True)
@no_reference_option
@log_options
@force_option
@debug_option
def montecarlo(
    log: Path,
    params_path: Path,
    samples: int,
    seed: int | None,
    effects: tuple[EffectName, ...],
    method: Method,
    integration: Integration | None,
    at_times: tuple[float, ...],
    model_noise: bool,
    envelope: bool,
    k: float,
    json_path: Path | None,
    out_dir: Path | None,
    jobs: int | None,
    start: StartSpec,
    no_reference: bool,
    read_options: ReadOptions,
    force: bool,
) -> None:
    """Compare the propagated covariance of LOG with Monte Carlo runs of its counts.

    The paper's verification of its propagation (De Cecco et al. 2007, section III).

    Every run draws the parameters once (--effects: normal N(p, C_p), or a uniform
    temperature or load change of the params file's [thermal] / [load]) and
    re-integrates the log's recorded counts with the same --integration as the paper,
    exact and sigma propagations it is compared with. Printed and in --json: the runs'
    mean and covariance at the endpoint (and --at times), each method's relative
    difference of 2-norms (the paper's eq. 7), Frobenius distance, axis angle,
    eigenvalue and sigma ratios, and whether it agrees within sampling error; the
    chi-square normality tests of the runs. The runs start as replay's: at the first
    reference fix (--start-heading gives a heading the fix does not know), else at
    --start, else at zero. With --json - the JSON is the only output on standard
    output.
    """
    if no_reference:
        read_options = without_reference(read_options, start)
    params = load_params(params_path)
    check_effects(params, effects, str(params_path))
    names = ["report.json", "cloud.png", "track.png"] + (["envelope.png"] if envelope else [])
    plan = plan_outputs(
        inputs=[log, params_path],
        files=[json_path],
        directories=[(out_dir, tuple(names))],
        force=force,
    )
    chosen_seed = secrets.randbits(32) if seed is None else seed
    with collected_warnings() as warned, np.errstate(all="ignore"):
        data = read_log(log, read_options)
        check_log_values(data)
        result = run_montecarlo(
            data,
            params,
            rng=np.random.default_rng(chosen_seed),
            samples=samples,
            effects=effects,
            method=method,
            integration=integration,
            at_times=at_times,
            model_noise=model_noise,
            envelope_k=k if envelope else None,
            track_points=None if out_dir is None else TRACK_POINTS,
            threads=jobs,
            start=start,
        )
    notes = [
        *flag_notes(),
        *data.notes,
        *result.start.notes,
        *warned,
        *montecarlo_notes(
            [e.value for e in effects], model_noise, declared=effects != DEFAULT_EFFECTS
        ),
    ]
    doc = montecarlo_document(
        result,
        {
            "seed": chosen_seed,
            "params": str(params_path),
            "notes": notes,
            "odocov_version": __version__,
        },
    )
    if not plan.to_stdout:
        click.echo(montecarlo_summary(doc))
    if json_path is not None:
        plan.write_json(json_path, doc)
    if out_dir is not None:
        from odocov.report.mcplots import montecarlo_figures  # matplotlib only for figures

        figures, problems = montecarlo_figures(result, debug=debugging())
        for name, png in figures.items():
            plan.write(out_dir / name, png)
        plan.write_json(out_dir / "report.json", doc)
        if problems:
            raise OdocovError("; ".join(problems))
