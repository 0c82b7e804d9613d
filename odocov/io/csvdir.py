"""The CSV log directory: ``encoders.csv`` and ``fixes.csv``.

``encoders.csv``: ``t,left,right`` -- t in seconds, left/right cumulative counter
readings (or ticks per sample with ``CountsMode.DELTA``), whole numbers read as int64
(exact to 2**63). ``fixes.csv``: ``t,x,y`` and optionally ``theta`` (an empty cell: the
fix does not know its heading) and ``cov_xx,cov_xy,cov_xtheta,cov_yy,cov_ytheta,
cov_thetatheta`` (all six, or none; a row may leave all six empty, or only the three
theta terms where its theta is unknown). A directory without ``fixes.csv`` is a log
without fixes.

Columns are found by name in any order; other columns are ignored; spaces around
cells are allowed; ``#`` starts a comment (a whole line or the end of one); blank
lines are skipped. Exact duplicate rows (same time, same values) are dropped with a
note; the same time with different values is an error (:func:`odocov.log.dedupe`).
Errors name the file, the physical line (1 = the first line of the file) and the
column, in one line.

How a table is read: numpy's C parser (``np.loadtxt``) with typed columns does the work,
on ASCII text only. A file of plain rows (:data:`WHOLE_FILE_BYTES` or more, no comment,
no blank line) is given to it whole (:func:`_parse_file`); a longer one (above
:data:`WHOLE_FILE_MAX_BYTES`) whose columns are all wanted goes to pandas' C parser in
segments of whole lines, two at a time on worker threads (:func:`_parse_large`: it
parses bytes twice as fast as numpy), until a segment is refused; otherwise, and from
such a segment on, the bytes come in blocks of whole lines (:data:`BLOCK_BYTES`), so
memory stays near the size of the numbers (:func:`_parse_fast`). When numpy refuses a
block, or finds a value the format does not allow, the block is read again line by line
(:func:`_parse_lines`, the reference reader), which gives the exact message or the
values (e.g. empty cells where they are allowed). Only regular files are read: a FIFO, a
device or a directory in the place of a table is refused without waiting on it.
"""

from __future__ import annotations

import enum
import functools
import io
import math
import os
import re
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.typing as npt

from odocov._cpus import spare_cores
from odocov._files import file_kind
from odocov._heap import pad_heaps
from odocov.errors import LogFormatError
from odocov.io.options import CountsMode, ReadOptions
from odocov.io.spool import gather
from odocov.log import (
    CounterUnwrap,
    Duplicates,
    EncoderSamples,
    Fixes,
    IntArray,
    Log,
    OdometryTrack,
    PositionKind,
    Positions,
    SampleOrigin,
    WheelStream,
    dedupe,
    first_non_increasing,
    join_positions,
)

ENCODER_COLUMNS = ("t", "left", "right")
FIX_COLUMNS = ("t", "x", "y", "theta")
COV_COLUMNS = ("cov_xx", "cov_xy", "cov_xtheta", "cov_yy", "cov_ytheta", "cov_thetatheta")
#: The (i, j) covariance entry of each cov_* column.
COV_ENTRIES = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
#: The cov_* columns that involve theta (may be empty where theta is unknown).
THETA_COV_COLUMNS = ("cov_xtheta", "cov_ytheta", "cov_thetatheta")
_XY_COV = np.array([COV_COLUMNS.index(c) for c in COV_COLUMNS if c not in THETA_COV_COLUMNS])
_THETA_COV = np.array([COV_COLUMNS.index(c) for c in THETA_COV_COLUMNS])
#: The six cov_* columns into a row-major 3x3 matrix.
_SYMMETRIC = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5])
#: The variances among the six.
_DIAGONAL = np.array([COV_COLUMNS.index(c) for c in ("cov_xx", "cov_yy", "cov_thetatheta")])
#: 1 for the x-y terms among the six, 0 for those of theta.
_XY_ONLY = np.array([0.0 if c in THETA_COV_COLUMNS else 1.0 for c in COV_COLUMNS])

#: Bytes read and parsed at a time (whole lines).
BLOCK_BYTES = 1 << 23
#: Files from this size on are given to numpy by name when they are plain rows: it
#: parses them a third faster, after a start-up that costs more than that below.
WHOLE_FILE_BYTES = 1 << 20
#: Files up to this size are given to numpy whole when they are plain rows; longer ones
#: are read in pieces (:data:`LARGE_SEGMENT_BYTES`, :data:`BLOCK_BYTES`), so that memory
#: stays bounded however long the log.
WHOLE_FILE_MAX_BYTES = 1 << 26
#: Files above :data:`WHOLE_FILE_MAX_BYTES` are parsed by pandas' C parser in segments of
#: about this many bytes (whole lines) when they are plain rows, two at a time on worker
#: threads: it parses bytes about twice as fast as numpy, and its import (0.2 s) pays
#: from there. 1 MB is about 30 000 rows of ``t,left,right``; on a 10 M-row file 2 MB
#: segments took as long and 40-60 MB more memory at the peak (pandas' buffers), 512 kB
#: ones a fifth longer (each call's fixed costs).
LARGE_SEGMENT_BYTES = 1 << 20
#: Counters written with a decimal point or an exponent are exact only below this.
FLOAT_INTEGER_LIMIT = 2**53

FloatArray = npt.NDArray[np.float64]

_FLOAT = re.compile(rb"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")
_INTEGER = re.compile(rb"[+-]?\d+")
_BLANK = b" \t\r\n\v\f"
_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


class _Kind(enum.Enum):
    """What a column holds."""

    NUMBER = "number"  # float64, a finite number in every cell
    OPTIONAL = "optional"  # float64, a finite number or an empty cell (NaN)
    COUNT = "count"  # int64, a whole number in every cell


