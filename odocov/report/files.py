"""The outputs of every command: planned and checked before any work, written atomically.

A command names its inputs (logs, params file) and everything it will write, and
:func:`plan_outputs` refuses, before the command does any work:

- an output that is an input, or lies inside an input directory (symbolic links
  resolved), even with ``--force``: odocov never changes its inputs;
- two outputs that are the same file (``--json out/report.json --out out``);
- an output that exists already, unless ``force``; an existing directory, device or
  FIFO where a file goes (``-`` is standard output), or a file in the way of a
  directory;
- for a directory a command writes whole (``odocov simulate OUT``): one that is not
  empty without ``force``, one that holds files the command did not write (its
  marker file is missing), and one that holds an input.

The :class:`OutputPlan` it returns writes every file whole or not at all: into a
temporary file in the same directory, flushed to disk, then renamed over the target,
so that a reader (or a run killed half-way) never sees half a report and an old
report stays intact until the new one is complete. A directory written whole is
built beside its target and swapped in at the end. An exception, SIGINT or SIGTERM
(turned into exceptions by the CLI) removes the temporaries.
"""

from __future__ import annotations

import contextlib
import functools
import os
import secrets
import shutil
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from odocov.errors import OdocovError
from odocov.report.document import json_text

__all__ = [
    "STDOUT",
    "NewDirectory",
    "OutputError",
    "OutputExistsError",
    "OutputPlan",
    "plan_outputs",
]

#: The output path that means standard output (``--json -``).
STDOUT = Path("-")


class OutputError(OdocovError):
    """An output cannot be written: it is an input, named twice, or in the way of something."""


class OutputExistsError(OutputError):
    """An output file exists and overwriting it was not allowed (``--force``)."""


@dataclass(frozen=True)
class NewDirectory:
    """A directory a command writes whole, such as ``odocov simulate OUT``.

    Attributes:
        path: the directory, as given.
        marker: the file the command leaves in every such directory (e.g.
            ``simulation.json``); only a directory holding it is replaced, with force.
        writer: the command, for messages (e.g. ``odocov simulate``).
    """

    path: Path
    marker: str
    writer: str


def _is_stdout(path: Path) -> bool:
    return str(path) == "-"


def _inside(path: Path, root: Path) -> bool:
    """Whether ``path`` is ``root`` or lies below it (both resolved)."""
    return path == root or root in path.parents


def _temporary(target: Path) -> Path:
    return target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp")


class OutputPlan:
    """Checked outputs of one command (see :func:`plan_outputs`), and their writer."""

    def __init__(
        self,
        files: Mapping[Path, Path],
        directories: Mapping[Path, tuple[Path, bool]],
        stdout: bool,
    ) -> None:
        self._files = dict(files)
        self._directories = dict(directories)
        self._stdout = stdout

    @property
    def to_stdout(self) -> bool:
        """Whether an output goes to standard output (then nothing else may print there)."""
        return self._stdout

    def write(self, path: Path, data: str | bytes) -> None:
        """Write one planned output (text as UTF-8), creating its directory, all or nothing.

        Raises:
            ValueError: ``path`` was not planned.
            OdocovError: the file or its directory cannot be written.
        """
        payload = data.encode("utf-8") if isinstance(data, str) else data
        if _is_stdout(path):
            if not self._stdout:
                raise ValueError("standard output was not planned as an output")
            sys.stdout.flush()
            sys.stdout.buffer.write(payload)
            sys.stdout.buffer.flush()
            return
        try:
            target = self._files[path]
        except KeyError:
            raise ValueError(f"{path}: not a planned output") from None
        _write_atomically(path, target, payload)

    def write_json(self, path: Path, document: Mapping[str, Any]) -> None:
        """Write a JSON document (see :func:`odocov.report.document.json_text`)."""
        self.write(path, json_text(document))

    @contextlib.contextmanager
    def directory(self, path: Path) -> Iterator[Path]:
        """Build a planned :class:`NewDirectory`: yields a temporary directory to fill.

        When the block ends normally the temporary directory becomes ``path`` (an old
        one, which the plan allowed to replace, is removed); when it raises -- SIGINT
        and SIGTERM included -- the temporary directory is removed and ``path`` is as
        it was.

        Raises:
            ValueError: ``path`` was not planned as a new directory.
            OdocovError: the directory cannot be created.
        """
        try:
            target, replace = self._directories[path]
        except KeyError:
            raise ValueError(f"{path}: not a planned output directory") from None
        building = _temporary(target)
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            building.mkdir()
        except OSError as err:
            raise OdocovError(f"{path}: cannot create the directory ({err.strerror})") from err
        old: Path | None = None
        try:
            yield building
            if target.exists():
                if not replace and any(target.iterdir()):
                    raise OutputExistsError(f"{path}: was filled by someone else meanwhile")
                old = _temporary(target)
                os.rename(target, old)
            os.rename(building, target)
        except BaseException as err:
            if old is not None and not target.exists():  # stopped between the two renames
                os.rename(old, target)
            shutil.rmtree(building, ignore_errors=True)
            if isinstance(err, OSError):
                raise OdocovError(f"{path}: cannot write ({err.strerror or err})") from err
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _write_atomically(path: Path, target: Path, payload: bytes) -> None:
    """``payload`` into a temporary file beside ``target``, synced, then renamed over it."""
    temporary = _temporary(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with temporary.open("xb") as stream:  # "x": the usual permissions, never clobbers
            stream.write(payload)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, target)
    except BaseException as err:
        with contextlib.suppress(OSError):  # nothing to remove when the folder is not there
            temporary.unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise OdocovError(f"{path}: cannot write ({err.strerror or err})") from err
        raise


