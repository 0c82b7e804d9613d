"""``odocov replay``: propagate a recorded log and report the endpoint uncertainty."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np
import numpy.typing as npt

from odocov.cli.options import (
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
from odocov.guard import check_log_values, check_replay_finite, collected_warnings
from odocov.io import ReadOptions, read_log
from odocov.params import EffectName, load_params, with_effects
from odocov.propagation import Integration, Method
from odocov.replay import StartSpec
from odocov.replay import replay as run_replay
from odocov.report.document import replay_document
from odocov.report.files import plan_outputs
from odocov.report.text import effects_notes, linearisation_notes, method_notes, replay_summary

#: Files written into --out.
OUT_FILES = ("track.csv", "track.png", "report.json")

#: About how many poses the drawn path of track.png has at most (a finer path adds
#: nothing visible).
DRAWN_POSES = 4000


def drawing_every(every: int, steps: int) -> int:
    """The step of the track to replay: fine enough to draw, and a divisor of ``every``.

    track.png draws the path through every kept pose, so it must not be thinned as
    far as ``--every`` thins track.csv; the table's rows are then a subset of the
    drawn track's (see :func:`table_rows`).

    Args:
        every: the step of track.csv's rows (``--every``).
        steps: about how many steps the run has (its wheel samples).
    """
    wanted = max(1, -(-steps // DRAWN_POSES))
    return max(d for d in range(1, min(every, wanted) + 1) if every % d == 0)


def table_rows(poses: int, draw_every: int, every: int) -> npt.NDArray[np.intp]:
    """Which rows of a track kept every ``draw_every`` steps are track.csv's rows.

    Row i of the track is step i * draw_every, except the last, which is the last
    step and is always kept.
    """
    index = np.arange(poses)
    keep = (index * draw_every) % every == 0
    keep[-1] = True
    return np.flatnonzero(keep)


@click.command()
@click.argument("log", type=click.Path(path_type=Path))
@params_option
@method_option
@integration_option
@effects_option
@json_option
@dir_option(
    "--out",
    "out_dir",
    "Write track.csv, track.png (path with 95 % ellipses) and report.json here.",
)
@click.option(
    "--every",
    type=IntRange(min=1),
    default=1,
    show_default=True,
    help="Keep every N-th step in track.csv (the last step is always kept).",
)
@start_options(given=True)
@no_reference_option
@log_options
@force_option
@debug_option
def replay(
    log: Path,
    params_path: Path,
    method: Method,
    integration: Integration | None,
    effects: tuple[EffectName, ...],
    json_path: Path | None,
    out_dir: Path | None,
    every: int,
    start: StartSpec,
    no_reference: bool,
    read_options: ReadOptions,
    force: bool,
) -> None:
    """Propagate LOG and report the endpoint pose and its uncertainty.

    LOG is a .mcap file, a ROS 1 .bag, a ROS 2 bag directory, or a directory with
    encoders.csv and fixes.csv. The run starts at the first reference fix (its pose
    and covariance; --start-heading gives a heading the fix does not know), else at
    --start, else at zero; a log with fixes and --start needs --start-from. With
    --json - the JSON is the only output on standard output.
    """
    if no_reference:
        read_options = without_reference(read_options, start)
    params = with_effects(load_params(params_path), effects, str(params_path))
    plan = plan_outputs(
        inputs=[log, params_path],
        files=[json_path],
        directories=[(out_dir, OUT_FILES)],
        force=force,
    )
    with collected_warnings() as warned, np.errstate(all="ignore"):
        data = read_log(log, read_options)
        check_log_values(data)
        draw_every = drawing_every(every, len(data.wheels))
        result = run_replay(
            data,
            params,
            method,
            integration=integration,
            start=start,
            track_every=None if out_dir is None else draw_every,
        )
        check_replay_finite(result, data, params)
    notes = [
        *flag_notes(),
        *data.notes,
        *result.start.notes,
        *warned,
        *method_notes(method, params),
        *effects_notes(effects),
        *linearisation_notes(method, [result.linearisation()]),
    ]
    doc = replay_document(result, params_path, notes, effects=effects)
    if not plan.to_stdout:
        click.echo(replay_summary(doc))
    if json_path is not None:
        plan.write_json(json_path, doc)
    if out_dir is not None and result.track is not None:
        from odocov.io.tables import track_csv  # pandas only when a table is written
        from odocov.report.plots import replay_png  # matplotlib only when a figure is wanted

        track = result.track
        rows = table_rows(len(result.track_t_s), draw_every, every)
        table = track_csv(result.track_t_s[rows], track.pose[rows], track.cov[rows])
        plan.write(out_dir / "track.csv", table)
        png, problem = None, ""
        try:
            png = replay_png(result, fixes_xy=data.fixes.pose[:, :2] if data.fixes else None)
        except Exception as err:  # a figure must not cost the other outputs
            if debugging():
                raise
            problem = f"{type(err).__name__}: {' '.join(str(err).split())}"
        if png is not None:
            plan.write(out_dir / "track.png", png)
        plan.write_json(out_dir / "report.json", doc)
        if problem:
            raise OdocovError(
                f"{out_dir / 'track.png'}: the figure could not be drawn ({problem}); rerun with"
                " --debug for the traceback and please report it"
            )