_DTYPES = {_Kind.NUMBER: np.float64, _Kind.OPTIONAL: np.float64, _Kind.COUNT: np.int64}


@dataclass(frozen=True, eq=False)  # the tables are constants: identity is enough, and cheap to hash
class _Column:
    name: str
    kind: _Kind
    required: bool = True


_ENCODER_TABLE = (
    _Column("t", _Kind.NUMBER),
    _Column("left", _Kind.COUNT),
    _Column("right", _Kind.COUNT),
)
_FIX_TABLE = (
    _Column("t", _Kind.NUMBER),
    _Column("x", _Kind.NUMBER),
    _Column("y", _Kind.NUMBER),
    _Column("theta", _Kind.OPTIONAL, required=False),
    *(_Column(name, _Kind.OPTIONAL, required=False) for name in COV_COLUMNS),
)


@dataclass(frozen=True)
class _Layout:
    """Where a table's wanted columns are: the header, and (file index, column) pairs."""

    path: Path
    header: tuple[str, ...]
    used: tuple[tuple[int, _Column], ...]  # in file order
    typed: np.dtype[np.void]  # the wanted columns as numpy parses them (counts as int64)
    floats: np.dtype[np.void]  # the same with every column as float64 (counts as ``12.0``)


@dataclass(frozen=True)
class _Block:
    """The values of one block of lines, and the physical line of each row."""

    values: dict[str, npt.NDArray[Any]]
    rows: int
    first_line: int
    lines: IntArray | None  # None: row i is on line first_line + i


def _block(
    values: dict[str, npt.NDArray[Any]], first_line: int, lines: IntArray | None, rows: int
) -> _Block:
    """A block, its line numbers dropped when no line was skipped."""
    if lines is not None and rows and lines[0] == first_line and lines[-1] == first_line + rows - 1:
        lines = None  # rows are increasing lines: first_line, first_line + 1, ...
    return _Block(values, rows, first_line, lines)


@dataclass(frozen=True)
class _Table:
    """A table's wanted columns (those present) and where each row came from."""

    header: tuple[str, ...]
    values: dict[str, npt.NDArray[Any]]
    positions: Positions


# --- files ----------------------------------------------------------------------------------


def _open_regular(path: Path) -> BinaryIO:
    """``path`` opened for reading, refused unless it is a regular file.

    The file is opened without blocking (a FIFO would otherwise wait for a writer)
    and checked on the open descriptor, so what is read is what was checked.
    """
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise LogFormatError(f"{path}: no such file (or a link to nothing)") from None
    except OSError as err:
        raise LogFormatError(f"{path}: cannot be opened ({err.strerror})") from err
    kind = file_kind(os.fstat(fd).st_mode)
    if kind is not None:
        os.close(fd)
        raise LogFormatError(f"{path}: is {kind}, not a regular file; a table must be a file")
    return os.fdopen(fd, "rb")


def _blocks(stream: BinaryIO) -> Iterator[bytes]:
    """The file in blocks of about :data:`BLOCK_BYTES`, each ending at a line end."""
    if os.fstat(stream.fileno()).st_size < BLOCK_BYTES:  # most logs: one read, no buffer
        yield stream.read()
        return
    while block := stream.read(BLOCK_BYTES):
        if not block.endswith(b"\n"):
            block += stream.readline()
        yield block


def _content(line: bytes) -> bytes:
    """A line without its comment; empty when nothing but blanks remain."""
    content = line.split(b"#", 1)[0]
    return content if content.strip(_BLANK) else b""


#: From this many bytes on, line ends are counted by numpy: 2.7x as fast as
#: ``bytes.count`` on a segment of 1 MB, and without holding the GIL that a long file's
#: parsing and propagation threads share; below it ``bytes.count`` has no call to pay.
_NUMPY_COUNT_BYTES = 1 << 13


def _line_ends(data: bytes) -> int:
    """How many line ends (``\\n``) ``data`` holds."""
    if len(data) < _NUMPY_COUNT_BYTES:
        return data.count(b"\n")
    return int(np.count_nonzero(np.frombuffer(data, dtype=np.uint8) == ord("\n")))


def _count_lines(data: bytes) -> int:
    """Physical lines in ``data`` (the last may lack its line end)."""
    return _line_ends(data) + (0 if not data or data.endswith(b"\n") else 1)


# --- header ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Header:
    """A table's header and where its rows begin."""

    layout: _Layout
    rest: bytes  # the rest of the block that holds the header line
    first_line: int  # the line ``rest`` begins on
    offset: int  # the byte in the file ``rest`` begins at
    ascii: bool  # whether the lines up to the header's end are ASCII


def _header(path: Path, blocks: Iterator[bytes], table: Sequence[_Column]) -> _Header:
    """The header: the first line that is not blank or a comment."""
    expected = ",".join(c.name for c in table if c.required)
    line_no = 1
    before = 0  # bytes of the blocks before this one
    ascii = True
    for block in blocks:
        start = 0
        while start < len(block):
            end = block.find(b"\n", start)
            end = len(block) if end < 0 else end
            content = _content(block[start:end])
            start = end + 1
            if content:
                stop = min(start, len(block))
                return _Header(
                    _layout(path, content, table, expected),
                    block[stop:],
                    line_no + 1,
                    before + stop,
                    ascii and block[:stop].isascii(),
                )
            line_no += 1
        before += len(block)
        ascii &= block.isascii()
    raise LogFormatError(f"{path}: empty file (expected a header {expected})")


