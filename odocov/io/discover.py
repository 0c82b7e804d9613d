"""What a log is, which reader it needs, and the logs a command's arguments name.

The one rule for what a log is:

- a ``.mcap`` file (an MCAP of the ROS 2 profile);
- a ROS 1 ``.bag`` file;
- a ``.db3`` file (one sqlite3 storage file of a ROS 2 bag);
- a ROS 2 bag directory: it holds ``metadata.yaml``, or ``.db3`` files, or the parts
  of a split bag without ``metadata.yaml``, which rosbag2 names ``NAME_0.mcap``,
  ``NAME_1.mcap``, ... (one stem, numbered from 0 without gaps);
- a CSV log directory: it holds ``encoders.csv``.

A directory holding ``.mcap`` files named otherwise is not a log but a folder of
separate ``.mcap`` logs. A log is read from regular files: a FIFO, a device or a socket
(as the log, or as one of the files a reader of the log would open) is refused, with
its type named, before anything opens it -- reading it could block or never end.
:func:`log_kind` applies the rule, :func:`detect_kind` says in one line why a path is not
a log, and :func:`find_logs` expands the arguments of a command (logs, or directories
searched for logs) into logs.
"""

from __future__ import annotations

import enum
import errno
import os
import re
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

from odocov._files import file_kind
from odocov.errors import LogFormatError

__all__ = ["LogKind", "MissingLog", "detect_kind", "find_logs", "is_split_bag", "log_kind"]


class LogKind(enum.Enum):
    """The formats odocov reads."""

    CSV = "csv"
    MCAP = "mcap"
    ROS1 = "ros1"
    ROS2 = "ros2"


class MissingLog(NamedTuple):
    """A command argument that names no log: a missing path or a directory without logs.

    Attributes:
        path: the argument as given.
        message: one line saying what is wrong, naming the path.
    """

    path: Path
    message: str


#: Log files by suffix (compared in lower case).
_FILE_KINDS = {".mcap": LogKind.MCAP, ".bag": LogKind.ROS1, ".db3": LogKind.ROS2}

#: A part of a split rosbag2 bag: NAME_<index>.mcap.
_SPLIT_PART = re.compile(r"(?P<stem>.+)_(?P<index>\d+)\.mcap")

_NOT_A_LOG_DIRECTORY = (
    "not a log directory (expected encoders.csv + fixes.csv, or a ROS 2 bag with"
    " metadata.yaml / .db3 / .mcap files)"
)


#: The errors of ``stat`` that mean a path is not there (those ``Path.exists`` ignores).
_MISSING = frozenset((errno.ENOENT, errno.ENOTDIR, errno.EBADF, errno.ELOOP))


def _mode(path: Path) -> int | None:
    """``st_mode`` of ``path`` (links followed), None where it does not exist.

    One ``stat`` (which never blocks, not even on a FIFO) instead of one for each question
    asked of the path; other errors (no permission) are raised, as ``Path.exists`` raises them.
    """
    try:
        return os.stat(path).st_mode
    except OSError as err:
        if err.errno in _MISSING:
            return None
        raise


def missing(path: Path) -> str:
    """Why a path that does not exist (``os.stat`` fails) is no log, in a sentence."""
    try:
        os.stat(path)
    except OSError as err:
        if err.errno == errno.ELOOP:
            return f"{path}: a loop of symbolic links, not a log"
    if os.path.islink(path):
        try:
            return f"{path}: a symbolic link to nothing ({os.readlink(path)} does not exist)"
        except OSError:  # gone meanwhile
            pass
    return f"{path}: no such file or directory"


def _special(mode: int) -> str | None:
    """What a path of this ``st_mode`` is when neither a regular file nor a directory."""
    return None if stat.S_ISDIR(mode) else file_kind(mode)


def _read_by_reader(path: Path, kind: LogKind) -> list[tuple[Path, int]]:
    """The files a reader of this log opens (those that exist), with their ``st_mode``."""
    if kind is LogKind.CSV:
        members = [path / "encoders.csv", path / "fixes.csv"]
    elif path.is_dir():
        members = [path / "metadata.yaml", *sorted(path.glob("*.db3")), *_all_mcaps(path)]
    else:
        members = [path]
    modes = [(m, _mode(m)) for m in members]
    return [(m, mode) for m, mode in modes if mode is not None]


