"""CSV tables odocov writes beside logs, and a simulated run written as a log.

- ``track.csv`` (``odocov replay --out``): ``t,x,y,theta`` and the six covariance
  terms ``cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta`` along a track;
- ``truth.csv`` (``odocov simulate``): ``t,x,y,theta``, the true poses of a run.

Times in seconds, lengths in metres, angles in radians, numbers with 12 significant
digits. The log files themselves are written by their format's module
(:func:`odocov.io.csvdir.write_csv_log`, :func:`odocov.io.bag.writer.write_bag`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd

from odocov.errors import OdocovError
from odocov.io.csvdir import write_csv_log
from odocov.log import EncoderSamples, Log, WheelStream, WheelUnit

__all__ = [
    "ENCODER_SHAPES",
    "LOG_FORMATS",
    "LOG_NAMES",
    "TRACK_COLUMNS",
    "track_csv",
    "truth_csv",
    "write_run",
]

TRACK_COLUMNS = (
    "t", "x", "y", "theta",
    "cov_xx", "cov_xy", "cov_xtheta", "cov_yy", "cov_ytheta", "cov_thetatheta",
)  # fmt: skip

#: Formats a run is written in, and the log's name inside the run's directory.
LOG_NAMES = {"csv": "", "mcap": "run.mcap", "ros2-sqlite3": "bag", "ros1": "run.bag"}
LOG_FORMATS = tuple(LOG_NAMES)
#: How a bag publishes the encoder counts (see :func:`odocov.io.bag.writer.write_bag`).
ENCODER_SHAPES = ("jointstate", "ticks")

#: The (i, j) covariance entry of each cov_* column.
_COV_ENTRIES = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _csv(columns: Mapping[str, npt.ArrayLike]) -> str:
    return str(pd.DataFrame(dict(columns)).to_csv(index=False, float_format="%.12g"))


def track_csv(t_s: npt.ArrayLike, pose: npt.ArrayLike, cov: npt.ArrayLike) -> str:
    """The text of ``track.csv``.

    Args:
        t_s: (T,) times [s].
        pose: (T, 3) poses [x, y, theta] (m, m, rad).
        cov: (T, 3, 3) their covariances.
    """
    p = np.asarray(pose, dtype=np.float64)
    c = np.asarray(cov, dtype=np.float64)
    columns = [np.asarray(t_s, dtype=np.float64), p[:, 0], p[:, 1], p[:, 2]]
    columns += [c[:, i, j] for i, j in _COV_ENTRIES]
    return _csv(dict(zip(TRACK_COLUMNS, columns, strict=True)))


def truth_csv(t_s: npt.ArrayLike, pose: npt.ArrayLike) -> str:
    """The text of ``truth.csv``: (N,) times [s] and (N, 3) true poses."""
    p = np.asarray(pose, dtype=np.float64)
    return _csv({"t": t_s, "x": p[:, 0], "y": p[:, 1], "theta": p[:, 2]})


def write_run(
    directory: Path,
    log: Log,
    truth_t_s: npt.ArrayLike,
    truth_pose: npt.ArrayLike,
    fmt: str = "csv",
    *,
    counts_per_revolution: float | None = None,
    encoder_shape: str = "jointstate",
) -> Path:
    """Write a simulated run into ``directory``: the log in ``fmt`` and ``truth.csv``.

    Args:
        directory: where the run goes (created; the files must not exist).
        log: the run's encoder counts and fixes.
        truth_t_s: (N,) times of the true poses [s].
        truth_pose: (N, 3) true poses.
        fmt: one of :data:`LOG_FORMATS`.
        counts_per_revolution: n0, needed for JointState encoders in a bag.
        encoder_shape: ``"jointstate"`` or ``"ticks"`` (bags only).

    Returns:
        The path of the log (the directory itself for CSV).

    Raises:
        OdocovError: a bag cannot be written (see :func:`odocov.io.bag.writer.write_bag`).
        FileExistsError: ``truth.csv`` or a log file exists already.
    """
    truth = directory / "truth.csv"
    if truth.exists():  # refuse before writing the log
        raise FileExistsError(f"{truth}: exists already")
    directory.mkdir(parents=True, exist_ok=True)
    if fmt == "csv":
        enc = log.wheels
        if isinstance(enc, WheelStream):  # a long log read block by block
            enc = enc.materialize()
        if not isinstance(enc, EncoderSamples) or enc.unit is not WheelUnit.COUNTS:
            raise OdocovError(f"{directory}: a CSV log holds encoder counts; this log has none")
        write_csv_log(directory, enc.t_s, enc.left, enc.right, log.fixes)
        log_path = directory
    else:
        from odocov.io.bag.writer import write_bag  # rosbags only when a bag is written

        log_path = directory / LOG_NAMES[fmt]
        write_bag(
            log,
            log_path,
            fmt,
            encoder_shape=encoder_shape,
            counts_per_revolution=counts_per_revolution,
        )
    with truth.open("x", encoding="utf-8", newline="") as stream:
        stream.write(truth_csv(truth_t_s, truth_pose))
    return log_path