def _layout(path: Path, content: bytes, table: Sequence[_Column], expected: str) -> _Layout:
    if b"\r" in content.rstrip(b"\r"):
        raise LogFormatError(
            f"{path}: the header line holds a carriage return; lines that end in CR alone are"
            " not read (end them in LF or CR LF)"
        )
    text = content.decode("utf-8", errors="replace").removeprefix("\ufeff")
    names = tuple(name.strip(" \t\r").strip('"') for name in text.split(","))
    shown = ",".join(names)
    if len(set(names)) < len(names):  # a name twice (or two empty names): which?
        for name in names:
            if name and names.count(name) > 1:
                raise LogFormatError(f"{path}: column {name!r} appears twice (header is {shown})")
    missing = [c.name for c in table if c.required and c.name not in names]
    if missing:
        raise LogFormatError(
            f"{path}: missing column {missing[0]!r} (header is {shown}; expected {expected})"
        )
    return _Layout(path, names, *_columns(names, tuple(table)))


@functools.lru_cache(maxsize=64)
def _columns(
    names: tuple[str, ...], table: tuple[_Column, ...]
) -> tuple[tuple[tuple[int, _Column], ...], np.dtype[np.void], np.dtype[np.void]]:
    """The wanted columns of a header in file order, and the dtypes numpy parses them into.

    Cached: a set of logs written by one tool repeats one header.
    """
    wanted = {c.name: c for c in table}
    used = tuple((i, wanted[name]) for i, name in enumerate(names) if name in wanted)
    typed = np.dtype([(c.name, _DTYPES[c.kind]) for _, c in used])
    return used, typed, np.dtype([(c.name, np.float64) for _, c in used])


# --- the reference reader: line by line ----------------------------------------------------


def _bad_cell(
    layout: _Layout, line: int, column: _Column, text: bytes, what: str
) -> LogFormatError:
    shown = text.decode("utf-8", errors="backslashreplace")
    return LogFormatError(f"{layout.path}: line {line}, column {column.name!r}: {shown!r} {what}")


def _cell(layout: _Layout, line: int, column: _Column, text: bytes) -> float | int:
    """One cell's value, or the error that names it."""
    if column.kind is _Kind.COUNT:
        if _INTEGER.fullmatch(text):
            value = int(text)
            if _INT64_MIN <= value <= _INT64_MAX:
                return value
            raise _bad_cell(
                layout, line, column, text, "does not fit a 64-bit counter (beyond ±2^63)"
            )
        if not (_FLOAT.fullmatch(text) and math.isfinite(number := float(text))):
            raise _bad_cell(layout, line, column, text, "is not a whole count (an integer)")
        if number != math.floor(number):
            raise _bad_cell(
                layout, line, column, text, "is not a whole count (counters count whole steps)"
            )
        if abs(number) >= FLOAT_INTEGER_LIMIT:
            raise _bad_cell(
                layout,
                line,
                column,
                text,
                "is not exact as a decimal or exponent beyond 2^53: write counter values as"
                " whole numbers (digits only)",
            )
        return int(number)
    if column.kind is _Kind.OPTIONAL and not text:
        return math.nan
    if _FLOAT.fullmatch(text) and math.isfinite(number := float(text)):
        return number
    raise _bad_cell(layout, line, column, text, "is not a finite number")


def _parse_lines(layout: _Layout, block: bytes, first_line: int) -> _Block:
    """Parse ``block`` line by line: the values, or the error naming line and column."""
    width = len(layout.header)
    cells: list[list[float | int]] = [[] for _ in layout.used]
    lines: list[int] = []
    for offset, raw in enumerate(block.split(b"\n")):
        content = _content(raw)
        if not content:
            continue
        line = first_line + offset
        fields = content.split(b",")
        if len(fields) != width:
            raise LogFormatError(
                f"{layout.path}: line {line}: {len(fields)} fields, but the header has {width}"
                f" ({','.join(layout.header)})"
            )
        for column_cells, (index, column) in zip(cells, layout.used, strict=True):
            column_cells.append(_cell(layout, line, column, fields[index].strip(_BLANK)))
        lines.append(line)
    values = {
        column.name: np.array(v, dtype=np.int64 if column.kind is _Kind.COUNT else np.float64)
        for v, (_, column) in zip(cells, layout.used, strict=True)
    }
    return _block(values, first_line, np.array(lines, dtype=np.int64), len(lines))


# --- the fast path: numpy's parser -----------------------------------------------------------


def _data_lines(block: bytes, first_line: int) -> tuple[bytes, IntArray]:
    """The block without comments and blank lines, and the physical line of each row."""
    kept: list[bytes] = []
    lines: list[int] = []
    for offset, raw in enumerate(block.split(b"\n")):
        content = _content(raw)
        if content:
            kept.append(content)
            lines.append(first_line + offset)
    return b"\n".join(kept) + b"\n", np.array(lines, dtype=np.int64)


def _loadtxt(
    layout: _Layout, source: bytes | str, counts_as_integers: bool, skiprows: int = 0
) -> npt.NDArray[Any] | None:
    """The wanted columns as a structured array, or None if numpy refuses them.

    ``source`` is the bytes of data lines, or the name of a file to read after its
    first ``skiprows`` lines (numpy reads a named file in large pieces, a file object
    line by line: a third faster).
    """
    dtype = layout.typed if counts_as_integers else layout.floats
    if isinstance(source, bytes) and (not source or source.isspace()):
        return np.zeros(0, dtype=dtype)
    every_column = len(layout.used) == len(layout.header)  # then numpy checks the field count
    try:
        rows: npt.NDArray[Any] = np.loadtxt(
            io.BytesIO(source) if isinstance(source, bytes) else source,
            delimiter=",",
            dtype=dtype,
            comments=None,
            skiprows=skiprows,
            usecols=None if every_column else [index for index, _ in layout.used],
            ndmin=1,
            encoding="utf-8",
            quotechar=None,
        )
    except ValueError:  # UnicodeDecodeError too
        return None
    return rows