def _all_mcaps(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.mcap"))


def _mcap_files(directory: Path) -> list[Path]:
    """The ``.mcap`` files directly in a directory (as the bag reader globs them)."""
    return sorted(p for p in directory.glob("*.mcap") if p.is_file())


def is_split_bag(mcap_files: Sequence[Path]) -> bool:
    """Whether ``.mcap`` files are the parts of one split rosbag2 bag.

    rosbag2 names the storage files of a bag ``NAME_0.mcap``, ``NAME_1.mcap``, ...:
    true when every file follows that pattern with one ``NAME`` and the indices are
    0, 1, ..., n - 1 (a lone ``NAME_0.mcap`` is a bag of one part).
    """
    matches = [_SPLIT_PART.fullmatch(p.name) for p in mcap_files]
    if not matches or any(m is None for m in matches):
        return False
    stems = {m["stem"] for m in matches if m is not None}
    indices = sorted(int(m["index"]) for m in matches if m is not None)
    return len(stems) == 1 and indices == list(range(len(indices)))


def log_kind(path: Path) -> LogKind | None:
    """The kind of log ``path`` is, or None when it is not a log (or does not exist)."""
    return _kind(path, _mode(path))


def _kind(path: Path, mode: int | None) -> LogKind | None:
    """:func:`log_kind` of a path whose ``st_mode`` is known (None: it does not exist)."""
    if mode is None:
        return None
    if stat.S_ISREG(mode):
        return _FILE_KINDS.get(path.suffix.lower())
    if not stat.S_ISDIR(mode):
        return None
    if _mode(path / "encoders.csv") is not None:
        return LogKind.CSV
    if (
        (path / "metadata.yaml").is_file()
        or any(p.is_file() for p in path.glob("*.db3"))
        or is_split_bag(_mcap_files(path))
    ):
        return LogKind.ROS2
    return None


def detect_kind(path: str | Path) -> LogKind:
    """Which reader a path needs, judged from the path alone (the rule of this module).

    Raises:
        LogFormatError: the path does not exist or is not a log; a folder of separate
            ``.mcap`` logs is told so, with the file to name instead; the log, or a file
            its reader would open, is a FIFO, a device or a socket.
    """
    p = Path(path)
    mode = _mode(p)
    if mode is None:
        raise LogFormatError(missing(p))
    special = _special(mode)
    if special is not None:
        raise LogFormatError(
            f"{p}: is {special}, not a log (logs are regular files or directories)"
        )
    kind = _kind(p, mode)
    if kind is not None:
        for member, member_mode in _read_by_reader(p, kind):
            special = _special(member_mode)
            if special is not None:
                raise LogFormatError(
                    f"{member}: is {special}, not a regular file; refusing to read it (it could"
                    " block or never end)"
                )
        return kind
    if stat.S_ISDIR(mode):
        mcaps = _mcap_files(p)
        if len(mcaps) == 1:
            raise LogFormatError(
                f"{p}: not a log directory but a folder holding one .mcap log; name the file"
                f" ({mcaps[0]})"
            )
        if mcaps:
            raise LogFormatError(
                f"{p}: not a log directory but a folder of {len(mcaps)} separate .mcap logs"
                f" ({mcaps[0].name} ... {mcaps[-1].name}); name one of them, or give the folder"
                " to verify (the parts of a split ROS 2 bag are named NAME_0.mcap, NAME_1.mcap,"
                " ...)"
            )
        raise LogFormatError(f"{p}: {_NOT_A_LOG_DIRECTORY}")
    raise LogFormatError(
        f"{p}: unknown log format (expected a .mcap or .bag file, a ROS 2 bag directory,"
        " or a directory with encoders.csv)"
    )


def _search(directory: Path, real_directory: Path, seen: set[Path]) -> Iterator[tuple[Path, Path]]:
    """The logs below a directory that is not one, depth first in sorted order, each with
    its real path (``real_directory``: the directory's).

    Hidden entries are skipped, a log found is not descended into, and a directory
    met twice (a symlink loop, or two links to one folder) is searched once. Only a
    symbolic link is resolved: any other entry's real path is its name in the real
    directory (a thousand logs in a folder cost no thousand path resolutions).
    """
    try:
        with os.scandir(directory) as scan:
            entries = sorted(scan, key=lambda e: e.name)
    except OSError:
        return
    for entry in entries:
        if entry.name.startswith("."):
            continue
        child = directory / entry.name
        if _is_dir(entry):
            real = _real(child, entry, real_directory)
            if real in seen:
                continue
            seen.add(real)
            if _kind(child, stat.S_IFDIR) is not None:
                yield child, real
            else:
                yield from _search(child, real, seen)
        elif log_kind(child) is not None:
            yield child, _real(child, entry, real_directory)


def _is_dir(entry: os.DirEntry[str]) -> bool:
    """Whether an entry is a folder or a link to one (False for a link to nothing or to
    itself, as ``Path.is_dir`` says)."""
    try:
        return entry.is_dir()
    except OSError as err:
        if err.errno in _MISSING:
            return False
        raise


def _real(child: Path, entry: os.DirEntry[str], real_directory: Path) -> Path:
    """The real path of a folder or log met in a search (a link to itself is neither)."""
    return child.resolve() if entry.is_symlink() else real_directory / entry.name


def find_logs(paths: Sequence[Path]) -> list[Path | MissingLog]:
    """Expand command arguments into logs, in the order given.

    An argument that is a log (or any file: its reader says what is wrong with it)
    is kept; a directory that is not a log is searched recursively (see
    :func:`_search`). A log named twice, directly or through a search or a link, is
    kept once, at its first place.

    Returns:
        The logs, and in the place of an argument that is missing or a directory
        holding no log, a :class:`MissingLog`; the others are not lost.
    """
    found: list[Path | MissingLog] = []
    taken: set[Path] = set()

    def add(path: Path, real: Path) -> None:
        if real not in taken:
            taken.add(real)
            found.append(path)

    for path in paths:
        if not path.exists():
            found.append(MissingLog(path, missing(path)))
        elif path.is_dir() and log_kind(path) is None:
            top = path.resolve()
            inside = list(_search(path, top, {top}))
            if not inside:
                found.append(
                    MissingLog(
                        path,
                        f"{path}: no logs found in this directory (looked for directories"
                        " with encoders.csv, ROS 2 bags, .mcap and .bag files)",
                    )
                )
            for log, real in inside:
                add(log, real)
        else:
            add(path, path.resolve())
    return found
