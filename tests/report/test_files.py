"""Output planning and writing: refused before any work when an output is an input, is named
twice, exists (without force) or is in the way; written whole or not at all."""

from __future__ import annotations

import contextlib
import json
import math
import os
import resource
import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from odocov.errors import OdocovError
from odocov.report.files import (
    NewDirectory,
    OutputError,
    OutputExistsError,
    plan_outputs,
)


def listing(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def refused(**kwargs: object) -> str:
    with pytest.raises(OutputError) as info:
        plan_outputs(**kwargs)  # type: ignore[arg-type]
    message = str(info.value)
    assert "\n" not in message
    return message


# --- writing ------------------------------------------------------------------------------


def test_write_text_and_bytes_creating_directories(tmp_path: Path) -> None:
    text, data = tmp_path / "sub" / "a.txt", tmp_path / "b.bin"
    plan = plan_outputs(inputs=[], files=[text, data, None])
    plan.write(text, "grüß\n")
    plan.write(data, b"\x00\x89PNG")
    assert text.read_bytes() == "grüß\n".encode()
    assert data.read_bytes() == b"\x00\x89PNG"
    assert listing(tmp_path) == ["b.bin", "sub", "sub/a.txt"]  # no temporary left behind
    assert not plan.to_stdout


def test_files_of_an_output_directory(tmp_path: Path) -> None:
    out = tmp_path / "out"
    plan = plan_outputs(inputs=[], directories=[(out, ["a.json", "b.png"]), (None, ["x"])])
    plan.write_json(out / "a.json", {"x": 1})
    assert json.loads((out / "a.json").read_text(encoding="utf-8")) == {"x": 1}
    with pytest.raises(ValueError, match="not a planned output"):
        plan.write(out / "c.txt", "unplanned")
    assert listing(out) == ["a.json"]


def test_write_json_cleans_numpy_and_infinity(tmp_path: Path) -> None:
    path = tmp_path / "doc.json"
    plan = plan_outputs(inputs=[], files=[path])
    plan.write_json(path, {"a": np.arange(3), "b": (np.float64(0.5), math.inf), "c": math.nan})
    text = path.read_text(encoding="utf-8")
    assert json.loads(text) == {"a": [0, 1, 2], "b": [0.5, None], "c": None}
    assert text.startswith('{\n  "a": [') and text.endswith("}\n")


def test_dash_is_standard_output(tmp_path: Path, capfdbinary: pytest.CaptureFixture[bytes]) -> None:
    plan = plan_outputs(inputs=[], files=[Path("-")])
    assert plan.to_stdout
    plan.write_json(Path("-"), {"a": 1})
    assert capfdbinary.readouterr().out == b'{\n  "a": 1\n}\n'
    assert listing(tmp_path) == []
    assert refused(inputs=[], files=[Path("-"), Path("-")]).startswith("-: standard output named")
    with pytest.raises(ValueError, match="standard output was not planned"):
        plan_outputs(inputs=[]).write(Path("-"), "x")


def test_writing_through_a_symlink_writes_its_target(tmp_path: Path) -> None:
    real = tmp_path / "real.json"
    real.write_text("old", encoding="utf-8")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    plan = plan_outputs(inputs=[], files=[link], force=True)
    plan.write(link, "new")
    assert link.is_symlink()  # the link is kept; the file it names is replaced
    assert real.read_text(encoding="utf-8") == "new"


# --- existing outputs ---------------------------------------------------------------------


def test_an_existing_output_is_refused_unless_forced(tmp_path: Path) -> None:
    path = tmp_path / "out.json"
    path.write_text("keep me", encoding="utf-8")
    with pytest.raises(OutputExistsError) as info:
        plan_outputs(inputs=[], files=[path])
    assert str(info.value) == f"{path}: exists already (use --force to overwrite)"
    assert path.read_text(encoding="utf-8") == "keep me"
    plan = plan_outputs(inputs=[], files=[path], force=True)
    plan.write(path, "new")
    assert path.read_text(encoding="utf-8") == "new"
    assert os.listdir(tmp_path) == ["out.json"]


def test_the_first_existing_output_is_named(tmp_path: Path) -> None:
    paths = [tmp_path / name for name in ("a", "b", "c")]
    paths[1].write_text("", encoding="utf-8")
    paths[2].write_text("", encoding="utf-8")
    assert (
        refused(inputs=[], files=paths) == f"{paths[1]}: exists already (use --force to overwrite)"
    )
    plan_outputs(inputs=[], files=paths, force=True)


@pytest.mark.parametrize("force", [False, True])
def test_what_is_not_a_regular_file_is_refused_even_with_force(tmp_path: Path, force: bool) -> None:
    folder = tmp_path / "folder"
    folder.mkdir()
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    blocker = tmp_path / "file"
    blocker.write_text("", encoding="utf-8")
    assert (
        refused(inputs=[], files=[folder], force=force) == f"{folder}: is a directory, not a file"
    )
    assert refused(inputs=[], files=[fifo], force=force) == (
        f"{fifo}: exists and is not a regular file (for standard output, give -)"
    )
    assert refused(inputs=[], files=[Path("/dev/null")], force=force).startswith(
        "/dev/null: exists and is not a regular file"
    )
    assert refused(inputs=[], files=[blocker / "out.txt"], force=force) == (
        f"{blocker / 'out.txt'}: cannot be created, {blocker} is not a directory"
    )
    assert refused(inputs=[], directories=[(blocker, ["a"])], force=force) == (
        f"{blocker}: exists and is not a directory"
    )


# --- inputs are never written -------------------------------------------------------------


@pytest.fixture
def log(tmp_path: Path) -> Path:
    """A CSV log directory and a params file beside it."""
    root = tmp_path / "run"
    root.mkdir()
    (root / "encoders.csv").write_text("t,left,right\n0,0,0\n", encoding="utf-8")
    (root / "fixes.csv").write_text("t,x,y,theta\n0,0,0,0\n", encoding="utf-8")
    (tmp_path / "robot.toml").write_text("[kinematics]\n", encoding="utf-8")
    return root


@contextlib.contextmanager
def unchanged(*roots: Path) -> Iterator[None]:
    """Assert that nothing below ``roots`` changes (names and bytes)."""

    def snapshot() -> dict[Path, bytes]:
        files = [p for root in roots for p in [root, *root.rglob("*")] if p.is_file()]
        return {p: p.read_bytes() for p in files}

    before = snapshot()
    yield
    assert snapshot() == before


@pytest.mark.parametrize("force", [False, True])
def test_an_input_is_never_an_output(log: Path, force: bool) -> None:
    params = log.parent / "robot.toml"
    inputs = [log, params]
    with unchanged(log.parent):
        for target in (log / "fixes.csv", log / "encoders.csv", params):
            message = refused(inputs=inputs, files=[target], force=force)
            assert message.startswith(f"{target}: ")
            assert "not even with --force" in message
        assert refused(inputs=inputs, files=[params], force=force) == (
            f"{params}: is an input of this command; odocov never writes its inputs, not even"
            " with --force"
        )
        assert refused(inputs=inputs, files=[log / "new.json"], force=force) == (
            f"{log / 'new.json'}: lies inside the input {log}; odocov never writes into its"
            " inputs, not even with --force"
        )
        assert refused(inputs=inputs, directories=[(log, ["report.json"])], force=force) == (
            f"{log}: is an input of this command; odocov never writes its inputs, not even with"
            " --force"
        )
        assert "lies inside the input" in refused(
            inputs=inputs, directories=[(log / "out", ["report.json"])], force=force
        )


def test_an_input_behind_a_symlink_or_a_hard_link_is_found(log: Path, tmp_path: Path) -> None:
    params = tmp_path / "robot.toml"
    (tmp_path / "alias").symlink_to(log)
    (tmp_path / "params-link.toml").symlink_to(params)
    os.link(params, tmp_path / "params-hard.toml")
    with unchanged(tmp_path):
        assert "lies inside the input" in refused(
            inputs=[log], files=[tmp_path / "alias" / "fixes.csv"], force=True
        )
        assert "lies inside the input" in refused(
            inputs=[tmp_path / "alias"], files=[log / "x.json"], force=True
        )
        assert "is an input" in refused(
            inputs=[params], files=[tmp_path / "params-link.toml"], force=True
        )
        assert "the same file under another name" in refused(
            inputs=[params], files=[tmp_path / "params-hard.toml"], force=True
        )


def test_a_loop_of_links_is_no_output_and_no_trouble_as_an_input(tmp_path: Path) -> None:
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    assert refused(inputs=[], files=[tmp_path / "a"]) == (
        f"{tmp_path / 'a'}: is a loop of symbolic links, not a place to write"
    )
    assert "loop of symbolic links" in refused(inputs=[], files=[tmp_path / "a" / "x.json"])
    # As an input (its reader refuses it): the outputs are checked all the same.
    plan_outputs(inputs=[tmp_path / "a"], files=[tmp_path / "v.json"])
    (tmp_path / "old.json").write_text("{}", encoding="utf-8")
    assert "exists already" in refused(inputs=[tmp_path / "a"], files=[tmp_path / "old.json"])


def test_outputs_beside_inputs_are_fine(log: Path, tmp_path: Path) -> None:
    plan = plan_outputs(
        inputs=[log, tmp_path / "robot.toml"],
        files=[tmp_path / "v.json"],
        directories=[(tmp_path / "report", ["report.html"])],
    )
    plan.write(tmp_path / "v.json", "{}")
    assert (tmp_path / "v.json").is_file()


# --- collisions ---------------------------------------------------------------------------


def test_an_output_named_twice_is_refused_before_any_work(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert refused(inputs=[], files=[tmp_path / "a.md", tmp_path / "a.md"]) == (
        f"{tmp_path / 'a.md'}: named twice as an output"
    )
    assert (
        refused(
            inputs=[],
            files=[out / "report.json"],
            directories=[(out, ["report.html", "report.json"])],
        )
        == f"{out / 'report.json'}: named twice as an output"
    )
    (tmp_path / "same").symlink_to(out, target_is_directory=False)
    assert (
        refused(inputs=[], files=[tmp_path / "same" / "x.xml"], directories=[(out, ["x.xml"])])
        == f"{out / 'x.xml'}: named twice as an output (also as {tmp_path / 'same' / 'x.xml'})"
    )
    assert listing(tmp_path) == ["same"]  # nothing written


# --- a directory written whole ------------------------------------------------------------

SIMULATE = "odocov simulate"


def new(path: Path) -> list[NewDirectory]:
    return [NewDirectory(path, "simulation.json", SIMULATE)]


def test_a_new_directory_is_built_beside_and_moved_in(tmp_path: Path) -> None:
    out = tmp_path / "out"
    plan = plan_outputs(inputs=[], new_directories=new(out))
    with plan.directory(out) as building:
        assert building.parent == tmp_path and building.name.startswith(".out.")
        (building / "run_000").mkdir()
        (building / "simulation.json").write_text("{}", encoding="utf-8")
        assert not out.exists()
    assert listing(tmp_path) == ["out", "out/run_000", "out/simulation.json"]


def test_a_failed_build_leaves_the_old_directory(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "simulation.json").write_text("old", encoding="utf-8")
    plan = plan_outputs(inputs=[], new_directories=new(out), force=True)
    for error in (RuntimeError("boom"), KeyboardInterrupt()):
        with pytest.raises(type(error)), plan.directory(out) as building:
            (building / "simulation.json").write_text("new", encoding="utf-8")
            raise error
        assert listing(tmp_path) == ["out", "out/simulation.json"]
        assert (out / "simulation.json").read_text(encoding="utf-8") == "old"
    with plan.directory(out) as building:
        (building / "simulation.json").write_text("new", encoding="utf-8")
    assert listing(tmp_path) == ["out", "out/simulation.json"]
    assert (out / "simulation.json").read_text(encoding="utf-8") == "new"


def test_a_new_directory_replaces_only_what_its_command_wrote(tmp_path: Path) -> None:
    out = tmp_path / "out"
    plan_outputs(inputs=[], new_directories=new(out))  # missing: fine
    out.mkdir()
    plan_outputs(inputs=[], new_directories=new(out))  # empty: fine
    (out / "mine.txt").write_text("keep me", encoding="utf-8")
    with pytest.raises(OutputExistsError) as info:
        plan_outputs(inputs=[], new_directories=new(out))
    assert str(info.value) == f"{out}: exists and is not empty (use --force to replace it)"
    assert refused(inputs=[], new_directories=new(out), force=True) == (
        f"{out}: holds files that odocov simulate did not write; not replacing it"
    )
    assert (out / "mine.txt").read_text(encoding="utf-8") == "keep me"


def test_a_new_directory_never_holds_or_lies_in_an_input(log: Path, tmp_path: Path) -> None:
    params = tmp_path / "robot.toml"
    (tmp_path / "simulation.json").write_text("{}", encoding="utf-8")  # as if simulate wrote it
    with unchanged(tmp_path):
        assert refused(inputs=[params], new_directories=new(tmp_path), force=True) == (
            f"{tmp_path}: holds the input {params}; odocov never replaces its inputs, not even"
            " with --force"
        )
        assert "lies inside the input" in refused(
            inputs=[log], new_directories=new(log / "sim"), force=True
        )


# --- all or nothing -----------------------------------------------------------------------


def test_a_write_that_fails_half_way_leaves_the_old_file(tmp_path: Path) -> None:
    """RLIMIT_FSIZE makes the write fail (EFBIG) after the first megabyte: a real failure."""
    path = tmp_path / "report.json"
    path.write_text("old report", encoding="utf-8")
    plan = plan_outputs(inputs=[], files=[path], force=True)
    limits = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, limits[1]))
        with pytest.raises(OdocovError) as info:
            plan.write(path, b"x" * (4 << 20))
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)
        signal.signal(signal.SIGXFSZ, handler)
    assert str(info.value) == f"{path}: cannot write (File too large)"
    assert path.read_text(encoding="utf-8") == "old report"
    assert listing(tmp_path) == ["report.json"]  # the temporary is removed