def _fields_per_line_ok(data: bytes, width: int, rows: int) -> bool:
    """Whether every line of ``data`` (rows only, no blank line) has ``width`` fields."""
    if rows == 0:
        return True
    buffer = np.frombuffer(data, dtype=np.uint8)
    ends = np.flatnonzero(buffer == ord("\n"))
    if ends.shape[0] < rows:  # the last row has no line end
        ends = np.append(ends, buffer.shape[0])
    commas = np.searchsorted(np.flatnonzero(buffer == ord(",")), ends)
    return bool(np.all(np.diff(commas, prepend=0) == width - 1))


def _numbers(
    layout: _Layout, source: bytes | str, skiprows: int = 0
) -> dict[str, npt.NDArray[Any]] | None:
    """The wanted columns of ``source`` (see :func:`_loadtxt`) as numpy parses and checks them.

    None when numpy refuses a cell or a value is one the format does not allow (inf,
    nan, a fractional count): then the line reader says where.
    """
    rows = _loadtxt(layout, source, counts_as_integers=True, skiprows=skiprows)
    counts_as_floats = rows is None
    if rows is None:  # maybe counters written as 12.0
        rows = _loadtxt(layout, source, counts_as_integers=False, skiprows=skiprows)
        if rows is None:
            return None
    if rows.dtype == layout.floats:  # floats only: one test for all
        finite = bool(np.isfinite(rows.view(np.float64)).all())
    else:
        floats = (c.name for _, c in layout.used if c.kind is not _Kind.COUNT)
        finite = all(bool(np.isfinite(rows[name]).all()) for name in floats)
    if not finite:
        return None  # inf, nan (not an empty cell either)
    values: dict[str, npt.NDArray[Any]] = {c.name: rows[c.name] for _, c in layout.used}
    if counts_as_floats:
        for name in (c.name for _, c in layout.used if c.kind is _Kind.COUNT):
            counts = _whole(values[name])
            if counts is None:
                return None
            values[name] = counts
    return values


def _whole(cells: FloatArray) -> IntArray | None:
    """Counts parsed as floats (``12.0``) as int64; None unless every one is a whole number
    below 2^53 (beyond it a decimal is not exact)."""
    if not np.all((cells == np.floor(cells)) & (np.abs(cells) < FLOAT_INTEGER_LIMIT)):
        return None
    return cells.astype(np.int64)


def _checked(
    layout: _Layout, values: dict[str, npt.NDArray[Any]]
) -> dict[str, npt.NDArray[Any]] | None:
    """Columns parsed with their types inferred as the format allows them, or None.

    Numbers must be finite float64 (or int64, a column of whole numbers: converted, as
    the line reader rounds them); counts int64, or float64 that :func:`_whole` takes.
    """
    checked: dict[str, npt.NDArray[Any]] = {}
    for _, column in layout.used:
        cells = values[column.name]
        if column.kind is not _Kind.COUNT:
            if cells.dtype == np.int64:
                cells = cells.astype(np.float64)
            elif cells.dtype != np.float64 or not np.isfinite(cells).all():
                return None
        elif cells.dtype == np.float64:
            counts = _whole(cells)
            if counts is None:
                return None
            cells = counts
        elif cells.dtype != np.int64:
            return None
        checked[column.name] = cells
    return checked


def _rows(values: dict[str, npt.NDArray[Any]]) -> int:
    return int(next(iter(values.values())).shape[0])


def _parse_fast(layout: _Layout, block: bytes, first_line: int, count: int) -> _Block | None:
    """Parse ``block`` (``count`` lines) with numpy; None when it needs :func:`_parse_lines`."""
    if not block.isascii():
        return None  # numpy 2.4's parser can crash on some characters: only ASCII goes in
    data, lines = block, None
    if b"#" in block:
        data, lines = _data_lines(block, first_line)
    values = _numbers(layout, data)
    if values is None and lines is None:  # maybe a blank line of spaces
        data, lines = _data_lines(block, first_line)
        values = _numbers(layout, data)
    if values is None:
        return None
    n = _rows(values)
    if lines is None and n != count:  # numpy skipped blank lines
        data, lines = _data_lines(block, first_line)
    if lines is not None and lines.shape[0] != n:
        return None
    if len(layout.used) != len(layout.header) and not _fields_per_line_ok(
        data, len(layout.header), n
    ):
        return None
    return _block(values, first_line, lines, n)


#: Where a file open on descriptor N can be opened again by name (Linux).
_REOPEN = "/proc/self/fd"


def _parse_file(
    layout: _Layout, stream: BinaryIO, blocks: Iterator[bytes], first_line: int
) -> _Block | None:
    """Parse the rest of the file at once with numpy when it is plain rows, else None.

    Plain: ASCII, no ``#``, no blank line, every line with the header's fields (the
    last is checked by the row count numpy gives). ``blocks`` are the rest's bytes: they are
    only scanned, and numpy reads the file again through ``/proc/self/fd`` (the file
    that was checked, not whatever the path names now).
    """
    if not os.path.isdir(_REOPEN):
        return None
    lines = 0
    width = len(layout.header)
    for block in blocks:
        if b"#" in block or not block.isascii():
            return None
        count = _count_lines(block)
        if len(layout.used) != width and not _fields_per_line_ok(block, width, count):
            return None
        lines += count
    if lines == 0:
        return None
    values = _numbers(layout, f"{_REOPEN}/{stream.fileno()}", skiprows=first_line - 1)
    if values is None or _rows(values) != lines:  # numpy skips blank lines
        return None
    return _Block(values, lines, first_line, None)


