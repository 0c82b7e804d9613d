"""The command group: its help imports no command, and no command path imports scipy.

Imports are read from ``python -X importtime`` of a real process, which lists every
module the process imported.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import click
import pytest

from odocov.cli.main import COMMANDS, cli
from tests.vehicles import REPO, ROBOT_TOML

SAMPLES = REPO / "sample_logs"


def imported(*args: str | Path) -> set[str]:
    """The modules a ``python -X importtime ARGS`` process imported (exit code 0 or 1)."""
    done = subprocess.run(
        [sys.executable, "-X", "importtime", *map(str, args)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode in (0, 1), done.stderr[-2000:]
    lines = [line for line in done.stderr.splitlines() if line.startswith("import time:")]
    names = {line.rsplit("|", 1)[1].strip() for line in lines[1:]}  # the first is the header
    assert names, done.stderr[-2000:]
    return names


def top_level(modules: set[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_the_listed_help_is_each_commands_own() -> None:
    for name, (module, line) in COMMANDS.items():
        command = getattr(importlib.import_module(module), name)
        assert isinstance(command, click.Command)
        assert command.get_short_help_str(limit=200) == line
    assert sorted(cli.list_commands(click.Context(cli))) == sorted(COMMANDS)


#: What ``odocov --help`` must not wait for (numpy alone is ~0.1 s of start-up).
HEAVY = {"pandas", "scipy", "matplotlib", "rosbags", "mcap", "numpy"}


def test_help_imports_no_command_and_nothing_heavy() -> None:
    modules = imported("-m", "odocov", "--help")
    assert not modules & {f"odocov.cli.{name}" for name in COMMANDS}
    assert not top_level(modules) & HEAVY


def test_importing_the_cli_pulls_nothing_heavy() -> None:
    assert not top_level(imported("-c", "import odocov.cli.main")) & HEAVY


#: A process's threads after numpy's import by way of the CLI package, and the BLAS
#: thread count it asked for (Linux: /proc lists a process's threads).
_THREADS = (
    "import os, odocov.cli, numpy;"
    " print(len(os.listdir('/proc/self/task')), os.environ['OPENBLAS_NUM_THREADS'])"
)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_the_cli_asks_blas_for_one_thread_unless_told_otherwise() -> None:
    # OpenBLAS starts a pool of spinning threads at numpy's import (about 0.1 s of a
    # second core); the CLI's matrices never need it.
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    one = subprocess.run(
        [sys.executable, "-c", _THREADS], capture_output=True, text=True, env=env, check=True
    )
    assert one.stdout.split() == ["1", "1"]  # the main thread alone
    pooled = subprocess.run(
        [sys.executable, "-c", _THREADS], capture_output=True, text=True, check=True,
        env={**env, "OPENBLAS_NUM_THREADS": "2"},
    )  # fmt: skip
    assert pooled.stdout.split() == ["2", "2"]  # the user's setting is kept


def test_the_package_names_load_when_first_used() -> None:
    import odocov

    assert odocov.Log.__module__ == "odocov.log"
    assert odocov.propagate.__module__.startswith("odocov.propagation")
    assert set(odocov.__all__) <= set(dir(odocov))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = odocov.nothing


def test_a_one_log_verify_with_every_report_imports_no_scipy(tmp_path: Path) -> None:
    modules = imported(
        "-m", "odocov", "verify", SAMPLES / "fb_2m", "--params", ROBOT_TOML,
        "--json", tmp_path / "v.json", "--junit", tmp_path / "j.xml",
        "--markdown", tmp_path / "m.md", "--out", tmp_path / "report",
    )  # fmt: skip
    assert "matplotlib" in top_level(modules)  # the figures were drawn
    assert "scipy" not in top_level(modules)


def test_a_plain_verify_imports_no_monte_carlo_and_no_masked_arrays() -> None:
    """A verify of the sigma method needs only the Monte Carlo endpoint test's types, and
    numpy.ma (8-12 ms) comes with numpy.unique's first call without return_inverse."""
    modules = imported("-m", "odocov", "verify", SAMPLES / "fb_2m", "--params", ROBOT_TOML)
    assert "odocov.montecarlo.endpoint" in modules
    assert not modules & {
        "odocov.montecarlo.run", "odocov.montecarlo.compare", "odocov.montecarlo.sampling",
        "odocov.montecarlo.kernel", "numpy.ma", "logging", "concurrent.futures",
    }  # fmt: skip


@pytest.mark.parametrize("command", ["replay", "info"])
def test_a_bag_needs_no_table_parser_and_no_plots(command: str) -> None:
    log = SAMPLES / "formats" / "curve_90_mcap" / "run.mcap"
    args: list[str | Path] = ["-m", "odocov", command, log]
    if command == "replay":
        args += ["--params", ROBOT_TOML]
    found = top_level(imported(*args))
    assert "rosbags" in found
    assert not found & {"pandas", "scipy", "matplotlib"}
