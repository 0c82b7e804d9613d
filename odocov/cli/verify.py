"""``odocov verify``: check the propagated uncertainty against the reference fixes of logs.

Arguments are logs or directories searched for logs (:func:`odocov.io.find_logs`);
:func:`odocov.runner.verify_paths` verifies them in parallel processes (``--jobs``)
and keeps them in input order. A log that cannot be read is reported without
losing the others (exit code 2 once all are reported); otherwise the exit code is 0
when the set passes and 1 when it fails.
"""

from __future__ import annotations

import functools
import secrets
from pathlib import Path
from typing import Any

import click

from odocov import __version__
from odocov.cli.options import (
    IntRange,
    alpha_option,
    check_method_option,
    confidence_option,
    debug_option,
    debugging,
    dir_option,
    effects_option,
    file_option,
    flag_notes,
    force_option,
    integration_option,
    json_option,
    log_options,
    params_option,
    progress_bar,
    start_options,
    write_report_dir,
)
from odocov.errors import OdocovError
from odocov.io import MissingLog, ReadOptions, find_logs
from odocov.montecarlo.endpoint import VERIFY_SAMPLES, Sampled, Sampling
from odocov.params import EffectName, check_effects, load_params
from odocov.propagation import Integration, Method
from odocov.replay import StartSpec
from odocov.report.document import verify_document
from odocov.report.files import plan_outputs
from odocov.report.text import (
    effects_notes,
    linearisation_notes,
    method_notes,
    printable,
    sampling_notes,
    verify_summary,
)
from odocov.runner import verify_paths
from odocov.verify import Verdict, with_same_robot

#: Poses kept per run for the path figure.
TRACK_POINTS = 300
#: Files written into --out.
OUT_FILES = ("report.html", "report.json", "path.png", "endpoints.png", "d2.png")


