"""odocov.io.tables: track.csv and truth.csv by hand, and simulated runs read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from odocov.io import read_log
from odocov.io.tables import LOG_FORMATS, TRACK_COLUMNS, track_csv, truth_csv, write_run
from odocov.simulate import SimulatedRun, parse_path, simulate_run
from odocov.wheels import encoder_counts
from tests.io.bags import held
from tests.vehicles import SEED_VEHICLE

N0 = SEED_VEHICLE.counts_per_revolution


def test_track_csv_by_hand() -> None:
    cov = np.array([[[1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [3.0, 5.0, 6.0]]]) * 1e-6
    text = track_csv([100.5], [[1.0, -2.0, 0.25]], cov)
    assert text.splitlines() == [
        ",".join(TRACK_COLUMNS),
        "100.5,1,-2,0.25,1e-06,2e-06,3e-06,4e-06,5e-06,6e-06",
    ]


def test_track_csv_keeps_twelve_digits() -> None:
    value = 1.0 / 3.0
    text = track_csv([value, 2 * value], np.full((2, 3), value), np.zeros((2, 3, 3)))
    rows = [line.split(",") for line in text.splitlines()[1:]]
    assert rows[0][:2] == ["0.333333333333", "0.333333333333"]
    assert rows[1][0] == "0.666666666667"
    assert all(cell == "0" for cell in rows[1][4:])


def test_truth_csv_by_hand() -> None:
    assert truth_csv([0.0, 0.02], [[0.0, 0.0, 0.0], [0.01, 0.0, -0.5]]).splitlines() == [
        "t,x,y,theta",
        "0,0,0,0",
        "0.02,0.01,0,-0.5",
    ]


@pytest.fixture(scope="module")
def simulated() -> SimulatedRun:
    return simulate_run(parse_path("fb:1"), SEED_VEHICLE, np.random.default_rng(5), rate_hz=10)


@pytest.mark.parametrize(
    ("fmt", "name"),
    [("csv", ""), ("mcap", "run.mcap"), ("ros2-sqlite3", "bag"), ("ros1", "run.bag")],
)
def test_write_run_reads_back(tmp_path: Path, simulated: SimulatedRun, fmt: str, name: str) -> None:
    assert fmt in LOG_FORMATS
    run = simulated
    path = write_run(
        tmp_path / "run", run.log, run.truth_t_s, run.truth_pose, fmt, counts_per_revolution=N0
    )
    assert path == tmp_path / "run" / name
    back = read_log(path)
    counts = encoder_counts(held(back), SEED_VEHICLE)
    np.testing.assert_allclose(counts.left, run.encoders.left, atol=1e-6)
    np.testing.assert_allclose(back.fixes.pose, run.log.fixes.pose, rtol=1e-9)
    lines = (tmp_path / "run" / "truth.csv").read_text(encoding="utf-8").splitlines()
    assert lines[0] == "t,x,y,theta" and len(lines) == len(run.truth_t_s) + 1
    final = np.array([float(v) for v in lines[-1].split(",")])
    np.testing.assert_allclose(final[1:], run.truth_pose[-1], rtol=1e-11, atol=1e-12)


def test_write_run_refuses_before_writing(tmp_path: Path, simulated: SimulatedRun) -> None:
    (tmp_path / "truth.csv").write_text("keep me", encoding="utf-8")
    with pytest.raises(FileExistsError, match=r"truth\.csv: exists already"):
        write_run(tmp_path, simulated.log, simulated.truth_t_s, simulated.truth_pose)
    assert (tmp_path / "truth.csv").read_text(encoding="utf-8") == "keep me"
    assert not (tmp_path / "encoders.csv").exists()
