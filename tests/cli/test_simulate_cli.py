"""``odocov simulate`` end to end."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner

from odocov.cli.main import cli
from odocov.io import read_log

#: The paper's vehicle as shipped with the sample logs.
SAMPLE_PARAMS = Path(__file__).resolve().parents[2] / "sample_logs" / "robot.toml"


def _params(tmp_path: Path) -> Path:
    path = tmp_path / "robot.toml"
    path.write_bytes(SAMPLE_PARAMS.read_bytes())
    return path


def test_one_run_is_a_csv_log(tmp_path: Path) -> None:
    params = _params(tmp_path)
    out = tmp_path / "run"
    result = CliRunner().invoke(
        cli, ["simulate", str(out), "--params", str(params), "--path", "fb:2", "--seed", "3"]
    )
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} == {
        "encoders.csv", "fixes.csv", "truth.csv", "simulation.json"
    }  # fmt: skip
    log = read_log(out)
    assert len(log.wheels) > 100 and len(log.fixes) == 2
    manifest = json.loads((out / "simulation.json").read_text())
    assert manifest["seed"] == 3 and manifest["path"] == "fb:2" and len(manifest["logs"]) == 1
    assert len(manifest["logs"][0]["true_parameters"]) == 3
    truth = (out / "truth.csv").read_text().splitlines()
    assert truth[0] == "t,x,y,theta" and len(truth) == len(log.wheels) + 1


def test_several_runs_reproducible_and_independent(tmp_path: Path) -> None:
    params = _params(tmp_path)
    args = ["--params", str(params), "--path", "square:1", "--runs", "3", "--seed", "9"]
    runner = CliRunner()
    assert runner.invoke(cli, ["simulate", str(tmp_path / "a"), *args]).exit_code == 0
    assert runner.invoke(cli, ["simulate", str(tmp_path / "b"), *args]).exit_code == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["run_000", "run_001", "run_002", "simulation.json"]
    for run in ("run_000", "run_001", "run_002"):
        for name in ("encoders.csv", "fixes.csv", "truth.csv"):
            assert (tmp_path / "a" / run / name).read_bytes() == (
                tmp_path / "b" / run / name
            ).read_bytes()
    first = (tmp_path / "a" / "run_000" / "fixes.csv").read_text()
    second = (tmp_path / "a" / "run_001" / "fixes.csv").read_text()
    assert first != second


def test_refuses_to_overwrite(tmp_path: Path) -> None:
    params = _params(tmp_path)
    out = tmp_path / "run"
    args = ["simulate", str(out), "--params", str(params), "--path", "straight:1"]
    runner = CliRunner()
    assert runner.invoke(cli, args).exit_code == 0
    before = (out / "encoders.csv").read_bytes()
    again = runner.invoke(cli, [*args, "--seed", "5"])
    assert again.exit_code == 2
    assert "exists and is not empty" in again.stderr and "--force" in again.stderr
    assert (out / "encoders.csv").read_bytes() == before
    forced = runner.invoke(cli, [*args, "--seed", "5", "--force"])
    assert forced.exit_code == 0
    # --force never removes a folder odocov simulate did not write
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    refused = runner.invoke(
        cli, ["simulate", str(foreign), "--params", str(params), "--path", "fb:1", "--force"]
    )
    assert refused.exit_code == 2 and "did not write" in refused.stderr
    assert (foreign / "notes.txt").read_text() == "keep me"


def test_bad_path_spec_is_one_line(tmp_path: Path) -> None:
    params = _params(tmp_path)
    result = CliRunner().invoke(
        cli, ["simulate", str(tmp_path / "x"), "--params", str(params), "--path", "zigzag:3"]
    )
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("odocov: error:") and "zigzag:3" in lines[0]
    assert not (tmp_path / "x").exists()