def _large_plain(layout: _Layout, header: _Header, size: int) -> bool:
    """Whether a file goes to :func:`_parse_large`: longer than :data:`WHOLE_FILE_MAX_BYTES`,
    ASCII up to its header, and every column wanted."""
    return size > WHOLE_FILE_MAX_BYTES and header.ascii and len(layout.used) == len(layout.header)


def _segments(stream: BinaryIO, offset: int) -> Iterator[tuple[int, bytes]]:
    """The file from byte ``offset`` on in pieces of whole lines, about
    :data:`LARGE_SEGMENT_BYTES` each (the last one as the file ends), with the byte each
    begins at."""
    stream.seek(offset)
    rest = b""
    while data := stream.read(LARGE_SEGMENT_BYTES):
        data = rest + data if rest else data
        cut = data.rfind(b"\n") + 1
        if cut:
            yield offset, data[:cut]
            offset += cut
        rest = data[cut:]
    if rest:
        yield offset, rest


def _parse_segment(layout: _Layout, data: bytes) -> dict[str, npt.NDArray[Any]] | None:
    """One segment's rows parsed by pandas and checked, or None where the format does
    not allow them as pandas reads them (then the block reader reads them)."""
    import csv

    import pandas as pd  # (0.2 s to import: only for files this long)

    first_end = data.find(b"\n")
    if data.count(b",", 0, len(data) if first_end < 0 else first_end) != len(layout.header) - 1:
        # pandas would drop the extra fields of a first row without an error (it takes
        # them for an index); a later row with another count is an error, one with fewer
        # leaves an empty cell, which the value checks refuse.
        return None
    try:
        frame = pd.read_csv(  # no dtype: pandas parses a float column twice as fast unasked
            io.BytesIO(data),
            header=None,
            names=[c.name for _, c in layout.used],
            engine="c",
            lineterminator="\n",
            quoting=csv.QUOTE_NONE,
            index_col=False,
            skip_blank_lines=False,
            keep_default_na=False,
            na_values=[""],
        )
    except (ValueError, OverflowError):  # pandas' ParserError is a ValueError
        return None
    values = _checked(layout, {name: frame[name].to_numpy() for name in frame.columns})
    lines = _count_lines(data)
    return values if values is not None and _rows(values) == lines else None


def _parse_large(
    layout: _Layout, stream: BinaryIO, offset: int, first_line: int
) -> Iterator[_Block | int]:
    """The rows from byte ``offset`` (line ``first_line``) on, parsed by pandas in
    segments of whole lines on worker threads, in order.

    Every wanted column must be every column of the file (then a row with another number
    of fields is an error of the parser or an empty cell). Yields the byte it begins at,
    and stops, at the first segment pandas refuses or whose values the format does not
    allow (a comment, a blank line, a bad cell, a count written as a decimal beyond
    2^53): the rest of the file from there is then the block reader's. The counts are typed
    by pandas (int64 when every cell is whole digits) and checked as numpy's are. Two
    segments are parsed at once where two processors are there (pandas' tokenizer lets go
    of the GIL), a few ahead of the one handed on, so memory stays bounded.
    """
    from concurrent.futures import Future, ThreadPoolExecutor

    workers = min(2, spare_cores())
    pad_heaps()
    ahead = ThreadPoolExecutor(workers, thread_name_prefix="odocov-csv")
    waiting: deque[tuple[int, Future[dict[str, npt.NDArray[Any]] | None]]] = deque()
    segments = _segments(stream, offset)
    line = first_line
    try:
        while True:
            while len(waiting) < 2 * workers and (segment := next(segments, None)) is not None:
                start, data = segment
                waiting.append((start, ahead.submit(_parse_segment, layout, data)))
            if not waiting:
                return
            start, parsing = waiting.popleft()
            values = parsing.result()
            if values is None:
                yield start
                return
            rows = _rows(values)
            yield _Block(values, rows, line, None)
            line += rows
    finally:
        ahead.shutdown(cancel_futures=True)


# --- tables ---------------------------------------------------------------------------------


def _positions(block: _Block) -> Positions:
    """Where every row of a block sits: an offset while no line is skipped."""
    return Positions(PositionKind.LINE, block.first_line, block.lines)


def _table_blocks(path: Path, table: Sequence[_Column]) -> Iterator[tuple[_Layout, _Block]]:
    """A table's wanted columns block by block (and its layout), checking every cell.

    Raises:
        LogFormatError: a malformed header or cell (naming the line), or no data rows.
    """
    rows = 0
    with _open_regular(path) as stream:
        blocks = _blocks(stream)
        header = _header(path, blocks, table)
        layout, line = header.layout, header.first_line
        whole = None
        size = os.fstat(stream.fileno()).st_size
        if WHOLE_FILE_BYTES <= size <= WHOLE_FILE_MAX_BYTES and header.ascii:
            whole = _parse_file(layout, stream, _chain(header.rest, blocks), line)
        resume: int | None = header.offset  # where the block reader starts, if it must
        if whole is not None:
            rows, resume = whole.rows, None
            yield layout, whole
        elif _large_plain(layout, header, size):
            resume = None
            for segment in _parse_large(layout, stream, header.offset, line):
                if isinstance(segment, int):  # the block reader goes on from this byte
                    resume = segment
                    break
                rows += segment.rows
                line += segment.rows
                yield layout, segment
        if resume is not None:  # block by block: comments, blank lines, or a bad cell to find
            stream.seek(resume)
            for block in _blocks(stream):
                count = _count_lines(block)
                parsed = _parse_fast(layout, block, line, count) or _parse_lines(
                    layout, block, line
                )
                rows += parsed.rows
                yield layout, parsed
                line += count
    if rows == 0:
        raise LogFormatError(f"{path}: no data rows after the header")