def _resolved(path: Path) -> Path:
    """The real path of an output; a loop of symbolic links is refused."""
    try:
        return path.resolve()
    except (RuntimeError, OSError) as err:  # RuntimeError: a loop, before Python 3.13
        raise OutputError(f"{path}: is a loop of symbolic links, not a place to write") from err


def _input_real(path: Path) -> Path:
    """The real path of an input, or where it is named for one that cannot be resolved (a
    loop of links: no output can be it; its reader says what is wrong with it)."""
    try:
        return path.resolve()
    except (RuntimeError, OSError):
        return Path(os.path.abspath(path))


class _Checker:
    """The rules of :func:`plan_outputs`, applied one output at a time."""

    def __init__(self, inputs: Iterable[Path], force: bool) -> None:
        self.force = force
        self._given = [p for p in inputs if not _is_stdout(p)]
        self.taken: dict[Path, Path] = {}  # resolved output -> as given

    @functools.cached_property
    def inputs(self) -> list[tuple[Path, Path]]:
        """(as given, resolved) of each input: resolved once an output is checked (a
        verify of 1000 logs without outputs resolves none of them)."""
        return [(p, _input_real(p)) for p in self._given]

    @functools.cached_property
    def input_ids(self) -> set[tuple[int, int]]:
        """(device, inode) of each input that exists."""
        ids = set()
        for _, real in self.inputs:
            with contextlib.suppress(OSError):
                st = real.stat()
                ids.add((st.st_dev, st.st_ino))
        return ids

    def not_an_input(self, path: Path, real: Path) -> None:
        for given, inp in self.inputs:
            if real == inp:
                alias = f" ({given})" if given != path else ""
                raise OutputError(
                    f"{path}: is an input of this command{alias}; odocov never writes its"
                    " inputs, not even with --force"
                )
            if _inside(real, inp):
                raise OutputError(
                    f"{path}: lies inside the input {given}; odocov never writes into its"
                    " inputs, not even with --force"
                )
        with contextlib.suppress(OSError):
            st = real.stat()
            if (st.st_dev, st.st_ino) in self.input_ids:
                raise OutputError(
                    f"{path}: is an input of this command (the same file under another name);"
                    " odocov never writes its inputs, not even with --force"
                )

    def once(self, path: Path, real: Path) -> None:
        if real in self.taken:
            other = self.taken[real]
            also = f" (also as {other})" if other != path else ""
            raise OutputError(f"{path}: named twice as an output{also}")
        self.taken[real] = path

    def creatable(self, path: Path, real: Path) -> None:
        """The nearest existing ancestor must be a directory."""
        for ancestor in real.parents:
            if ancestor.exists():
                if not ancestor.is_dir():
                    raise OutputError(f"{path}: cannot be created, {ancestor} is not a directory")
                return

    def file(self, path: Path) -> Path:
        real = _resolved(path)
        self.not_an_input(path, real)
        self.once(path, real)
        self.creatable(path, real)
        if real.is_dir():
            raise OutputError(f"{path}: is a directory, not a file")
        if real.exists() and not real.is_file():
            raise OutputError(
                f"{path}: exists and is not a regular file (for standard output, give -)"
            )
        if real.exists() and not self.force:
            raise OutputExistsError(f"{path}: exists already (use --force to overwrite)")
        return real

    def directory(self, path: Path) -> Path:
        real = _resolved(path)
        self.not_an_input(path, real)
        self.creatable(path, real)
        if real.exists() and not real.is_dir():
            raise OutputError(f"{path}: exists and is not a directory")
        return real

    def new_directory(self, new: NewDirectory) -> tuple[Path, bool]:
        real = self.directory(new.path)
        self.once(new.path, real)
        for given, inp in self.inputs:
            if _inside(inp, real):
                raise OutputError(
                    f"{new.path}: holds the input {given}; odocov never replaces its inputs,"
                    " not even with --force"
                )
        if not (real.exists() and any(real.iterdir())):
            return real, False
        if not self.force:
            raise OutputExistsError(
                f"{new.path}: exists and is not empty (use --force to replace it)"
            )
        if not (real / new.marker).is_file():
            raise OutputError(
                f"{new.path}: holds files that {new.writer} did not write; not replacing it"
            )
        return real, True


def plan_outputs(
    *,
    inputs: Iterable[Path],
    files: Iterable[Path | None] = (),
    directories: Iterable[tuple[Path | None, Iterable[str]]] = (),
    new_directories: Iterable[NewDirectory] = (),
    force: bool = False,
) -> OutputPlan:
    """Check every output of a command before it does any work (rules: module docstring).

    Args:
        inputs: the files and directories the command reads (logs, params file); a log
            found inside a directory lies inside it already.
        files: output files; None entries are skipped, ``-`` is standard output.
        directories: output directories filled with the named files (the directory may
            exist and hold other files); a None directory is skipped.
        new_directories: directories the command writes whole.
        force: allow replacing outputs that exist.

    Returns:
        The plan, whose :meth:`OutputPlan.write` and :meth:`OutputPlan.directory` write
        the outputs.

    Raises:
        OutputExistsError: an output exists and ``force`` is false.
        OutputError: an output is an input or lies inside one, is named twice, or is in
            the way of (or blocked by) something that is not a regular file.
    """
    check = _Checker(inputs, force)
    planned: dict[Path, Path] = {}
    stdout = False
    for path in files:
        if path is None:
            continue
        if _is_stdout(path):
            if stdout:
                raise OutputError("-: standard output named twice as an output")
            stdout = True
        else:
            planned[path] = check.file(path)
    for directory, names in directories:
        if directory is not None:
            check.directory(directory)
            for name in names:
                planned[directory / name] = check.file(directory / name)
    whole = {new.path: check.new_directory(new) for new in new_directories}
    return OutputPlan(planned, whole, stdout)