def test_a_writer_killed_half_way_leaves_the_old_file(tmp_path: Path) -> None:
    """The writer process is killed by SIGXFSZ in the middle of its write."""
    path = tmp_path / "report.json"
    path.write_text('{"old": "report"}\n', encoding="utf-8")
    script = textwrap.dedent(
        f"""
        import resource
        import signal
        from pathlib import Path
        from odocov.report.files import plan_outputs
        signal.signal(signal.SIGXFSZ, signal.SIG_DFL)  # Python ignores it by default
        path = Path({str(path)!r})
        plan = plan_outputs(inputs=[], files=[path], force=True)
        resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, resource.RLIM_INFINITY))
        plan.write(path, b"x" * (4 << 20))
        """
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, check=False)
    assert done.returncode == -signal.SIGXFSZ, done.stderr
    assert path.read_text(encoding="utf-8") == '{"old": "report"}\n'
    (partial,) = [p for p in tmp_path.iterdir() if p != path]  # what the killed writer left
    assert partial.name.startswith(".report.json.") and partial.name.endswith(".tmp")
    assert partial.stat().st_size == 1 << 20
    # The next run is not confused by it: refused as existing, or replaced with --force.
    with pytest.raises(OutputExistsError):
        plan_outputs(inputs=[], files=[path])
    plan_outputs(inputs=[], files=[path], force=True).write(path, "new\n")
    assert path.read_text(encoding="utf-8") == "new\n"