def _read_table(path: Path, table: Sequence[_Column]) -> _Table:
    """Read a table's wanted columns (those its header has) whole, checking every cell."""
    parsed = list(_table_blocks(path, table))
    layout = parsed[0][0]
    blocks = [block for _, block in parsed]
    positions = join_positions([_positions(b) for b in blocks], [b.rows for b in blocks])
    if len(blocks) == 1:
        return _Table(layout.header, blocks[0].values, positions)
    values: dict[str, npt.NDArray[Any]] = {}
    for _, column in layout.used:  # a block's numbers go once all its columns are taken
        values[column.name] = np.concatenate([b.values.pop(column.name) for b in blocks])
    return _Table(layout.header, values, positions)


def _chain(first: bytes, rest: Iterator[bytes]) -> Iterator[bytes]:
    if first:
        yield first
    yield from rest


def _check_increasing(
    path: Path, t: FloatArray, positions: Positions, before: tuple[float, str] | None = None
) -> None:
    """Refuse a time that does not increase (``before``: the time and line of the row
    before the block)."""
    times = t if before is None else np.concatenate(([before[0]], t))
    bad = first_non_increasing(times)
    if bad is None:
        return
    shift = 0 if before is None else 1

    def name(i: int) -> str:
        return positions.name(i - shift) if i >= shift or before is None else before[1]

    raise LogFormatError(
        f"{path}: {name(bad)}, column 't': time {float(times[bad])!r} s does not"
        f" increase ({name(bad - 1)} has {float(times[bad - 1])!r} s)"
    )


def _dedupe(
    path: Path, table: _Table, columns: Sequence[str]
) -> tuple[dict[str, npt.NDArray[Any]], Positions, list[str]]:
    """Exact duplicate rows dropped (with a note), conflicting ones refused."""
    values = table.values
    keep, note = dedupe(
        values["t"],
        [values[c] for c in columns if c in values],
        source=str(path),
        positions=table.positions,
        what="rows",
    )
    if note is None:
        return values, table.positions, []
    return {k: v[keep] for k, v in values.items()}, table.positions.kept(keep), [note]


# --- encoders.csv ---------------------------------------------------------------------------


def _check_register(
    path: Path, column: str, values: IntArray, positions: Positions, bits: int
) -> None:
    """Every reading of a ``bits``-wide register lies in [-2^(bits-1), 2^bits)."""
    if bits >= 64:
        return
    outside = np.flatnonzero((values < -(2 ** (bits - 1))) | (values >= 2**bits))
    if outside.size:
        i = int(outside[0])
        raise LogFormatError(
            f"{path}: {positions.name(i)}, column {column!r}: {int(values[i])} does not fit a"
            f" {bits}-bit counter register (--counter-bits {bits})"
        )


class _Counter:
    """One counter column read block by block: a register unwrapped, ticks summed."""

    def __init__(self, path: Path, column: str, options: ReadOptions) -> None:
        self.path, self.column = path, column
        self.bits = options.counter_bits
        self.delta = options.counts is CountsMode.DELTA
        self._unwrap = None if self.bits is None else CounterUnwrap(self.bits)
        self._sum = np.zeros(1, dtype=np.int64)  # ticks summed so far, in int64 and float
        self._float_sum = 0.0
        self._bound = 0.0  # the largest tick so far
        self._ticks = 0

    def counts(self, values: IntArray, positions: Positions) -> IntArray:
        """The cumulative counts of the next block of values."""
        counts = values
        if self.bits is not None and self._unwrap is not None:
            _check_register(self.path, self.column, counts, positions, self.bits)
            counts = self._unwrap.counts(counts)
        if self.delta:
            # Ticks since the previous sample: the first row's ticks happened before t[0].
            counts = self._summed(counts, positions)
        return counts

    def _summed(self, ticks: IntArray, positions: Positions) -> IntArray:
        """Cumulative counts of ticks per sample, refused where the sum would pass ±2^63."""
        if ticks.shape[0] == 0:
            return ticks
        floats = ticks.astype(np.float64)
        self._bound = max(self._bound, float(np.max(np.abs(floats))))
        self._ticks += ticks.shape[0]
        sums = np.cumsum(np.concatenate(([self._float_sum], floats)))[1:]
        self._float_sum = float(sums[-1])
        if self._bound * self._ticks >= 2.0**62:  # the sum might overflow: look
            over = np.flatnonzero(np.abs(sums) >= 2.0**63)
            if over.size:
                raise LogFormatError(
                    f"{self.path}: {positions.name(int(over[0]))}, column {self.column!r}: the"
                    " ticks summed pass the 64-bit range"
                )
        summed: IntArray = self._sum + np.cumsum(ticks)
        self._sum = summed[-1:]
        return summed