@click.command()
@click.argument("logs", nargs=-1, required=True, metavar="LOG...", type=click.Path(path_type=Path))
@params_option
@check_method_option
@integration_option
@effects_option
@click.option(
    "--samples",
    type=IntRange(min=10),
    default=VERIFY_SAMPLES,
    show_default=True,
    help="Runs per log of --method montecarlo.",
)
@click.option(
    "--seed",
    type=IntRange(min=0),
    help="Seed of --method montecarlo (written into the report); default: a new one.",
)
@confidence_option
@alpha_option
@click.option("--strict", is_flag=True, help="Fail when any endpoint is outside its ellipse.")
@click.option(
    "--same-robot",
    is_flag=True,
    help="The logs are runs of one vehicle: test them together with the cross-run covariance of"
    " their shared parameter error (stacked chi-square); its test is the verdict.",
)
@json_option
@file_option(
    "--junit", "junit_path", "Write a JUnit XML report (one test case per log) to this file."
)
@file_option(
    "--markdown",
    "markdown_path",
    "Write a Markdown summary (e.g. for $GITHUB_STEP_SUMMARY) to this file.",
)
@dir_option(
    "--out",
    "out_dir",
    "Write report.html (self-contained), report.json and PNG figures into this directory.",
)
@click.option(
    "--jobs",
    "-j",
    type=IntRange(min=1),
    help="Verify logs in this many processes (default: every core for 32 logs or 32 MB of logs"
    " and more, unless the load average already reaches the number of cores; else one).",
)
@start_options(given=False)
@log_options
@force_option
@debug_option
@click.pass_context
def verify(
    ctx: click.Context,
    /,
    logs: tuple[Path, ...],
    params_path: Path,
    method: Method | Sampled,
    integration: Integration | None,
    effects: tuple[EffectName, ...],
    samples: int,
    seed: int | None,
    confidence: float,
    alpha: float,
    strict: bool,
    same_robot: bool,
    json_path: Path | None,
    junit_path: Path | None,
    markdown_path: Path | None,
    out_dir: Path | None,
    jobs: int | None,
    start: StartSpec,
    read_options: ReadOptions,
    force: bool,
) -> None:
    """Check the uncertainty of LOG... against their reference fixes.

    Each run starts at its first reference fix (--start-heading gives a heading the
    fix does not know); at every later fix the odometric pose and covariance are
    compared with the fix (d2 of the x-y innovation against C_odo + C_fix; the
    full pose where the fix knows its heading). A run passes when its endpoint is
    inside the --confidence ellipse. A set of runs passes unless a one-sided
    binomial test finds more than 1 - p of them outside (at --alpha); ANEES is
    reported against its chi-square bounds (overconfident or conservative). A log
    that repeats the counts and fixes of another is counted once. With --same-robot
    the runs are one vehicle's: they share one parameter error, and the stacked
    chi-square test of all endpoints with the cross-run covariance is the verdict.
    LOG is a log or a directory searched for logs.

    Exit codes: 0 pass, 1 fail, 2 bad usage or a log that could not be verified
    (the verdict is then over the verified logs, or "no verdict" when there are
    none), 130 interrupted, 143 terminated. With --json - the JSON is the only
    output on standard output.
    """
    if same_robot and method in (Method.PAPER, Sampled.MONTECARLO):
        raise OdocovError(
            "--same-robot needs the sensitivities A_k of the exact or sigma method; the"
            f" {method.value} method has none (use --method exact or sigma)"
        )
    if same_robot and set(effects) != {EffectName.NORMAL}:
        raise OdocovError(
            "--same-robot stacks the runs of one vehicle, which share the parameter error"
            " of [uncertainty] (the normal effect); a thermal or load effect changes from"
            " run to run, which the stacked model does not hold (verify those runs without"
            " --same-robot)"
        )
    params = load_params(params_path)
    check_effects(params, effects, str(params_path))
    found = find_logs(logs)
    plan = plan_outputs(
        inputs=[params_path, *(f for f in found if not isinstance(f, MissingLog))],
        files=[json_path, junit_path, markdown_path],
        directories=[(out_dir, OUT_FILES)],
        force=force,
    )

    sampling = None
    if method is Sampled.MONTECARLO:
        sampling = Sampling(samples=samples, seed=secrets.randbits(32) if seed is None else seed)
    with progress_bar("verifying") as on_progress:
        result = verify_paths(
            found,
            params,
            searched=True,
            method=method,
            integration=integration,
            confidence=confidence,
            alpha=alpha,
            strict=strict,
            options=read_options,
            track_points=None if out_dir is None else TRACK_POINTS,
            jobs=jobs,
            on_progress=on_progress,
            debug=debugging(),
            effects=effects,
            sampling=sampling,
            start=start,
        )
    if same_robot:
        result = with_same_robot(result, params)
    for bad in result.failures:
        click.echo(printable(f"odocov: error: {bad.message}"), err=True)
    notes = [
        *flag_notes(),
        *method_notes(method, params),
        *effects_notes(effects),
        *([] if sampling is None else sampling_notes(sampling.samples, sampling.seed)),
        *linearisation_notes(method, [run.linearisation for run in result.runs]),
    ]
    if not plan.to_stdout:
        click.echo(verify_summary(result, notes))

    settings = {
        "integration": result.integration.value,
        "params": str(params_path),
        "odocov": __version__,
    }
    extra: dict[str, Any] = {
        "effects": [e.value for e in effects],
        "params": str(params_path),
        "notes": notes,
    }
    if sampling is not None:
        extra.update(samples=sampling.samples, seed=sampling.seed)

    @functools.cache
    def document() -> dict[str, Any]:  # built once, and only for an output that holds it
        return verify_document(result, {**extra, "odocov_version": __version__})

    if json_path is not None:
        plan.write_json(json_path, document())
    if junit_path is not None:
        from odocov.report.junit import junit_xml

        plan.write(junit_path, junit_xml(result, settings))
    if markdown_path is not None:
        from odocov.report.markdown import markdown_summary

        plan.write(markdown_path, markdown_summary(result, settings))
    if out_dir is not None:
        from odocov.report.html import report_files

        files, problems = report_files(result, settings, alpha=alpha)
        write_report_dir(ctx, plan, out_dir, files, problems, document())

    if result.failures:
        ctx.exit(2)
    ctx.exit(0 if result.verdict is Verdict.PASS else 1)
