"""``odocov calibrate``: model uncertainty and kinematic parameters from runs with reference fixes.

Arguments are logs or directories searched for logs, as for ``verify``; every log is
read in this process, and one that cannot be read stops the command (exit code 2)
before anything is written: a calibration that silently left a run out would be
another calibration. The outputs are planned before any work: ``--out`` (the params
file, never overwritten without ``--force``), ``--json`` and ``--report DIR``.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from odocov import __version__
from odocov.calibrate import Fit
from odocov.calibrate import calibrate as run_calibration
from odocov.cli.options import (
    alpha_option,
    confidence_option,
    debug_option,
    dir_option,
    enum_choice,
    enum_option,
    force_option,
    integration_option,
    json_option,
    log_options,
    method_option,
    params_option,
    start_options,
    write_report_dir,
)
from odocov.errors import OdocovError
from odocov.guard import check_log_values, collected_warnings
from odocov.io import MissingLog, ReadOptions, find_logs, read_log
from odocov.log import Log
from odocov.params import ModelForm, load_params, params_to_toml
from odocov.propagation import Integration, Method
from odocov.replay import StartSpec
from odocov.report.calibration import calibration_document, calibration_summary
from odocov.report.files import plan_outputs

#: Points of each model variance's profile likelihood drawn in --report.
PROFILE_POINTS = 41

#: Files written into --report.
REPORT_FILES = (
    "report.html",
    "report.json",
    "d2.png",
    "endpoints_before.png",
    "endpoints_after.png",
    "profile.png",
    "umbmark.png",
)


def _read(path: Path, options: ReadOptions) -> Log:
    """One log, its values checked; warnings while reading become notes of the log."""
    with collected_warnings() as notes, np.errstate(all="ignore"):
        log = read_log(path, options)
        check_log_values(log)
    return Log(log.source, log.wheels, log.fixes, (*log.notes, *notes)) if notes else log


@click.command()
@click.argument("logs", nargs=-1, required=True, metavar="LOG...", type=click.Path(path_type=Path))
@params_option
@click.option(
    "--out",
    "out_path",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the calibrated params file (TOML) here.",
)
@enum_option(
    "--fit",
    "fit",
    Fit.ALL,
    "What to estimate: the model variances, the kinematic parameters RR, RL, b (with"
    " their covariance), or all of them.",
)
@click.option(
    "--form",
    type=enum_choice(ModelForm),
    default=None,
    callback=lambda _ctx, _param, value: None if value is None else ModelForm(value),
    help="Model form whose variances to fit.  [default: the form of --params]",
)
@method_option
@integration_option
@confidence_option
@alpha_option
@json_option
@dir_option(
    "--report",
    "report_dir",
    "Write report.html (self-contained), report.json and PNG figures into this directory.",
)
@start_options(given=False)
@log_options
@force_option
@debug_option
@click.pass_context
def calibrate(
    ctx: click.Context,
    /,
    logs: tuple[Path, ...],
    params_path: Path,
    out_path: Path,
    fit: Fit,
    form: ModelForm | None,
    method: Method,
    integration: Integration | None,
    confidence: float,
    alpha: float,
    json_path: Path | None,
    report_dir: Path | None,
    start: StartSpec,
    read_options: ReadOptions,
    force: bool,
) -> None:
    """Fit the model uncertainty and the wheel radii and wheelbase to runs with reference fixes.

    The runs are taken as one vehicle's. Every compared fix of every run enters one
    stacked model of the innovations: the model variances of the params' form
    maximise its likelihood (with profile-likelihood intervals), RR, RL and b are
    fitted by least squares with the input params as the prior (directions the runs
    cannot determine keep the prior), and squares driven both ways get the UMBmark
    corrections beside them. Writes OUT, a params file that replay and verify read:
    the input with what was fitted replaced. Prints the runs' compatibility with the
    input and with the calibrated params.

    Exit codes: 0 success, 2 bad usage or input (a log that cannot be read or
    calibrated on, an output that exists without --force), 130 interrupted, 143
    terminated.
    """
    params = load_params(params_path)
    found = find_logs(logs)
    missing = [f for f in found if isinstance(f, MissingLog)]
    if missing:
        raise OdocovError(missing[0].message)
    paths = [f for f in found if not isinstance(f, MissingLog)]
    plan = plan_outputs(
        inputs=[params_path, *paths],
        files=[out_path, json_path],
        directories=[(report_dir, REPORT_FILES)],
        force=force,
    )
    runs = [_read(path, read_options) for path in paths]
    with np.errstate(all="ignore"):
        result = run_calibration(
            runs,
            params,
            fit=fit,
            form=form,
            method=method,
            integration=integration,
            confidence=confidence,
            alpha=alpha,
            profile_points=0 if report_dir is None else PROFILE_POINTS,
            start=start,
        )
    header = (
        f"Calibrated by odocov {__version__} (calibrate --fit {fit.value}) from {len(runs)}"
        f" run(s), with {params_path} as the prior."
    )
    plan.write(out_path, params_to_toml(result.params, header=header))
    if not plan.to_stdout:
        click.echo(calibration_summary(result, str(out_path)))
    doc = calibration_document(result, {"params": str(params_path), "out": str(out_path)})
    if json_path is not None:
        plan.write_json(json_path, doc)
    if report_dir is not None:
        from odocov.report.calibration import report_files

        settings = {"params": str(params_path), "out": str(out_path), "odocov": __version__}
        files, problems = report_files(result, settings, alpha=alpha)
        write_report_dir(ctx, plan, report_dir, files, problems, doc)
