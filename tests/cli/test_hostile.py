"""Hostile input through the command line, one test per case of the robustness issue.

Each asserts the exit code, that what goes wrong is one line on stderr (no traceback),
and that the inputs are byte for byte what they were.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from odocov.cli import main as cli_main
from odocov.cli.main import cli
from odocov.io import read_log
from odocov.io.bag.writer import write_bag
from tests.vehicles import ROBOT_TOML

RUNS = 5

# Python 3.12+ warns that fork() in a process with threads (numpy's) may deadlock; the pool
# forks on purpose (see odocov.runner), as in tests/test_runner.py.
pytestmark = pytest.mark.filterwarnings("ignore:.*fork.*:DeprecationWarning")


def run(*args: str | Path | int) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def error_lines(result: Result) -> list[str]:
    """stderr, which must be lines ``odocov: ...`` and nothing like a traceback."""
    lines = result.stderr.splitlines()
    assert all(line.startswith("odocov: ") for line in lines), result.stderr
    assert "Traceback" not in result.output
    return lines


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """RUNS simulated CSV logs in sim/logs, and sim/robot.toml."""
    root = tmp_path_factory.mktemp("hostile")
    shutil.copy(ROBOT_TOML, root / "robot.toml")
    result = run(
        "simulate", root / "logs", "--params", root / "robot.toml", "--path", "fb:1",
        "--runs", RUNS, "--seed", 11, "--rate", 10,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return root


@pytest.fixture
def work(sim: Path, tmp_path: Path) -> Path:
    """A fresh copy of the simulated set (tests may add bad logs to it)."""
    shutil.copytree(sim, tmp_path / "in")
    return tmp_path / "in"


@contextlib.contextmanager
def unchanged(*roots: Path) -> Iterator[None]:
    """Assert that no file below ``roots`` changes, appears or goes."""

    def snapshot() -> dict[Path, bytes]:
        return {p: p.read_bytes() for r in roots for p in [r, *r.rglob("*")] if p.is_file()}

    before = snapshot()
    yield
    assert snapshot() == before


# --- one NaN or overflow costs only its log -------------------------------------------------


def nan_fix_bag(work: Path) -> Path:
    """An MCAP of run_001 whose last fix has x = NaN (a motion-capture system lost track)."""
    log = read_log(work / "logs" / "run_001")
    pose = np.array(log.fixes.pose)
    pose[-1, 0] = math.nan
    bag = work / "nan_fix.mcap"
    fixes = dataclasses.replace(log.fixes, pose=pose)
    write_bag(dataclasses.replace(log, fixes=fixes), bag, "mcap", "jointstate", 4000)
    return bag


def huge_cell_log(work: Path) -> Path:
    """run_002 with one encoder cell of 1e100."""
    bad = work / "huge"
    shutil.copytree(work / "logs" / "run_002", bad)
    lines = (bad / "encoders.csv").read_text(encoding="utf-8").splitlines()
    t, _, right = lines[4].split(",")
    lines[4] = f"{t},1e100,{right}"
    (bad / "encoders.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return bad


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (nan_fix_bag, ": reference fix 2 of 2 (t = 6.800 s): x is nan"),
        (huge_cell_log, "/encoders.csv: line 5, column 'left': '1e100' is not exact"),
    ],
)
@pytest.mark.parametrize("jobs", [1, 2])
def test_a_nan_or_an_overflow_costs_only_its_log(
    work: Path, tmp_path: Path, make: object, message: str, jobs: int
) -> None:
    bad = make(work)  # type: ignore[operator]
    out = tmp_path / "out"
    with unchanged(work):
        result = run(
            "verify", work / "logs", bad, "--params", work / "robot.toml", "--jobs", jobs,
            "--json", out / "v.json", "--junit", out / "j.xml", "--markdown", out / "m.md",
            "--out", out / "report",
        )  # fmt: skip
    assert result.exit_code == 2
    (line,) = error_lines(result)
    assert line.startswith(f"odocov: error: {bad}{message}")
    assert f"  ERROR    {bad} (see stderr)" in result.stdout
    doc = json.loads((out / "v.json").read_text(encoding="utf-8"))
    assert len(doc["logs"]) == RUNS and doc["runs"] == RUNS
    assert [e["index"] for e in doc["errors"]] == [RUNS]
    assert doc["errors"][0]["error"] == line.removeprefix("odocov: error: ")
    assert len(ET.parse(out / "j.xml").getroot().findall(".//error")) == 1
    assert sorted(p.name for p in (out / "report").iterdir()) == [
        "d2.png", "endpoints.png", "path.png", "report.html", "report.json"
    ]  # fmt: skip


def test_one_bad_log_among_many_leaves_every_output(work: Path, tmp_path: Path) -> None:
    logs = work / "logs"
    for i in range(RUNS, 40):  # 40 logs: copies of the five
        shutil.copytree(logs / f"run_{i % RUNS:03d}", logs / f"run_{i:03d}")
    huge = huge_cell_log(work)
    out = tmp_path / "out"
    result = run("verify", logs, huge, "--params", work / "robot.toml", "--json", out / "v.json")
    assert result.exit_code == 2
    assert len(error_lines(result)) == 1
    doc = json.loads((out / "v.json").read_text(encoding="utf-8"))
    assert len(doc["logs"]) == 40 and len(doc["errors"]) == 1
    # The copies are reported and counted once: five independent runs.
    assert doc["runs"] == RUNS and len(doc["copies"]) == 40 - RUNS


def test_a_replay_of_a_corrupt_cell_is_one_line(work: Path) -> None:
    # 1e100 would overflow the propagation (tests/test_guard.py); the reader stops it first.
    huge = huge_cell_log(work)
    with unchanged(work):
        result = run("replay", huge, "--params", work / "robot.toml", "--json", work.parent / "r.j")
    assert result.exit_code == 2
    (line,) = error_lines(result)
    assert line.startswith(f"odocov: error: {huge}/encoders.csv: line 5, column 'left': '1e100'")
    assert not (work.parent / "r.j").exists()


# --- corrupt or mistyped params ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "wheelbase = 0.0005",
            "wheelbase = 1e300",
            "uncertainty.wheelbase = 1e+300 m is not plausible: a standard uncertainty of 10 % of",
        ),
        (
            "[uncertainty.model]",
            "[uncertainty.modle]",
            "unknown table [uncertainty.modle] (did you mean [uncertainty.model]?)",
        ),
        (
            "[uncertainty]",
            "[uncertainty]\ncorelation = [[1,0,0],[0,1,0],[0,0,1]]",
            "unknown key uncertainty.corelation (did you mean uncertainty.correlation?)",
        ),
        (
            "wheelbase = 0.7543",
            "wheelbase = 0.7543\nwheel_base = 0.75",
            "unknown key kinematics.wheel_base (did you mean kinematics.wheelbase?)",
        ),
        ('form = "increment"', "", "missing key uncertainty.model.form (one of"),
    ],
)
def test_corrupt_or_mistyped_params_are_refused(
    work: Path, tmp_path: Path, old: str, new: str, message: str
) -> None:
    params = work / "robot.toml"
    text = params.read_text(encoding="utf-8")
    assert old in text
    params.write_text(text.replace(old, new, 1), encoding="utf-8")
    out = tmp_path / "v.json"
    with unchanged(work):
        result = run("verify", work / "logs", "--params", params, "--json", out)
    assert result.exit_code == 2
    (line,) = error_lines(result)
    assert line.startswith(f"odocov: error: {params}: {message}")
    assert result.stdout == "" and not out.exists()


# --- outputs onto inputs -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [
        ["verify", "{logs}", "--json", "{log}/fixes.csv"],
        ["verify", "{logs}", "--junit", "{log}/encoders.csv"],
        ["verify", "{logs}", "--markdown", "{params}"],
        ["verify", "{logs}", "--out", "{log}"],
        ["verify", "{logs}", "--out", "{log}/report"],
        ["replay", "{log}", "--json", "{log}/fixes.csv"],
        ["replay", "{log}", "--out", "{log}"],
        ["replay", "{log}", "--json", "{params}"],
        ["info", "{log}", "--json", "{log}/encoders.csv"],
        ["simulate", "{root}", "--path", "fb:1"],
    ],
)
def test_an_output_onto_an_input_is_refused_even_with_force(work: Path, command: list[str]) -> None:
    names = {"logs": work / "logs", "log": work / "logs" / "run_001", "params": work / "robot.toml",
             "root": work}  # fmt: skip
    (work / "simulation.json").write_text("{}", encoding="utf-8")  # as if simulate wrote it
    args = [part.format(**names) for part in command]
    if args[0] != "info":
        args += ["--params", str(names["params"])]
    with unchanged(work):
        result = run(*args, "--force")
    assert result.exit_code == 2
    (line,) = error_lines(result)
    assert "not even with --force" in line
    assert result.stdout == ""  # refused before any work


def test_links_do_not_hide_an_input(work: Path, tmp_path: Path) -> None:
    (tmp_path / "alias").symlink_to(work / "logs" / "run_000")
    with unchanged(work):
        result = run(
            "verify", work / "logs", "--params", work / "robot.toml",
            "--json", tmp_path / "alias" / "fixes.csv", "--force",
        )  # fmt: skip
    assert result.exit_code == 2
    assert "lies inside the input" in error_lines(result)[0]


@pytest.mark.parametrize("command", ["replay", "verify"])
def test_a_loop_of_links_is_one_line_as_a_log_or_an_output(
    work: Path, tmp_path: Path, command: str
) -> None:
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    for log, out in (
        (tmp_path / "a", tmp_path / "r.json"),
        (work / "logs" / "run_000", tmp_path / "a"),
    ):
        result = run(command, log, "--params", work / "robot.toml", "--json", out)
        assert result.exit_code == 2
        (line,) = error_lines(result)
        assert "loop of symbolic links" in line and "internal error" not in line, line


# --- colliding outputs: found before the work --------------------------------------------------


@pytest.mark.parametrize(
    "outputs",
    [
        ["--json", "{out}/a", "--markdown", "{out}/a"],
        ["--json", "{out}/r/report.json", "--out", "{out}/r"],
        ["--junit", "{out}/r/d2.png", "--out", "{out}/r"],
    ],
)
def test_colliding_outputs_are_refused_before_any_work(
    work: Path, tmp_path: Path, outputs: list[str]
) -> None:
    out = tmp_path / "out"
    args = [part.format(out=out) for part in outputs]
    result = run("verify", work / "logs", "--params", work / "robot.toml", *args)
    assert result.exit_code == 2
    (line,) = error_lines(result)
    assert line.endswith("named twice as an output")
    assert result.stdout == "" and not out.exists()


def test_an_existing_output_is_refused_before_any_work(work: Path, tmp_path: Path) -> None:
    junit = tmp_path / "j.xml"
    junit.write_text("keep me", encoding="utf-8")
    result = run(
        "verify", work / "logs", "--params", work / "robot.toml",
        "--json", tmp_path / "v.json", "--junit", junit,
    )  # fmt: skip
    assert result.exit_code == 2
    assert error_lines(result) == [
        f"odocov: error: {junit}: exists already (use --force to overwrite)"
    ]
    assert result.stdout == "" and not (tmp_path / "v.json").exists()
    assert junit.read_text(encoding="utf-8") == "keep me"


# --- smaller cases ----------------------------------------------------------------------------


def test_out_with_an_infinite_d2_writes_every_report(work: Path, tmp_path: Path) -> None:
    params = work / "exact.toml"  # nothing uncertain, and fixes without covariance: S = 0
    params.write_text(
        "[kinematics]\ncounts_per_revolution = 4000\nright_wheel_radius = 0.0898\n"
        "left_wheel_radius = 0.0898\nwheelbase = 0.7543\n[uncertainty]\n"
        "right_wheel_radius = 0.0\nleft_wheel_radius = 0.0\nwheelbase = 0.0\n",
        encoding="utf-8",
    )
    log = work / "logs" / "run_000"
    fixes = (log / "fixes.csv").read_text(encoding="utf-8").splitlines()
    (log / "fixes.csv").write_text(
        "\n".join(",".join(row.split(",")[:4]) for row in fixes) + "\n", encoding="utf-8"
    )
    out = tmp_path / "report"
    with unchanged(work):
        result = run("verify", log, "--params", params, "--out", out)
    assert result.exit_code == 1  # outside its ellipse: a failed verification, not an error
    assert error_lines(result) == []
    assert "d2 =       inf" in result.stdout
    doc = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert doc["logs"][0]["endpoint"]["d2"] is None  # JSON has no infinity
    assert sorted(p.name for p in out.iterdir()) == [
        "d2.png", "endpoints.png", "path.png", "report.html", "report.json"
    ]  # fmt: skip


def test_a_log_path_that_is_not_utf8_is_reported(work: Path, tmp_path: Path) -> None:
    strange = Path(os.fsdecode(bytes(work / "logs") + b"/run_\xff"))
    os.rename(work / "logs" / "run_003", strange)
    out = tmp_path / "out"
    with unchanged(work):
        result = run(
            "verify", work / "logs", "--params", work / "robot.toml",
            "--junit", out / "j.xml", "--markdown", out / "m.md", "--out", out / "r",
            "--json", out / "v.json",
        )  # fmt: skip
    assert result.exit_code == 0, result.output
    for name in ("j.xml", "m.md", "r/report.html"):
        assert "run_\ufffd" in (out / name).read_bytes().decode("utf-8"), name
    logs = [e["log"] for e in json.loads((out / "v.json").read_text(encoding="utf-8"))["logs"]]
    assert logs[-1] == str(strange)  # JSON keeps the name itself (escaped): it names the file


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["verify", "{log}", "--alpha", "nan"], "--alpha: 'nan' is not a finite number"),
        (["verify", "{log}", "--confidence", "nan"], "--confidence: 'nan' is not a finite number"),
        (["verify", "{log}", "--confidence", "1"], "--confidence: 1.0 is not in the range 0"),
        (["simulate", "{new}", "--path", "fb:1", "--seed", "-1"], "--seed: -1 is not in the"),
        (
            ["simulate", "{new}", "--path", "straight:1e308"],
            "--path 'straight:1e308': a run would take inf control steps",
        ),
        (
            ["simulate", "{new}", "--path", "fb:1", "--fix-every", "1e-300"],
            "--path 'fb:1': a run would take 6.67e+300 reference fixes",
        ),
        (
            ["simulate", "{new}", "--path", "fb:1", "--rate", "inf"],
            "--rate: 'inf' is not a finite number",
        ),
        (["replay", "{log}", "--start", "0,0,nan"], "--start: '0,0,nan' is not x,y,theta"),
    ],
)
def test_absurd_options_are_one_line(
    work: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    new = tmp_path / "new"
    filled = [a.format(log=work / "logs" / "run_000", new=new) for a in args]
    with unchanged(work):
        result = run(*filled, "--params", work / "robot.toml")
    assert result.exit_code == 2
    (line,) = error_lines(result)
    assert line.startswith(f"odocov: error: {message}")
    assert not new.exists()


@pytest.mark.parametrize("command", ["verify", "replay", "info"])
def test_json_dash_is_standard_output_alone(work: Path, command: str) -> None:
    args: list[str | Path] = [command, work / "logs" / "run_000", "--json", "-"]
    if command != "info":
        args += ["--params", work / "robot.toml"]
    with unchanged(work):
        result = run(*args)
    assert result.exit_code == 0, result.output
    assert error_lines(result) == []
    doc = json.loads(result.stdout)  # nothing else on stdout
    assert {"verify": "verdict", "replay": "endpoint", "info": "storage"}[command] in doc


def test_an_unexpected_error_is_one_line_and_debug_shows_it(
    work: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from odocov.cli import replay as replay_module

    def broken(*args: object, **kwargs: object) -> dict[str, object]:
        return {"made": 1 / 0}

    monkeypatch.setattr(replay_module, "replay_document", broken)
    args: list[str | Path] = ["replay", work / "logs" / "run_000", "--params", work / "robot.toml"]
    result = run(*args)
    assert result.exit_code == 2
    assert error_lines(result) == [
        "odocov: internal error: ZeroDivisionError: division by zero (rerun with --debug for the"
        " traceback, and please report it)"
    ]
    with pytest.raises(ZeroDivisionError):
        run("--debug", *args)


def test_ctrl_c_exits_130_not_1(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from odocov.cli import verify as verify_module

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(verify_module, "verify_paths", interrupted)
    result = run("verify", work / "logs", "--params", work / "robot.toml")
    assert result.exit_code == cli_main.EXIT_INTERRUPTED == 130
    assert error_lines(result) == ["odocov: interrupted"]