def _encoder_blocks(path: Path, options: ReadOptions, notes: list[str]) -> Iterator[EncoderSamples]:
    """``encoders.csv`` block by block, in cumulative counts: duplicates dropped, time
    increasing, registers unwrapped and ticks summed across the blocks (notes at the end)."""
    duplicates = Duplicates(str(path), "rows")
    before: tuple[float, str] | None = None  # the last row's time and line
    counters = {c: _Counter(path, c, options) for c in ("left", "right")}
    for _, block in _table_blocks(path, _ENCODER_TABLE):
        values, positions = block.values, _positions(block)
        keep = duplicates.keep(values["t"], [values["left"], values["right"]], positions)
        if not keep.all():
            values = {k: v[keep] for k, v in values.items()}
            positions = positions.kept(keep)
        t = values["t"]
        _check_increasing(path, t, positions, before)
        if t.shape[0]:
            before = (float(t[-1]), positions.name(t.shape[0] - 1))
        left, right = (counters[c].counts(values[c], positions) for c in ("left", "right"))
        yield EncoderSamples(t, left, right, origin=_origin(path, options, positions))
    if duplicates.note is not None:
        notes.append(duplicates.note)


def _origin(path: Path, options: ReadOptions, positions: Positions) -> SampleOrigin:
    return SampleOrigin(
        source=path.name,
        positions=positions,
        deltas_summed=options.counts is CountsMode.DELTA,
        counts_given=options.counts is not None,
        counter_bits=options.counter_bits,
        max_wheel_speed_mps=options.max_wheel_speed_mps,
    )


def read_encoders(
    path: Path, options: ReadOptions
) -> tuple[EncoderSamples | WheelStream, list[str]]:
    """Read ``encoders.csv`` into cumulative counts (unwrapped, ticks summed), with notes.

    A long file is read block by block and its counts are a
    :class:`~odocov.log.WheelStream` (:func:`odocov.io.spool.gather`).

    Raises:
        LogFormatError: the file is not a table of encoder samples (the message names
            the line and the column).
    """
    notes: list[str] = []
    readings = 0

    def blocks() -> Iterator[EncoderSamples]:
        nonlocal readings
        readings += 1  # read again only where no spool file can be written: notes once
        return _encoder_blocks(path, options, notes if readings == 1 else [])

    wheels = gather(blocks, _origin(path, options, Positions(PositionKind.LINE)))
    if isinstance(wheels, OdometryTrack):  # cannot be: the blocks are encoder samples
        raise TypeError("encoders.csv holds counts")
    return wheels, notes


# --- fixes.csv ------------------------------------------------------------------------------


