"""The README's "Use it in CI" jobs: valid YAML, and their command runs as written."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from odocov.cli.main import cli

DOC = Path(__file__).resolve().parents[2] / "README.md"


def yaml_blocks() -> list[Any]:
    yaml = pytest.importorskip("yaml")
    text = DOC.read_text(encoding="utf-8")
    return [yaml.safe_load(block) for block in re.findall(r"```yaml\n(.*?)```", text, re.S)]


def verify_command(script: str) -> list[str]:
    """The arguments of ``odocov verify`` in a shell script, continuation lines joined."""
    joined = script.replace("\\\n", " ")
    line = next(line for line in joined.splitlines() if line.strip().startswith("odocov verify"))
    return shlex.split(line.split("#")[0])[2:]


def test_github_workflow_is_complete() -> None:
    workflow = next(b for b in yaml_blocks() if isinstance(b, dict) and "jobs" in b)
    steps = workflow["jobs"]["verify"]["steps"]
    uses = [s.get("uses", "") for s in steps]
    assert any(u.startswith("actions/checkout") for u in uses)
    assert any(u.startswith("actions/setup-python") for u in uses)
    assert any("junit" in u for u in uses)
    runs = "\n".join(s.get("run", "") for s in steps)
    assert 'python -m pip install "$ODOCOV"' in runs
    assert workflow["env"]["ODOCOV"].startswith("odocov @ git+https://")
    assert "GITHUB_STEP_SUMMARY" in runs
    assert "exit $status" in runs  # the job gates on odocov's exit code
    args = verify_command(runs)
    assert "--junit" in args and "--markdown" in args


@pytest.fixture
def ci_repo(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A repository as the CI section assumes it: robot.toml and a folder logs/."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "robot.toml").write_bytes((DOC.parent / "sample_logs" / "robot.toml").read_bytes())
    result = CliRunner().invoke(
        cli,
        ["simulate", "logs", "--params", "robot.toml", "--path", "fb:1", "--runs", "3",
         "--seed", "1", "--rate", "10"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return tmp_path


def raw_yaml_blocks() -> list[str]:
    return re.findall(r"```yaml\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)


@pytest.mark.parametrize("which", ["github", "gitlab"])
def test_ci_command_runs_as_written(ci_repo: Path, which: str) -> None:
    # Taken from the text (no YAML parser needed), list markers of GitLab's script removed.
    blocks = raw_yaml_blocks()
    block = next(b for b in blocks if ("jobs:" in b) == (which == "github"))
    script = re.sub(r"^\s*- (?=odocov )", "", block, flags=re.M)
    args = verify_command(script)
    result = CliRunner().invoke(cli, ["verify", *args, "--jobs", "1"])
    assert result.exit_code == 0, result.output + result.stderr
    assert (ci_repo / "odocov-junit.xml").is_file()
    assert (ci_repo / "odocov-summary.md").read_text(encoding="utf-8").startswith("## odocov")
    assert (ci_repo / "odocov-report" / "report.html").is_file()


def test_the_install_step_installs_odocov_from_the_repository(ci_repo: Path) -> None:
    """The jobs' install command, with ODOCOV naming this clone, gives a working odocov.

    The dependencies are those of the running interpreter (``--no-deps``, into a
    directory of its own): what is tested is that the repository itself installs and its
    ``odocov`` command runs the job's verify as written.
    """
    for block in raw_yaml_blocks():
        (install,) = re.findall(r"python -m pip install .*", block)
        assert install == 'python -m pip install "$ODOCOV"', install
    # The repository's files (a copy: a build writes build/ and *.egg-info beside them).
    source = ci_repo.parent / "odocov-source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        if (DOC.parent / name).exists():
            shutil.copy2(DOC.parent / name, source / name)
    shutil.copytree(
        DOC.parent / "odocov", source / "odocov", ignore=shutil.ignore_patterns("__pycache__")
    )
    target = ci_repo.parent / "installed"
    env = {**os.environ, "ODOCOV": f"odocov @ {source.as_uri()}"}
    command = f'"{sys.executable}" -m pip install -q --no-deps --target "{target}" "$ODOCOV"'
    done = subprocess.run(
        ["bash", "-c", command],
        env=env, capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    where = subprocess.run(
        [sys.executable, "-c", "import odocov; print(odocov.__file__)"],
        env={**os.environ, "PYTHONPATH": str(target)}, capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    assert Path(where) == target / "odocov" / "__init__.py"
    script = next(b for b in raw_yaml_blocks() if "jobs:" in b)
    verify = subprocess.run(
        [target / "bin" / "odocov", "verify", *verify_command(script), "--jobs", "1"],
        env={**os.environ, "PYTHONPATH": str(target)},
        cwd=ci_repo, capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert "verdict  PASS" in verify.stdout
    assert (ci_repo / "odocov-report" / "report.html").is_file()
