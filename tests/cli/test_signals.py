"""Signals to a parallel ``odocov verify``, in a real process piped through ``cat``.

SIGTERM (CI cancellation, ``timeout``) must give exit code 143 and SIGINT (Ctrl-C) 130,
leave no worker process behind -- a worker holding the pipe would keep ``cat`` (or
``tee``) waiting for ever -- and write no output, not even half of one. When the
parent is killed outright (SIGKILL, no chance to clean up) the kernel takes its workers
with it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from odocov.cli.main import cli
from tests.vehicles import ROBOT_TOML

#: Enough short logs that two workers take a second or more.
LOGS = 300


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("signals") / "logs"
    result = CliRunner().invoke(
        cli,
        ["simulate", str(root), "--params", str(ROBOT_TOML), "--path", "straight:2",
         "--runs", str(LOGS), "--seed", "3"],
        catch_exceptions=False,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    return root


def process_table() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, start time in clock ticks), from /proc."""
    table = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2 :].split()
            if fields[0] != "Z":
                table[int(entry)] = (int(fields[1]), fields[19])
    return table


def workers_of(pid: int, count: int, timeout_s: float = 30.0) -> dict[int, str]:
    """Wait until ``pid`` has ``count`` children; their pids and start times."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        kids = {p: start for p, (parent, start) in process_table().items() if parent == pid}
        if len(kids) >= count:
            return kids
        time.sleep(0.01)
    raise AssertionError(f"process {pid} did not start {count} workers")


def still_running(kids: dict[int, str]) -> list[int]:
    """Those of ``kids`` that are still alive (same pid and start time)."""
    table = process_table()
    return [p for p, start in kids.items() if p in table and table[p][1] == start]


def _default_sigint() -> None:
    """In the child before exec: SIGINT back to its default action. A test run started as
    a background job of a shell without job control (``pytest &``, ``nohup``) ignores
    SIGINT, the ignoring is inherited, and Python then installs no KeyboardInterrupt
    handler: odocov would never see the signal the test sends."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@contextlib.contextmanager
def verify_piped(
    logs: list[Path], out: Path
) -> Iterator[tuple[subprocess.Popen[bytes], subprocess.Popen[bytes]]]:
    """``odocov verify LOGS --jobs 2 --json ... --junit ... --out ... | cat``, started."""
    command = [
        sys.executable, "-m", "odocov", "verify", *map(str, logs), "--params", str(ROBOT_TOML),
        "--jobs", "2", "--json", str(out / "v.json"), "--junit", str(out / "j.xml"),
        "--out", str(out / "report"),
    ]  # fmt: skip
    out.mkdir()
    odocov = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_default_sigint
    )
    assert odocov.stdout is not None
    cat = subprocess.Popen(["cat"], stdin=odocov.stdout, stdout=subprocess.PIPE)
    odocov.stdout.close()  # cat holds the read end now
    try:
        yield odocov, cat
    finally:
        for process in (odocov, cat):
            if process.poll() is None:
                process.kill()
                process.wait()
            for stream in (process.stdout, process.stderr):
                if stream is not None:
                    stream.close()


@pytest.fixture
def pipeline(
    logs: Path, tmp_path: Path
) -> Iterator[tuple[subprocess.Popen[bytes], subprocess.Popen[bytes]]]:
    """The pipeline on all LOGS logs."""
    with verify_piped([logs], tmp_path / "out") as processes:
        yield processes


@pytest.mark.parametrize(("signum", "code", "said"), [
    (signal.SIGTERM, 143, "odocov: terminated (SIGTERM)\n"),
    (signal.SIGINT, 130, "odocov: interrupted\n"),
])  # fmt: skip
def test_a_signal_stops_the_workers_and_writes_nothing(
    pipeline: tuple[subprocess.Popen[bytes], subprocess.Popen[bytes]],
    tmp_path: Path,
    signum: int,
    code: int,
    said: str,
) -> None:
    odocov, cat = pipeline
    kids = workers_of(odocov.pid, 2)
    time.sleep(0.2)  # in the middle of the work
    odocov.send_signal(signum)
    assert odocov.wait(timeout=20) == code
    assert odocov.stderr is not None
    assert odocov.stderr.read().decode() == said  # one line, no traceback
    out, _ = cat.communicate(timeout=20)  # ends: nobody else holds the pipe
    assert out == b""  # the summary comes after the work
    assert still_running(kids) == []
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == []  # not even temporaries


def test_a_killed_parent_takes_its_workers_with_it(
    pipeline: tuple[subprocess.Popen[bytes], subprocess.Popen[bytes]],
) -> None:
    odocov, cat = pipeline
    kids = workers_of(odocov.pid, 2)
    odocov.send_signal(signal.SIGKILL)
    assert odocov.wait(timeout=20) == -signal.SIGKILL
    cat.communicate(timeout=20)  # would hang while an orphan held the pipe
    deadline = time.monotonic() + 10
    while still_running(kids) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert still_running(kids) == []


def test_without_a_signal_the_same_pipeline_completes(logs: Path, tmp_path: Path) -> None:
    out_dir = tmp_path / "out"
    with verify_piped(sorted(logs.glob("run_*"))[:20], out_dir) as (odocov, cat):
        kids = workers_of(odocov.pid, 2)
        assert odocov.wait(timeout=120) == 0
        out, _ = cat.communicate(timeout=20)
    assert out.decode().splitlines()[-1] == "verdict  PASS"
    assert still_running(kids) == []
    assert sorted(p.name for p in out_dir.iterdir()) == ["j.xml", "report", "v.json"]


def test_a_terminated_simulate_leaves_no_directory(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    command = [
        sys.executable, "-m", "odocov", "simulate", str(out), "--params", str(ROBOT_TOML),
        "--path", "straight:2", "--runs", "5000", "--seed", "1",
    ]  # fmt: skip
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as sim:
        deadline = time.monotonic() + 60
        while not any(tmp_path.glob(".sim.*")) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert any(tmp_path.glob(".sim.*")), "simulate did not start building"
        time.sleep(0.2)  # some runs written
        sim.send_signal(signal.SIGTERM)
        assert sim.wait(timeout=20) == 143
        assert sim.stderr is not None
        assert sim.stderr.read() == b"odocov: terminated (SIGTERM)\n"
    assert list(tmp_path.iterdir()) == []  # neither OUT nor the directory being built


_IN_A_FINALIZER = """
import os, signal, time
from odocov.cli import main
main.install_signal_handlers()
def closed_by_the_collector():
    try:
        yield 1
    finally:  # SIGTERM arrives while the garbage collector closes the generator
        os.kill(os.getpid(), signal.SIGTERM)
        [0 for _ in range(3)]
g = closed_by_the_collector()
next(g)
try:
    del g
    for _ in range(2000):
        time.sleep(0.001)
    print("not terminated")
except main.Terminated:
    print("terminated")
"""


def test_a_sigterm_swallowed_in_a_finalizer_is_delivered_again() -> None:
    """Python cannot raise a signal's exception out of a finalizer ("Exception ignored");
    odocov sends the signal again, so the command still stops (a CI job cancelled while
    a generator was being collected ran to its end before)."""
    done = subprocess.run(
        [sys.executable, "-c", _IN_A_FINALIZER], capture_output=True, text=True, timeout=60
    )
    assert done.stdout == "terminated\n"
    assert done.stderr == ""