def _fix_covariance(
    path: Path,
    values: dict[str, FloatArray],
    known_theta: npt.NDArray[np.bool_],
    positions: Positions,
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """(M, 3, 3) covariances (zeros where none) and (M,) where one was given."""
    n = known_theta.shape[0]
    if "cov_xx" not in values:
        return np.zeros((n, 3, 3)), np.zeros(n, dtype=bool)
    cells = np.stack([values[name] for name in COV_COLUMNS], axis=1)  # (M, 6), NaN: empty
    filled = ~np.isnan(cells)
    if filled.all() and known_theta.all():  # the common case: every cell given
        given = np.ones(n, dtype=bool)
    else:
        xy, th = filled[:, _XY_COV], filled[:, _THETA_COV]
        given = xy.all(axis=1) & (th.all(axis=1) | ~known_theta)
        empty = ~xy.any(axis=1) & (~th.any(axis=1) | ~known_theta)
        partial = np.flatnonzero(~given & ~empty)
        if partial.size:
            raise LogFormatError(
                f"{path}: {positions.name(int(partial[0]))}: covariance given in part only"
                " (fill all six cov_ cells of a row, or leave all six empty; the three theta"
                " cells may stay empty where theta is)"
            )
        cells[~(given[:, None] & filled)] = 0.0
        cells[~known_theta] *= _XY_ONLY  # the theta terms of a fix without theta
    cov = cells[:, _SYMMETRIC].reshape(n, 3, 3)
    has_cov = given & cells.any(axis=1)
    # Diagonally dominant with a non-negative diagonal is positive semi-definite
    # (Gershgorin); only the other rows need their eigenvalues.
    diagonal = cells[:, _DIAGONAL]
    dominant = np.all(diagonal >= np.abs(cov).sum(axis=2) - diagonal, axis=1)
    doubtful = np.flatnonzero(has_cov & ~dominant)
    if doubtful.size:
        smallest = np.linalg.eigvalsh(cov[doubtful])[:, 0]
        scale = np.max(np.abs(cells[doubtful]), axis=1)
        bad = np.flatnonzero(smallest < -1e-9 * scale)
        if bad.size:
            row = int(doubtful[bad[0]])
            raise LogFormatError(
                f"{path}: {positions.name(row)}: the covariance is not positive semi-definite"
            )
    return cov, has_cov


def read_fixes(path: Path) -> tuple[Fixes, list[str]]:
    """Read ``fixes.csv`` (theta and the covariance columns optional), with notes.

    Raises:
        LogFormatError: the file is not a table of fixes (the message names the line
            and the column).
    """
    table = _read_table(path, _FIX_TABLE)
    present = [c for c in COV_COLUMNS if c in table.values]
    if present and len(present) != len(COV_COLUMNS):
        absent = next(c for c in COV_COLUMNS if c not in table.values)
        raise LogFormatError(
            f"{path}: missing column {absent!r} (give all six covariance columns or none)"
        )
    values, positions, notes = _dedupe(path, table, ("x", "y", "theta", *COV_COLUMNS))
    t = values["t"]
    _check_increasing(path, t, positions)
    theta = values.get("theta", np.full(t.shape[0], np.nan))
    known_theta = ~np.isnan(theta)
    cov, has_cov = _fix_covariance(path, values, known_theta, positions)
    pose = np.stack([values["x"], values["y"], theta], axis=1)
    if known_theta.all():
        return Fixes(t_s=t, pose=pose, cov=cov, has_cov=has_cov), notes
    known = np.ones((t.shape[0], 3), dtype=bool)
    known[:, 2] = known_theta
    return Fixes(t_s=t, pose=pose, cov=cov, has_cov=has_cov, known=known), notes


# --- the log directory ------------------------------------------------------------------------


def read_csv_log(path: str | Path, options: ReadOptions | None = None) -> Log:
    """Read a CSV log directory.

    Raises:
        LogFormatError: a file is missing, not a regular file, empty or malformed, or a
            row repeats the time of the one before with other values (the message names
            the file, the line and the column).
    """
    options = options or ReadOptions()
    root = Path(path)
    enc_path = root / "encoders.csv"
    if not os.path.lexists(enc_path):
        raise LogFormatError(f"{root}: no encoders.csv in this directory")
    encoders, notes = read_encoders(enc_path, options)
    fix_path = root / "fixes.csv"
    fixes = Fixes.empty()
    # A directory or FIFO of that name is refused, not skipped (unless no fixes are wanted).
    if options.reference and os.path.lexists(fix_path):
        fixes, fix_notes = read_fixes(fix_path)
        notes += fix_notes
    return Log(source=str(root), wheels=encoders, fixes=fixes, notes=tuple(notes))


def csv_info(path: Path, options: ReadOptions | None = None) -> dict[str, Any]:
    """What a CSV log directory holds, for ``odocov info``: files, times [s], counts.

    Raises:
        LogFormatError: the log cannot be read (see :func:`read_csv_log`).
    """
    log = read_csv_log(path, options)
    wheels = log.wheels
    fixes = log.fixes
    return {
        "log": str(path),
        "storage": "csv",
        "files": [str(p) for p in (path / "encoders.csv", path / "fixes.csv") if p.is_file()],
        "start": wheels.t_first_s,
        "end": wheels.t_last_s,
        "duration": wheels.t_last_s - wheels.t_first_s,
        "encoder_samples": len(log.wheels),
        "fixes": len(fixes),
        "fixes_with_covariance": int(fixes.has_cov.sum()),
        "notes": list(log.notes),
    }


# --- writing ----------------------------------------------------------------------------------

#: Rows formatted and written at a time.
_WRITE_ROWS = 1 << 16


def _whole_counts(name: str, values: npt.ArrayLike) -> IntArray:
    """Counts as int64; floats must be whole numbers (to within rounding)."""
    arr = np.asarray(values)
    if arr.dtype.kind in "iub":
        return arr.astype(np.int64)
    rounded = np.rint(arr)
    if not np.all(np.abs(arr - rounded) <= 1e-6):
        raise ValueError(f"{name} counts must be whole numbers to be written")
    whole: IntArray = rounded.astype(np.int64)
    return whole


def _write_rows(stream: Any, header: str, columns: Sequence[list[str]]) -> None:
    stream.write(header + "\n")
    rows = len(columns[0])
    for start in range(0, rows, _WRITE_ROWS):
        part = [c[start : start + _WRITE_ROWS] for c in columns]
        stream.write("".join(",".join(cells) + "\n" for cells in zip(*part, strict=True)))


def _g(values: npt.ArrayLike) -> list[str]:
    """Numbers with 12 significant digits; NaN (an empty cell) as nothing."""
    return ["" if math.isnan(v) else f"{v:.12g}" for v in np.asarray(values, dtype=float).tolist()]


def write_csv_log(
    path: str | Path,
    t_s: npt.ArrayLike,
    left: npt.ArrayLike,
    right: npt.ArrayLike,
    fixes: Fixes | None = None,
) -> None:
    """Write a CSV log directory (the directory may exist; the files must not).

    Args:
        path: the directory.
        t_s, left, right: (N,) encoder times [s] (written with 9 decimals) and
            cumulative counts (whole numbers).
        fixes: reference fixes; written with covariance columns where any carry one, and
            empty theta cells where a fix does not know its heading. No fixes.csv is
            written for None or no fixes.

    Raises:
        FileExistsError: encoders.csv or fixes.csv exists already (nothing is written).
        ValueError: counts that are not whole numbers.
    """
    root = Path(path)
    targets = [root / "encoders.csv"]
    if fixes is not None and len(fixes):
        targets.append(root / "fixes.csv")
    for target in targets:  # refuse before writing anything
        if target.exists():
            raise FileExistsError(f"{target}: exists already")
    t = np.asarray(t_s, dtype=np.float64)
    counts_left, counts_right = _whole_counts("left", left), _whole_counts("right", right)
    root.mkdir(parents=True, exist_ok=True)
    with (root / "encoders.csv").open("x", encoding="utf-8", newline="") as stream:
        stream.write(",".join(ENCODER_COLUMNS) + "\n")
        for start in range(0, t.shape[0], _WRITE_ROWS):
            part = slice(start, start + _WRITE_ROWS)
            rows = zip(
                t[part].tolist(),
                counts_left[part].tolist(),
                counts_right[part].tolist(),
                strict=True,
            )
            stream.write("".join(f"{ti:.9f},{li},{ri}\n" for ti, li, ri in rows))
    if fixes is None or len(fixes) == 0:
        return
    columns = [_g(fixes.t_s), *(_g(fixes.pose[:, i]) for i in range(3))]
    names = list(FIX_COLUMNS)
    if np.any(fixes.has_cov):
        names += COV_COLUMNS
        for name, (i, j) in zip(COV_COLUMNS, COV_ENTRIES, strict=True):
            shown = fixes.has_cov & (fixes.known[:, 2] | (name not in THETA_COV_COLUMNS))
            columns.append(_g(np.where(shown, fixes.cov[:, i, j], np.nan)))
    with (root / "fixes.csv").open("x", encoding="utf-8", newline="") as stream:
        _write_rows(stream, ",".join(names), columns)
