"""The README runs: every console block, in order, by copy-paste, gives what it shows.

Each fenced ``console`` block of README.md is a transcript: lines starting with ``$ `` are
commands (a trailing backslash continues one), the lines after a command until the next
are its output (stdout and stderr, as a terminal shows them). All blocks run in order, in
one shell, in a copy of the clone's files (``sample_logs/``, ``tests/data/``,
``benchmarks/``) with only the installed package on the ``PATH`` -- what a newcomer who
copies the README top to bottom does. The output must match line by line, except where
the README itself says ``...``: inside a line it stands for any text, and a line of its
own stands for any number of lines (what the README leaves out on purpose, or figures
that depend on the machine). Standard output is a pipe here, so two things a terminal
does are made explicit: output is unbuffered (stdout and stderr interleave in the order
they were written) and ``ls`` lists in columns.

A block that measures the machine (the benchmarks) is not run: it is preceded by the
comment ``<!-- not run by tests/test_readme.py: REASON -->`` and must contain a
``python benchmarks/`` command; every other console block runs.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.vehicles import REPO

README = REPO / "README.md"
NOT_RUN = re.compile(r"<!-- not run by tests/test_readme\.py: (?P<reason>[^>]+) -->\s*$")
#: What the copy of the clone holds: the files the README's commands read.
COPIED = ("sample_logs", "tests/data", "benchmarks")


@dataclass(frozen=True)
class Step:
    """One command of the README and the output it shows."""

    line: int  # of the command in README.md, from 1
    command: str
    expected: tuple[str, ...]


@dataclass(frozen=True)
class Block:
    line: int  # of the opening fence
    steps: tuple[Step, ...]
    not_run: str | None  # the reason, for a block that is not run


def console_blocks(text: str) -> list[Block]:
    """The README's console blocks with their commands and outputs."""
    lines = text.splitlines()
    blocks: list[Block] = []
    i = 0
    while i < len(lines):
        if lines[i].strip() != "```console":
            i += 1
            continue
        opening = i
        previous = lines[opening - 1] if opening > 0 else ""
        marked = NOT_RUN.search(previous)
        body: list[tuple[int, str]] = []
        i += 1
        while i < len(lines) and lines[i].strip() != "```":
            body.append((i + 1, lines[i]))
            i += 1
        blocks.append(
            Block(opening + 1, parse_steps(body), marked.group("reason") if marked else None)
        )
        i += 1
    return blocks


def parse_steps(body: list[tuple[int, str]]) -> tuple[Step, ...]:
    steps: list[Step] = []
    command: list[str] = []
    start = 0
    expected: list[str] = []

    def close() -> None:
        if command:
            steps.append(Step(start, "\n".join(command), tuple(expected)))

    continued = False
    for number, line in body:
        if continued:
            command.append(line)
            continued = line.endswith("\\")
        elif line.startswith("$ "):
            close()
            command, start, expected = [line[2:]], number, []
            continued = line.endswith("\\")
        else:
            assert command, f"README.md:{number}: output before the first command of the block"
            expected.append(line)
    close()
    return tuple(steps)


def matches(expected: tuple[str, ...], actual: list[str]) -> bool:
    """Line-by-line match; ``...`` in a line is any text, alone on a line any lines."""
    pattern = "".join(
        r"(?:[^\n]*\n)*?" if line.strip() == "..." else
        ".*?".join(map(re.escape, line.rstrip().split("..."))) + r"[ \t]*\n"
        for line in expected
    )  # fmt: skip
    return re.fullmatch(pattern, "".join(f"{line.rstrip()}\n" for line in actual)) is not None


def transcript_script(steps: list[Step]) -> str:
    """One bash script running every step, with a marker line before each one's output."""
    parts = [
        "set +e",
        'cd "$ODOCOV_README_DIR"',
        'ls() { command ls -C --tabsize=0 "$@"; }',  # in columns, as on a terminal
    ]
    for index, step in enumerate(steps):
        parts.append(f"printf '\\n@@step {index}@@\\n'")
        parts.append("(exit $__rc)" if index else "__rc=0")
        parts.append(step.command)
        parts.append("__rc=$?")
    return "\n".join(parts) + "\n"


