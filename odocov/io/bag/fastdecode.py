"""Decode a few numeric fields of many serialised messages at once, without message objects.

High-rate topics (wheel joint states, encoder ticks) hold hundreds of thousands of
messages whose serialised layout is the same from one message to the next: the
same joint names, the same frame id length, the same array sizes. Such a topic
is decoded here with numpy: the layout of a *template* message is worked out
once from its type definition (offsets of the wanted fields, positions of every
length prefix that comes before them), then every message of a batch is checked
against the template (same length prefixes, same bytes where the content must
match, e.g. the joint names) and the wanted fields are gathered from the
concatenated raw bytes. Messages that do not fit are handed to the caller's
slow path (full deserialisation by rosbags), a few new templates are tried for
them first. So the result never depends on the fast path being applicable.

Both wire formats of rosbags logs are understood: ROS 2 CDR (a 4-byte
encapsulation header, then fields aligned to their size relative to the end of
that header) and ROS 1 serialisation (no header, no alignment, strings without
a terminator). The type definitions are rosbags' ``Typestore.fielddefs``.

Nothing here imports rosbags: the node kinds are the integers of
``rosbags.interfaces.Nodetype`` (BASE 1, NAME 2, ARRAY 3, SEQUENCE 4).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import as_strided

IntArray = npt.NDArray[np.int64]
ByteArray = npt.NDArray[np.uint8]

#: rosbags ``Nodetype`` values.
BASE, NAME, ARRAY, SEQUENCE = 1, 2, 3, 4

#: Primitive ROS types: numpy kind+size and size in bytes.
PRIMITIVES: dict[str, tuple[str, int]] = {
    "bool": ("u1", 1),
    "byte": ("u1", 1),
    "char": ("u1", 1),
    "int8": ("i1", 1),
    "uint8": ("u1", 1),
    "int16": ("i2", 2),
    "uint16": ("u2", 2),
    "int32": ("i4", 4),
    "uint32": ("u4", 4),
    "int64": ("i8", 8),
    "uint64": ("u8", 8),
    "float32": ("f4", 4),
    "float64": ("f8", 8),
}

#: Integer primitive types and their width in bits.
INTEGER_BITS: dict[str, int] = {
    "int8": 8, "uint8": 8, "int16": 16, "uint16": 16,
    "int32": 32, "uint32": 32, "int64": 64, "uint64": 64,
}  # fmt: skip

#: How many extra templates are tried for messages that do not fit the first one.
MAX_TEMPLATES = 4
#: Bytes of messages decoded at a time: a batch (a storage's chunk or window) is cut
#: into slices of about this much, so that the messages and the decoder's copies of
#: them stay in a core's cache (2 MB here). A sqlite3 window of 16 MB of JointStates
#: took 0.21 s of decoding a million against 0.06 s in an .mcap's 0.6 MB chunks; in
#: slices of 8192 messages (1.1 MB) the 1 M-message sqlite3 replay took 0.92-0.93 s
#: after its first run against 1.09-1.29 s whole, as fast as with 1 MB windows.
DECODE_BYTES = 1 << 20
#: A slice holds at least this many messages (large messages: fewer calls).
_MIN_DECODE_ROWS = 64

Fielddefs = Mapping[str, tuple[Any, Sequence[tuple[str, tuple[int, Any]]]]]

_PATH_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


class LayoutError(Exception):
    """A message cannot be laid out by the fast decoder (the caller falls back)."""


def split_path(path: str) -> list[str | int]:
    """``"pose.covariance[5]"`` -> ``["pose", "covariance", 5]``.

    Raises:
        ValueError: the path is not dotted names with optional ``[index]`` parts.
    """
    parts: list[str | int] = []
    for piece in path.split("."):
        match = _PATH_PART.match(piece)
        if not match:
            raise ValueError(f"{path!r} is not a field path like 'a.b' or 'a.b[2]'")
        parts.append(match.group(1))
        parts += [int(i) for i in re.findall(r"\[(\d+)\]", match.group(2))]
    return parts


def get_path(message: object, path: str) -> Any:
    """The value at a field path of a deserialised message (slow path).

    Raises:
        LayoutError: the message has no such field or index.
    """
    value: Any = message
    try:
        for part in split_path(path):
            value = value[part] if isinstance(part, int) else getattr(value, part)
    except (AttributeError, IndexError, TypeError) as err:
        raise LayoutError(f"no field {path!r} in this message") from err
    return value


def leaf_type(fielddefs: Fielddefs, msgtype: str, path: str) -> str:
    """The primitive type name (``"int32"``, ``"float64"``...) at a field path of a type.

    Raises:
        LayoutError: the path does not lead to a primitive number in this type.
    """
    typename = msgtype
    parts = split_path(path)
    desc: tuple[int, Any] | None = None
    i = 0
    while i < len(parts):
        part = parts[i]
        if not isinstance(part, str) or typename not in fielddefs:
            raise LayoutError(f"{msgtype} has no field {path!r}")
        fields = dict(fielddefs[typename][1])
        if part not in fields:
            known = ", ".join(name for name, _ in fielddefs[typename][1])
            raise LayoutError(f"{typename} has no field {part!r} (its fields: {known})")
        desc = fields[part]
        i += 1
        while desc[0] in (ARRAY, SEQUENCE):
            if i < len(parts) and isinstance(parts[i], int):
                i += 1
                desc = desc[1][0]
            else:
                raise LayoutError(f"{path!r} in {msgtype} is an array; give an index, e.g. [0]")
        if desc[0] == NAME:
            typename = desc[1]
        elif i < len(parts):
            raise LayoutError(f"{path!r} in {msgtype} goes below a primitive field")
    if desc is None or desc[0] != BASE or desc[1][0] not in PRIMITIVES:
        raise LayoutError(f"{path!r} in {msgtype} is not a number field")
    return str(desc[1][0])


@dataclass(frozen=True)
class RawBatch:
    """Serialised messages of one topic: raw bytes and where each message lies in them.

    Attributes:
        t_ns: (n,) log time of each message in nanoseconds.
        buf: the bytes that hold the messages (uint8, any length).
        starts: (n,) offset of each message in ``buf``.
        lengths: (n,) length of each message in bytes.
    """

    t_ns: IntArray
    buf: ByteArray
    starts: IntArray
    lengths: IntArray

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def message(self, i: int) -> bytes:
        """The raw bytes of message ``i``."""
        start = int(self.starts[i])
        return self.buf[start : start + int(self.lengths[i])].tobytes()

    def rows(self, a: int, b: int) -> RawBatch:
        """Messages ``a`` to ``b - 1``, in the same bytes (no copy)."""
        return RawBatch(self.t_ns[a:b], self.buf, self.starts[a:b], self.lengths[a:b])

    @staticmethod
    def from_messages(t_ns: Sequence[int] | IntArray, datas: Sequence[bytes]) -> RawBatch:
        """A batch from separate byte strings (one concatenation, no per-message arrays)."""
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        starts = np.zeros(len(datas), dtype=np.int64)
        if len(datas) > 1:
            np.cumsum(lengths[:-1], out=starts[1:])
        buf = np.frombuffer(b"".join(datas), dtype=np.uint8)
        return RawBatch(np.asarray(t_ns, dtype=np.int64), buf, starts, lengths)


def _block(buf: ByteArray, starts: IntArray, width: int) -> ByteArray:
    """(n, width) copy of the first ``width`` bytes of each message; caller guarantees bounds.

    Messages stored back to back with equal lengths (or runs of them, broken by a few
    other records) are copied through strided views, anything else by fancy indexing.
    """
    n = int(starts.shape[0])
    out = np.empty((n, width), dtype=np.uint8)
    if n == 0 or width == 0:
        return out
    if n == 1:
        out[0] = buf[int(starts[0]) : int(starts[0]) + width]
        return out
    steps = np.diff(starts)
    change = np.flatnonzero(steps[1:] != steps[:-1]) + 1
    bounds = np.concatenate(([0], change, [n - 1]))
    runs = bounds.shape[0] - 1
    if runs > max(8, n // 32):  # irregular spacing: plain gather, a slice at a time
        columns = np.arange(width, dtype=np.int64)
        for a in range(0, n, 4096):
            out[a : a + 4096] = buf[starts[a : a + 4096, None] + columns]
        return out
    unit = buf.strides[0]
    for a, b in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        step = int(steps[a])
        if step > 0:
            base = buf[int(starts[a]) :]
            out[a : b + 1] = as_strided(base, shape=(b - a + 1, width), strides=(step * unit, unit))
        else:
            for k in range(a, b + 1):
                out[k] = buf[int(starts[k]) : int(starts[k]) + width]
    return out


@dataclass
class Layout:
    """Where the wanted fields of a template message lie, and what must match it.

    Attributes:
        leaves: field path -> (byte offset from message start, numpy dtype string).
        checks: (offset, size) byte spans that must equal the template's in every
            message decoded with this layout (length prefixes, matched content).
        min_length: messages shorter than this cannot have this layout.
        template: the template message's bytes.
    """

    leaves: dict[str, tuple[int, str]] = field(default_factory=dict)
    checks: list[tuple[int, int]] = field(default_factory=list)
    min_length: int = 0
    template: bytes = b""
    _columns: tuple[IntArray, ByteArray] | None = field(default=None, repr=False)

    def _checked_columns(self) -> tuple[IntArray, ByteArray]:
        if self._columns is None:  # the layout is complete once decoding starts
            spans = [np.arange(off, off + size, dtype=np.int64) for off, size in self.checks]
            cols = np.unique(np.concatenate(spans)) if spans else np.zeros(0, dtype=np.int64)
            self._columns = (cols, np.frombuffer(self.template, dtype=np.uint8)[cols])
        return self._columns

    def decode(
        self, batch: RawBatch, rows: IntArray, paths: Sequence[str]
    ) -> tuple[npt.NDArray[np.bool_], list[npt.NDArray[Any]]]:
        """Which of ``rows`` have this layout, and the values of ``paths`` for those.

        Returns:
            ok: (len(rows),) mask; values: one (ok.sum(),) array per path.
        """
        ok = batch.lengths[rows] >= self.min_length
        block = _block(batch.buf, batch.starts[rows[ok]], self.min_length)
        cols, expected = self._checked_columns()
        if cols.size and block.shape[0]:
            fit = np.all(block[:, cols] == expected, axis=1)
            ok[np.flatnonzero(ok)] = fit
            block = block[fit]
        values = []
        for path in paths:
            offset, dtype = self.leaves[path]
            size = np.dtype(dtype).itemsize
            raw = np.ascontiguousarray(block[:, offset : offset + size])
            values.append(raw.view(dtype).reshape(-1))
        return ok, values


class _Walker:
    """Walk one serialised message along its type definition, noting offsets."""

    def __init__(
        self,
        fielddefs: Fielddefs,
        data: bytes,
        cdr: bool,
        wanted: Iterable[str],
        match: Iterable[str],
    ) -> None:
        self.fielddefs = fielddefs
        self.data = data
        self.cdr = cdr
        self.wanted = set(wanted)
        self.match = set(match)
        self.matched: set[str] = set()
        self.layout = Layout(template=data)
        if cdr:
            if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
                raise LayoutError("not a plain CDR encapsulation header")
            self.order = "<" if data[1] == 1 else ">"
            self.pos = 4
            self.layout.checks.append((0, 2))
        else:
            self.order = "<"
            self.pos = 0

    def done(self) -> bool:
        return self.wanted <= self.layout.leaves.keys() and self.match <= self.matched

    def align(self, size: int) -> None:
        if self.cdr and size > 1:
            self.pos = 4 + (self.pos - 4 + size - 1) // size * size

    def read_count(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.data):
            raise LayoutError("message ends inside a length prefix")
        self.layout.checks.append((self.pos, 4))
        value = int.from_bytes(
            self.data[self.pos : self.pos + 4], "little" if self.order == "<" else "big"
        )
        self.pos += 4
        return value

    def skip(self, size: int) -> None:
        self.pos += size
        if self.pos > len(self.data):
            raise LayoutError("message shorter than its layout")

    def message(self, typename: str, prefix: str) -> None:
        if typename not in self.fielddefs:
            raise LayoutError(f"no type definition for {typename}")
        for name, desc in self.fielddefs[typename][1]:
            if self.done():
                return
            self.node(desc, prefix + name)

    def node(self, desc: tuple[int, Any], path: str) -> None:
        kind, detail = desc
        start = self.pos
        if kind == BASE:
            typ = detail[0]
            if typ == "string":
                size = self.read_count()
                self.skip(size)
                if self.cdr and (size < 1 or self.data[self.pos - 1] != 0):
                    raise LayoutError("CDR string without terminator")
            elif typ in PRIMITIVES:
                kind_size, size = PRIMITIVES[typ]
                self.align(size)
                if path in self.wanted:
                    dtype = kind_size if size == 1 else self.order + kind_size
                    self.layout.leaves[path] = (self.pos, dtype)
                self.skip(size)
            else:
                raise LayoutError(f"unsupported primitive {typ}")
        elif kind == NAME:
            self.message(detail, path + ".")
        elif kind in (ARRAY, SEQUENCE):
            sub, length = detail
            count = length if kind == ARRAY else self.read_count()
            start = self.pos
            if sub[0] == BASE and sub[1][0] in PRIMITIVES:
                kind_size, size = PRIMITIVES[sub[1][0]]
                if count:
                    self.align(size)
                dtype = kind_size if size == 1 else self.order + kind_size
                base = self.pos
                for i in range(count):
                    key = f"{path}[{i}]"
                    if key in self.wanted:
                        self.layout.leaves[key] = (base + i * size, dtype)
                self.skip(count * size)
            else:
                for i in range(count):
                    self.node(sub, f"{path}[{i}]")
        else:
            raise LayoutError(f"unknown node kind {kind}")
        if path in self.match:
            self.layout.checks.append((start, self.pos - start))
            self.matched.add(path)

    def run(self, msgtype: str) -> Layout:
        self.message(msgtype, "")
        missing = (self.wanted - self.layout.leaves.keys()) | (self.match - self.matched)
        if missing:
            raise LayoutError(f"fields not found in the template: {sorted(missing)}")
        ends = [off + np.dtype(dt).itemsize for off, dt in self.layout.leaves.values()]
        ends += [off + size for off, size in self.layout.checks]
        self.layout.min_length = max(ends, default=0)
        return self.layout


def layout_of(
    fielddefs: Fielddefs,
    msgtype: str,
    data: bytes,
    cdr: bool,
    paths: Iterable[str],
    match: Iterable[str] = (),
) -> Layout:
    """Lay out a template message: offsets of ``paths``, spans that must match.

    Args:
        fielddefs: rosbags ``Typestore.fielddefs``.
        msgtype: the message type name.
        data: the template's serialised bytes.
        cdr: True for ROS 2 CDR, False for ROS 1 serialisation.
        paths: field paths of primitive numbers (``"a.b"``, ``"a.c[3]"``).
        match: field paths whose serialised content must equal the template's
            (e.g. the joint names of a JointState).

    Raises:
        LayoutError: the type or the message is outside what this decoder handles.
    """
    return _Walker(fielddefs, data, cdr, paths, match).run(msgtype)


@dataclass(frozen=True)
class FieldPlan:
    """What to decode from a topic.

    Attributes:
        msgtype: message type name.
        fielddefs: type definitions.
        cdr: ROS 2 CDR (True) or ROS 1 serialisation (False).
        columns: number of output columns.
        deserialize: raw bytes -> message object (rosbags), for the slow path.
        resolve: message object -> (paths in the message for each output column,
            paths whose content must match). Lets JointState map joint names to
            ``position[i]`` per template.
        slow: message object -> one value per output column.
    """

    msgtype: str
    fielddefs: Fielddefs
    cdr: bool
    columns: int
    deserialize: Callable[[bytes], object]
    resolve: Callable[[object], tuple[list[str], list[str]]]
    slow: Callable[[object], Sequence[float | int]]


@dataclass
class DecodeStats:
    """How a topic was decoded: messages by the fast path and by full deserialisation."""

    fast: int = 0
    slow: int = 0


class Decoder:
    """Decode batches of one topic into preallocated columns.

    The first message becomes the template; later misfits may add up to
    ``MAX_TEMPLATES`` more templates; the rest goes through ``plan.slow``.
    """

    def __init__(self, plan: FieldPlan, dtypes: Sequence[npt.DTypeLike], capacity: int) -> None:
        self.plan = plan
        self.layouts: list[tuple[Layout, list[str]]] = []
        self.failed_templates = 0
        self.capacity = max(int(capacity), 1)
        self.dtypes = [np.dtype(d) for d in dtypes]
        self.columns = [np.empty(self.capacity, dtype=d) for d in self.dtypes]
        self.t_ns = np.empty(self.capacity, dtype=np.int64)
        self.size = 0
        self.stats = DecodeStats()
        self._templates_left = 0  # new templates the batch being added may still try

    def _grow(self, needed: int) -> None:
        if needed <= self.capacity:
            return
        capacity = max(needed, 2 * self.capacity)
        self.columns = [np.resize(c, capacity) for c in self.columns]
        self.t_ns = np.resize(self.t_ns, capacity)
        self.capacity = capacity

    def _template(self, batch: RawBatch, row: int) -> tuple[Layout, list[str]] | None:
        """Lay out message ``row`` and check the fast values against rosbags' own decoding."""
        if self.failed_templates > MAX_TEMPLATES:
            return None
        data = batch.message(row)
        try:
            message = self.plan.deserialize(data)
            paths, match = self.plan.resolve(message)
            layout = layout_of(
                self.plan.fielddefs, self.plan.msgtype, data, self.plan.cdr, paths, match
            )
            single = RawBatch(batch.t_ns[row : row + 1], np.frombuffer(data, np.uint8),
                              np.zeros(1, np.int64), np.array([len(data)], np.int64))  # fmt: skip
            fitted, columns = layout.decode(single, np.zeros(1, dtype=np.int64), paths)
            if not fitted[0]:
                raise LayoutError("the template does not fit its own layout")
            fast = [c[0] for c in columns]
            slow = list(self.plan.slow(message))
        except (LayoutError, ValueError, KeyError, TypeError, IndexError):
            self.failed_templates += 1
            return None
        same = all(
            (a == b) or (a != a and b != b)  # NaN equals NaN here
            for a, b in zip(fast, slow, strict=True)
        )
        if not same:
            self.failed_templates += 1
            return None
        return layout, paths

    def add(self, batch: RawBatch) -> None:
        """Decode one batch (in the order given) and append it, :data:`DECODE_BYTES` of
        messages at a time."""
        n = len(batch)
        size = int(batch.lengths.sum())
        # New templates are tried for the batch as a whole: as many, from the same
        # messages, as if it went in one piece (the same fast and slow counts); one that
        # fails ends the trying for the batch.
        self._templates_left = MAX_TEMPLATES
        if size > DECODE_BYTES and n > _MIN_DECODE_ROWS:
            rows = max(_MIN_DECODE_ROWS, n * DECODE_BYTES // size)
            for a in range(0, n, rows):
                self._add(batch.rows(a, a + rows))
        else:
            self._add(batch)

    def _add(self, batch: RawBatch) -> None:
        n = len(batch)
        if n == 0:
            return
        at = self.size
        self._grow(at + n)
        self.t_ns[at : at + n] = batch.t_ns
        pending = np.arange(n, dtype=np.int64)
        layouts = list(self.layouts)
        while pending.size:
            if layouts:
                layout, paths = layouts.pop(0)
            elif self._templates_left > 0 and len(self.layouts) < MAX_TEMPLATES + 1:
                self._templates_left -= 1
                made = self._template(batch, int(pending[0]))
                if made is None:
                    self._templates_left = 0
                    break
                self.layouts.append(made)
                layout, paths = made
            else:
                break
            ok, values = layout.decode(batch, pending, paths)
            rows = pending[ok]
            if rows.size:
                for column, value in enumerate(values):
                    self.columns[column][at + rows] = value
                self.stats.fast += int(rows.size)
            pending = pending[~ok]
        if pending.size:
            for row in pending:
                message = self.plan.deserialize(batch.message(int(row)))
                for column, item in enumerate(self.plan.slow(message)):
                    self.columns[column][at + row] = item
            self.stats.slow += int(pending.size)
        self.size = at + n

    def result(self) -> tuple[IntArray, list[npt.NDArray[Any]]]:
        """(t_ns, columns), trimmed to the messages added.

        The arrays are the decoder's own (no second copy of a long topic); the
        capacity is the topic's message count, so a trimmed view wastes little.
        """
        return self.t_ns[: self.size], [c[: self.size] for c in self.columns]

    def take(self) -> tuple[IntArray, list[npt.NDArray[Any]]]:
        """(t_ns, columns) of the messages added since the last take; the decoder starts
        again empty (its layouts kept), for a topic decoded block by block."""
        result = self.result()
        self.columns = [np.empty(self.capacity, dtype=d) for d in self.dtypes]
        self.t_ns = np.empty(self.capacity, dtype=np.int64)
        self.size = 0
        return result


def decode(
    plan: FieldPlan,
    batches: Iterable[RawBatch],
    dtypes: Sequence[npt.DTypeLike],
    capacity: int,
) -> tuple[IntArray, list[npt.NDArray[Any]], DecodeStats]:
    """Decode every batch of a topic.

    Returns:
        (t_ns (N,), one (N,) array per output column, statistics), in batch order.
    """
    decoder = Decoder(plan, dtypes, capacity)
    for batch in batches:
        decoder.add(batch)
    t_ns, columns = decoder.result()
    return t_ns, columns, decoder.stats
