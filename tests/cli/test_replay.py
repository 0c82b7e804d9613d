"""``odocov replay`` through click's CliRunner: exit codes, messages, JSON and track.csv."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
import traceback
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from odocov.cli.main import cli
from odocov.errors import OdocovError

RADIUS_M = 0.0898
N0 = 4000
PARAMS = f"""\
[kinematics]
counts_per_revolution = {N0}
right_wheel_radius = {RADIUS_M}
left_wheel_radius = {RADIUS_M}
wheelbase = 0.7543
[uncertainty]
right_wheel_radius = 0.0002
left_wheel_radius = 0.0002
wheelbase = 0.0005
[uncertainty.model]
form = "increment_squared"
xy = 1e-4
heading = 1e-4
"""

STEPS = 95  # not a multiple of --every 10, so the last step is an extra track row
COUNTS_PER_STEP = 40
TOTAL_COUNTS = STEPS * COUNTS_PER_STEP
DT_S = 0.1
T0_S = 100.0  # log time does not start at zero
START_POSE = (1.0, 2.0, 0.0)
DISTANCE_M = 2 * math.pi * RADIUS_M * TOTAL_COUNTS / N0  # x = 2πR·counts/n0

TRACK_HEADER = "t,x,y,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta"


def write_encoders(root: Path, offset: int = 1000) -> None:
    lines = ["t,left,right"]
    for k in range(STEPS + 1):
        counts = offset + k * COUNTS_PER_STEP
        lines.append(f"{T0_S + k * DT_S:.3f},{counts},{counts}")
    (root / "encoders.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


@pytest.fixture
def params_path(tmp_path: Path) -> Path:
    path = tmp_path / "robot.toml"
    path.write_text(PARAMS, encoding="utf-8")
    return path


@pytest.fixture
def log_dir(tmp_path: Path) -> Path:
    """A straight run with fixes at its start and its end."""
    root = tmp_path / "straight"
    root.mkdir()
    write_encoders(root)
    t_end = T0_S + STEPS * DT_S
    x0, y0, th0 = START_POSE
    (root / "fixes.csv").write_text(
        "t,x,y,theta,cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,cov_thetatheta\n"
        f"{T0_S},{x0},{y0},{th0},1e-6,0,0,1e-6,0,1e-8\n"
        f"{t_end:.3f},{x0 + DISTANCE_M},{y0},{th0},1e-6,0,0,1e-6,0,1e-8\n",
        encoding="utf-8",
    )
    return root


@pytest.fixture
def bare_log(tmp_path: Path) -> Path:
    """The same straight run without fixes.csv."""
    root = tmp_path / "bare"
    root.mkdir()
    write_encoders(root, offset=-5)
    return root


def run(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def assert_one_line_error(result: Result, *needles: str) -> str:
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    assert "Traceback" not in result.output
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("odocov: error: ")
    for needle in needles:
        assert needle in lines[0]
    return lines[0]


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --- success -------------------------------------------------------------------------------


def test_replay_json(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    out = tmp_path / "out.json"
    result = run("replay", log_dir, "--params", params_path, "--json", out)
    assert result.exit_code == 0, result.output
    assert result.stderr == ""
    doc = json.loads(out.read_text())
    assert {"method", "steps", "endpoint"} <= doc.keys()
    assert {"t", "pose", "cov"} <= doc["endpoint"].keys()
    assert doc["method"] == "sigma"
    assert doc["steps"] == STEPS
    end = doc["endpoint"]
    assert end["t"] == pytest.approx(T0_S + STEPS * DT_S, abs=1e-9)
    assert len(end["pose"]) == 3
    x, y, theta = end["pose"]
    assert x == pytest.approx(START_POSE[0] + DISTANCE_M, rel=1e-12)
    assert y == pytest.approx(START_POSE[1], abs=1e-12)
    assert theta == pytest.approx(START_POSE[2], abs=1e-12)
    cov = np.array(end["cov"])
    assert cov.shape == (3, 3)
    np.testing.assert_allclose(cov, cov.T, rtol=0, atol=1e-12 * np.abs(cov).max())
    assert np.linalg.eigvalsh(cov)[0] >= -1e-12 * np.abs(cov).max()
    # it starts from the first fix and carries its covariance: C >= C_0
    assert doc["start"]["source"] == "first reference fix"
    assert doc["start"]["t"] == pytest.approx(T0_S)
    assert doc["start"]["pose"] == list(START_POSE)
    assert cov[0, 0] > 1e-6 and cov[1, 1] >= 1e-6 - 1e-18 and cov[2, 2] > 1e-8
    # the human summary is on stdout
    assert "endpoint" in result.stdout
    assert str(log_dir) in result.stdout


def test_replay_without_outputs_prints_summary(log_dir: Path, params_path: Path) -> None:
    result = run("replay", log_dir, "--params", params_path)
    assert result.exit_code == 0, result.output
    assert f"{STEPS} steps" in result.stdout
    assert f"x = {START_POSE[0] + DISTANCE_M:.4f} m" in result.stdout


def test_replay_method_paper(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    exact, paper = tmp_path / "exact.json", tmp_path / "paper.json"
    assert run("replay", log_dir, "--params", params_path, "--json", exact).exit_code == 0
    result = run("replay", log_dir, "--params", params_path, "--method", "paper", "--json", paper)
    assert result.exit_code == 0, result.output
    doc_e, doc_p = json.loads(exact.read_text()), json.loads(paper.read_text())
    assert doc_p["method"] == "paper"
    assert doc_p["steps"] == STEPS
    np.testing.assert_allclose(doc_p["endpoint"]["pose"], doc_e["endpoint"]["pose"], rtol=1e-12)
    cov = np.array(doc_p["endpoint"]["cov"])
    np.testing.assert_allclose(cov, cov.T, rtol=0, atol=1e-12 * np.abs(cov).max())
    assert np.linalg.eigvalsh(cov)[0] >= -1e-12 * np.abs(cov).max()


@pytest.mark.parametrize(
    ("flags", "method", "integration"),
    [
        ((), "sigma", "arc"),
        (("--method", "exact"), "exact", "arc"),
        (("--method", "paper"), "paper", "euler"),
        (("--method", "sigma"), "sigma", "arc"),
        (("--integration", "midpoint"), "sigma", "midpoint"),
        (("--method", "paper", "--integration", "arc"), "paper", "arc"),
        (("--method", "sigma", "--integration", "euler"), "sigma", "euler"),
    ],
)
def test_replay_names_method_and_integration(
    tmp_path: Path, log_dir: Path, params_path: Path, flags: tuple[str, ...], method: str,
    integration: str,
) -> None:  # fmt: skip
    out = tmp_path / "out.json"
    result = run("replay", log_dir, "--params", params_path, *flags, "--json", out)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert (doc["method"], doc["integration"]) == (method, integration)
    assert f"method   {method}, {integration} integration, {STEPS} steps" in result.stdout
    assert set(doc["linearisation"]) >= {"first_order_coverage", "mean_shift", "disagree"}
    # A straight run: every scheme and method puts the endpoint at the same place.
    x, y, _ = doc["endpoint"]["pose"]
    assert (x, y) == pytest.approx((START_POSE[0] + DISTANCE_M, START_POSE[1]), rel=1e-12)
    assert ("mean_shift" in doc["endpoint"]) == (method == "sigma")


def test_unknown_integration_is_usage_error(log_dir: Path, params_path: Path) -> None:
    result = run("replay", log_dir, "--params", params_path, "--integration", "rk4")
    assert result.exit_code == 2
    assert "rk4" in result.stderr


def test_unknown_method_is_usage_error(log_dir: Path, params_path: Path) -> None:
    result = run("replay", log_dir, "--params", params_path, "--method", "magic")
    assert result.exit_code == 2
    assert "magic" in result.stderr


def test_replay_out_dir(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    out = tmp_path / "results" / "run1"
    result = run("replay", log_dir, "--params", params_path, "--out", out)
    assert result.exit_code == 0, result.output
    lines = (out / "track.csv").read_text().splitlines()
    assert lines[0] == TRACK_HEADER
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert rows.shape == (STEPS + 1, 10)  # --every 1: every pose X_0..X_N
    np.testing.assert_allclose(rows[:, 0], T0_S + DT_S * np.arange(STEPS + 1), atol=1e-9)
    np.testing.assert_allclose(rows[0, 1:4], START_POSE, atol=1e-12)
    np.testing.assert_allclose(rows[-1, 1], START_POSE[0] + DISTANCE_M, rtol=1e-10)
    np.testing.assert_allclose(
        rows[:, 1], START_POSE[0] + DISTANCE_M * np.arange(STEPS + 1) / STEPS, rtol=1e-10
    )
    np.testing.assert_allclose(rows[0, 4:], [1e-6, 0, 0, 1e-6, 0, 1e-8], rtol=1e-10)
    assert np.all(np.diff(rows[:, 4]) > 0)  # cov_xx grows along a straight run
    report = json.loads((out / "report.json").read_text())
    assert report["steps"] == STEPS
    assert report["endpoint"]["pose"][0] == pytest.approx(rows[-1, 1], rel=1e-10)
    assert report["endpoint"]["cov"][0][0] == pytest.approx(rows[-1, 4], rel=1e-10)


def test_replay_out_draws_the_path_with_ellipses(
    tmp_path: Path, log_dir: Path, params_path: Path
) -> None:
    from matplotlib.image import imread

    out = tmp_path / "out"
    result = run("replay", log_dir, "--params", params_path, "--out", out, "--every", 5)
    assert result.exit_code == 0, result.output
    png = out / "track.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 10_000
    image = imread(png)
    assert image.shape[0] > 300 and image.shape[1] > 300
    assert float(image[..., :3].std()) > 0.02  # lines and text, not a blank canvas


def test_replay_out_every_keeps_last_step(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    out = tmp_path / "out"
    result = run("replay", log_dir, "--params", params_path, "--out", out, "--every", 10)
    assert result.exit_code == 0, result.output
    lines = (out / "track.csv").read_text().splitlines()
    assert lines[0] == TRACK_HEADER
    t = np.array([float(line.split(",")[0]) for line in lines[1:]])
    steps = [*range(0, STEPS + 1, 10), STEPS]  # 0, 10, ..., 90 and the last, 95
    np.testing.assert_allclose(t, T0_S + DT_S * np.array(steps), atol=1e-9)
    x_last = float(lines[-1].split(",")[1])
    assert x_last == pytest.approx(START_POSE[0] + DISTANCE_M, rel=1e-10)


@pytest.mark.parametrize("every", ["0", "-1", "ten"])
def test_bad_every_is_usage_error(log_dir: Path, params_path: Path, every: str) -> None:
    result = run("replay", log_dir, "--params", params_path, "--every", every)
    assert result.exit_code == 2
    assert "--every" in result.stderr
    assert "Traceback" not in result.stderr


def test_start_used_without_fixes(tmp_path: Path, bare_log: Path, params_path: Path) -> None:
    out = tmp_path / "out.json"
    result = run("replay", bare_log, "--params", params_path, "--start", "1,2,0.5", "--json", out)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["start"]["source"] == "given start pose"
    assert doc["start"]["t"] == pytest.approx(T0_S)
    x, y, theta = doc["endpoint"]["pose"]
    assert x == pytest.approx(1.0 + DISTANCE_M * math.cos(0.5), rel=1e-12)
    assert y == pytest.approx(2.0 + DISTANCE_M * math.sin(0.5), rel=1e-12)
    assert theta == pytest.approx(0.5, abs=1e-12)
    # a given start is exact: the covariance comes from the run alone
    np.testing.assert_array_equal(doc["start"]["cov"], np.zeros((3, 3)))


def test_start_beside_fixes_says_which(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    # Not silently ignored: --start beside fixes is an error until --start-from says which.
    assert_one_line_error(
        run("replay", log_dir, "--params", params_path, "--start", "5,5,1"), "--start-from"
    )
    out = tmp_path / "out.json"
    result = run("replay", log_dir, "--params", params_path, "--start", "5,5,0", "--start-from",
                 "given", "--json", out)  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["start"]["source"] == "given start pose"
    assert doc["endpoint"]["pose"][:2] == pytest.approx([5.0 + DISTANCE_M, 5.0], rel=1e-12)
    result = run("replay", log_dir, "--params", params_path, "--start", "5,5,0", "--start-from",
                 "fix", "--json", out, "--force")  # fmt: skip
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["start"]["source"] == "first reference fix"
    assert doc["endpoint"]["pose"][0] == pytest.approx(START_POSE[0] + DISTANCE_M, rel=1e-12)


def test_zero_start_without_fixes_or_start(
    tmp_path: Path, bare_log: Path, params_path: Path
) -> None:
    out = tmp_path / "out.json"
    assert run("replay", bare_log, "--params", params_path, "--json", out).exit_code == 0
    doc = json.loads(out.read_text())
    assert doc["start"]["source"].startswith("zero")
    np.testing.assert_allclose(doc["endpoint"]["pose"], [DISTANCE_M, 0.0, 0.0], atol=1e-12)
    cov = np.array(doc["endpoint"]["cov"])
    assert cov[0, 0] > 0


def test_counter_bits_flag(tmp_path: Path, params_path: Path) -> None:
    root = tmp_path / "wrapped"
    root.mkdir()
    counts = 65_000 + COUNTS_PER_STEP * np.arange(STEPS + 1)
    register = counts % 2**16
    rows = [f"{T0_S + k * DT_S:.3f},{r},{r}" for k, r in enumerate(register)]
    (root / "encoders.csv").write_text("t,left,right\n" + "\n".join(rows) + "\n")
    out = tmp_path / "out.json"
    result = run("replay", root, "--params", params_path, "--counter-bits", 16, "--json", out)
    assert result.exit_code == 0, result.output
    x = json.loads(out.read_text())["endpoint"]["pose"][0]
    assert x == pytest.approx(DISTANCE_M, rel=1e-12)


# --- errors: exit 2, one line naming the file ----------------------------------------------------


def test_missing_log(tmp_path: Path, params_path: Path) -> None:
    missing = tmp_path / "no_such_log"
    assert_one_line_error(run("replay", missing, "--params", params_path), str(missing))


def test_missing_params(tmp_path: Path, log_dir: Path) -> None:
    missing = tmp_path / "nope.toml"
    assert_one_line_error(run("replay", log_dir, "--params", missing), str(missing))


def test_bad_params(tmp_path: Path, log_dir: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(PARAMS.replace("wheelbase = 0.7543", "wheelbase = -0.7543"))
    assert_one_line_error(run("replay", log_dir, "--params", bad), str(bad), "kinematics.wheelbase")


def test_broken_params_toml(tmp_path: Path, log_dir: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[kinematics\n")
    assert_one_line_error(run("replay", log_dir, "--params", bad), str(bad), "TOML")


def test_malformed_csv_line(tmp_path: Path, params_path: Path) -> None:
    root = tmp_path / "broken"
    root.mkdir()
    (root / "encoders.csv").write_text("t,left,right\n0.0,0,0\n0.1,12,oops\n0.2,24,24\n")
    assert_one_line_error(
        run("replay", root, "--params", params_path),
        str(root / "encoders.csv"),
        "line 3",
        "'right'",
    )


def test_malformed_fix_line(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    fixes = log_dir / "fixes.csv"
    fixes.write_text(fixes.read_text().replace("1e-8\n", "1e-8x\n", 1))
    assert_one_line_error(
        run("replay", log_dir, "--params", params_path), str(fixes), "line 2", "cov_thetatheta"
    )


def test_first_fix_outside_encoder_log(tmp_path: Path, bare_log: Path, params_path: Path) -> None:
    (bare_log / "fixes.csv").write_text("t,x,y,theta\n50.0,0,0,0\n")
    assert_one_line_error(run("replay", bare_log, "--params", params_path), str(bare_log))


def test_empty_log_directory(tmp_path: Path, params_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert_one_line_error(run("replay", empty, "--params", params_path), str(empty))


def test_too_many_fields_is_one_line(tmp_path: Path, params_path: Path) -> None:
    root = tmp_path / "broken"
    root.mkdir()
    (root / "encoders.csv").write_text("t,left,right\n0.0,0,0\n0.1,12,12,7\n")
    assert_one_line_error(run("replay", root, "--params", params_path), str(root))


@pytest.mark.parametrize("start", ["1,2", "1,2,3,4", "a,b,c", "1,2,nan", "1;2;3", ""])
def test_bad_start_is_exit_2_without_traceback(
    bare_log: Path, params_path: Path, start: str
) -> None:
    result = run("replay", bare_log, "--params", params_path, "--start", start)
    assert result.exit_code == 2
    assert "--start" in result.stderr
    assert "Traceback" not in result.stderr


def test_bad_start_is_one_line_error(bare_log: Path, params_path: Path) -> None:
    assert_one_line_error(
        run("replay", bare_log, "--params", params_path, "--start", "1,2"), "--start"
    )


def test_params_required(log_dir: Path) -> None:
    result = run("replay", log_dir)
    assert result.exit_code == 2
    assert "--params" in result.stderr


@pytest.mark.parametrize("where", ["group", "command"])
def test_debug_lets_the_exception_through(tmp_path: Path, params_path: Path, where: str) -> None:
    missing = tmp_path / "no_such_log"
    args = ["replay", missing, "--params", params_path]
    args = ["--debug", *args] if where == "group" else [*args, "--debug"]
    result = run(*args)
    assert result.exit_code != 0
    assert isinstance(result.exception, OdocovError)
    assert str(missing) in str(result.exception)
    assert "odocov: error:" not in result.stderr


def test_debug_traceback_names_the_error(tmp_path: Path, params_path: Path) -> None:
    missing = tmp_path / "no_such_log"
    result = run("replay", missing, "--params", params_path, "--debug")
    assert result.exc_info is not None
    text = "".join(traceback.format_exception(*result.exc_info))
    assert text.startswith("Traceback")
    assert "LogFormatError" in text
    assert "detect_kind" in text  # the frames of the library, not just the CLI


# --- outputs are not overwritten, inputs never modified ----------------------------------------


def test_existing_json_not_overwritten(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    out = tmp_path / "out.json"
    out.write_text("keep me\n")
    result = run("replay", log_dir, "--params", params_path, "--json", out)
    assert_one_line_error(result, str(out), "--force")
    assert out.read_text() == "keep me\n"
    assert result.stdout == ""  # refused before doing any work

    result = run("replay", log_dir, "--params", params_path, "--json", out, "--force")
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["steps"] == STEPS


def test_existing_out_files_not_overwritten(
    tmp_path: Path, log_dir: Path, params_path: Path
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.json").write_text("old report\n")
    result = run("replay", log_dir, "--params", params_path, "--out", out)
    assert_one_line_error(result, str(out / "report.json"))
    assert (out / "report.json").read_text() == "old report\n"
    assert not (out / "track.csv").exists()
    assert not (out / "track.png").exists()
    result = run("replay", log_dir, "--params", params_path, "--out", out, "--force")
    assert result.exit_code == 0, result.output
    assert json.loads((out / "report.json").read_text())["steps"] == STEPS
    assert (out / "track.csv").read_text().startswith(TRACK_HEADER + "\n")


def test_inputs_never_modified(tmp_path: Path, log_dir: Path, params_path: Path) -> None:
    inputs = [log_dir / "encoders.csv", log_dir / "fixes.csv", params_path]
    before = {p: sha256(p) for p in inputs}
    listing = sorted(p.name for p in log_dir.iterdir())
    for extra in (
        ["--json", tmp_path / "a.json"],
        ["--method", "paper", "--out", tmp_path / "out", "--every", 7],
        ["--json", tmp_path / "a.json", "--force", "--counter-bits", 32],
    ):
        assert run("replay", log_dir, "--params", params_path, *extra).exit_code == 0
    # and a failing run leaves them alone too
    assert run("replay", log_dir, "--params", params_path, "--json", tmp_path / "a.json").exit_code
    assert {p: sha256(p) for p in inputs} == before
    assert sorted(p.name for p in log_dir.iterdir()) == listing


def test_python_m_odocov_help() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "odocov", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert "replay" in result.stdout
    assert "Usage:" in result.stdout


def test_replay_help() -> None:
    result = run("replay", "--help")
    assert result.exit_code == 0
    for flag in ("--params", "--method", "--json", "--out", "--every", "--start", "--force"):
        assert flag in result.stdout


# --- the drawn track and the table's rows --------------------------------------------------


@pytest.mark.parametrize(
    ("every", "steps"), [(1, 10), (10, 95), (10, 10**6), (7, 10**6), (64, 10**7), (1, 10**7)]
)
def test_the_drawn_track_divides_the_table_step(every: int, steps: int) -> None:
    from odocov.cli.replay import DRAWN_POSES, drawing_every

    d = drawing_every(every, steps)
    assert every % d == 0  # the table's rows are rows of the drawn track
    assert d <= max(1, math.ceil(steps / DRAWN_POSES))  # not coarser than needed to draw
    if every <= math.ceil(steps / DRAWN_POSES):
        assert d == every  # no finer than the table when the table is fine enough


@pytest.mark.parametrize("every", [1, 3, 10, 95, 200])
def test_the_table_rows_are_every_nth_step_and_the_last(every: int) -> None:
    from odocov.cli.replay import drawing_every, table_rows

    for steps in (95, 12_345, 100_000):
        d = drawing_every(every, steps)
        track_steps = np.unique(np.append(np.arange(0, steps + 1, d), steps))  # replay's rule
        rows = table_rows(len(track_steps), d, every)
        expected = np.unique(np.append(np.arange(0, steps + 1, every), steps))
        np.testing.assert_array_equal(track_steps[rows], expected)