def run_all(steps: list[Step], workdir: Path, home: Path) -> list[list[str]]:
    env = {
        "PATH": os.pathsep.join([str(Path(sys.executable).parent), "/usr/bin", "/bin"]),
        "HOME": str(home),
        "LANG": "C.UTF-8",
        "LC_ALL": "C.UTF-8",
        "COLUMNS": "80",
        "PYTHONUNBUFFERED": "1",  # stdout and stderr interleaved as on a terminal
        "ODOCOV_README_DIR": str(workdir),
    }
    done = subprocess.run(
        ["bash", "-c", transcript_script(steps)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        check=False,
        timeout=900,
    )
    outputs = re.split(r"\n?@@step \d+@@\n", done.stdout)[1:]
    assert len(outputs) == len(steps), done.stdout[-3000:]
    return [output.splitlines() for output in outputs]


@dataclass(frozen=True)
class Transcript:
    steps: list[Step]
    outputs: list[list[str]]
    workdir: Path


@pytest.fixture(scope="module")
def transcript(tmp_path_factory: pytest.TempPathFactory) -> Transcript:
    workdir = tmp_path_factory.mktemp("readme")
    for name in COPIED:
        shutil.copytree(REPO / name, workdir / name, ignore=shutil.ignore_patterns("__pycache__"))
    steps = [s for block in console_blocks(README.read_text("utf-8")) if not block.not_run
             for s in block.steps]  # fmt: skip
    home = tmp_path_factory.mktemp("home")  # caches (matplotlib's) go here, not beside
    return Transcript(steps, run_all(steps, workdir, home), workdir)


def test_every_console_block_gives_the_output_it_shows(transcript: Transcript) -> None:
    steps, outputs = transcript.steps, transcript.outputs
    assert len(steps) > 20
    wrong = [
        f"README.md:{step.line}: $ {step.command}\n--- the README shows:\n"
        + "\n".join(step.expected)
        + "\n--- it gives:\n"
        + "\n".join(actual)
        for step, actual in zip(steps, outputs, strict=True)
        if not matches(step.expected, actual)
    ]
    assert not wrong, f"{len(wrong)} of {len(steps)} README commands differ:\n\n" + "\n\n".join(
        wrong[:8]
    )


def test_only_measurements_are_left_out() -> None:
    for block in console_blocks(README.read_text("utf-8")):
        if block.not_run:
            assert any("python benchmarks/" in s.command for s in block.steps), block.line


def test_the_examples_write_under_the_scratch_directory(transcript: Transcript) -> None:
    """Nothing but ``scratch/`` appears beside the copied files, and git ignores it."""
    made = {p.name for p in transcript.workdir.iterdir()} - {c.split("/")[0] for c in COPIED}
    assert made == {"scratch"}
    assert "/scratch/" in (REPO / ".gitignore").read_text("utf-8").splitlines()
    assert not [p for p in (transcript.workdir / "tests").iterdir() if p.name != "data"]


# --- the harness itself ----------------------------------------------------------------------


def test_the_matcher() -> None:
    assert matches(("a b",), ["a b  "])
    assert not matches(("a b",), ["a c"])
    assert matches(("took ... s",), ["took 0.42 s"])
    assert matches(("first", "...", "last"), ["first", "x", "y", "last"])
    assert matches(("first", "...", "last"), ["first", "last"])
    assert not matches(("first", "last"), ["first", "extra", "last"])
    assert not matches(("(1+1)",), ["2"])  # the rest is literal


def test_the_parser() -> None:
    text = (
        "x\n```console\n$ echo a \\\n  b\na b\n$ true\n```\n"
        "<!-- not run by tests/test_readme.py: timing -->\n"
        "```console\n$ python benchmarks/x.py\n```\n"
    )
    first, second = console_blocks(text)
    assert first.steps == (Step(3, "echo a \\\n  b", ("a b",)), Step(6, "true", ()))
    assert first.not_run is None and second.not_run == "timing"


def test_the_first_screen_has_the_two_set_up_commands() -> None:
    """One command installs and runs the main job on a sample log, one runs the tests,
    and CI runs the same test command."""
    text = README.read_text("utf-8")
    first_screen = text[: text.index("## Worked example")]
    commands = re.findall(r"```sh\n(.*?)\n```", first_screen, re.S)
    assert len(commands) == 2, commands
    run, test = commands
    venv = "python3 -m venv .venv && . .venv/bin/activate && "
    assert run.startswith(venv + "python -m pip install . && odocov replay sample_logs/")
    assert test.startswith(venv)
    test_command = test.removeprefix(venv)
    assert test_command in (REPO / ".ci" / "run").read_text("utf-8")
    # The main job's command is the worked example's first, whose output the README shows.
    first_step = next(s for b in console_blocks(text) for s in b.steps)
    assert run.endswith(first_step.command)


class _Shown(float):
    """A number of the README's JSON example with the digits it shows."""

    text: str

    def __new__(cls, text: str) -> _Shown:
        number = super().__new__(cls, text)
        number.text = text
        return number

    def tolerance(self) -> float:
        """Half a unit of the last digit shown (of the mantissa in 6.9e-07)."""
        mantissa, _, exponent = self.text.lower().partition("e")
        decimals = len(mantissa.partition(".")[2])
        return 0.5 * 10.0 ** (int(exponent or 0) - decimals)


def _differences(shown: object, actual: object, where: str) -> list[str]:
    """Where ``actual`` (a real document) differs from ``shown`` (the README's, with
    ``"..."`` for what it leaves out and rounded numbers)."""
    if shown == "...":
        return []
    if isinstance(shown, dict):
        if not isinstance(actual, dict):
            return [f"{where}: not an object"]
        return [d for key, value in shown.items()
                for d in (_differences(value, actual[key], f"{where}.{key}") if key in actual
                          else [f"{where}.{key}: missing"])]  # fmt: skip
    if isinstance(shown, list):
        if not isinstance(actual, list) or len(actual) != len(shown):
            return [f"{where}: {actual!r} is not a list of {len(shown)}"]
        return [d for i, (s, a) in enumerate(zip(shown, actual, strict=True))
                for d in _differences(s, a, f"{where}[{i}]")]  # fmt: skip
    if isinstance(shown, _Shown):
        ok = isinstance(actual, int | float) and abs(actual - shown) <= shown.tolerance() * 1.0001
        return [] if ok else [f"{where}: README {shown.text}, a run gives {actual!r}"]
    return (
        []
        if shown == actual and type(shown) is type(actual)
        else [f"{where}: README {shown!r}, a run gives {actual!r}"]
    )


def test_the_verify_json_example_is_what_a_run_writes() -> None:
    """The abridged `--json` example of verify (not a console block) against a real run of
    the command the README names under it."""
    text = README.read_text("utf-8")
    command = "odocov verify sample_logs/curve_90 --params sample_logs/robot.toml --json v.json"
    end = text.index(f"(`{command}`.)")
    block = text[text.rindex("```json\n", 0, end) + len("```json\n") : text.rindex("```", 0, end)]
    shown = json.loads(
        block.replace("[[...]]", '"..."').replace("[...]", '"..."'), parse_float=_Shown
    )
    done = subprocess.run(
        [sys.executable, "-m", "odocov", *command.split()[1:-1], "-"],
        cwd=REPO, capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert _differences(shown, json.loads(done.stdout), "$") == []


def test_the_json_comparison() -> None:
    shown = json.loads('{"a": [1.25, 6.9e-07, "..."], "b": "x"}', parse_float=_Shown)
    assert _differences(shown, {"a": [1.2549, 6.94e-07, [1]], "b": "x", "c": 0}, "$") == []
    assert _differences(shown, {"a": [1.256, 6.9e-07, 0], "b": "x"}, "$") == [
        "$.a[0]: README 1.25, a run gives 1.256"
    ]
    assert _differences(shown, {"a": [1.25, 7.0e-07, 0]}, "$") == [
        "$.a[1]: README 6.9e-07, a run gives 7e-07",
        "$.b: missing",
    ]
