"""Fields of every message of a topic as time-ordered columns, and the duplicate policy.

:func:`decode_topic` decodes a few fields of a topic (through the fast path of
:mod:`~odocov.io.bag.fastdecode`, rosbags' deserialisation for the rest), orders
them by log time and places each message at its log time or its header stamp;
time going backwards is an error naming the topic and the message index.
:func:`settle` applies the duplicate policy of every reader
(:func:`odocov.log.dedupe`): a message that repeats the time and the
values of the one before is dropped with a note; the same time with other
values is an error naming the topic and both message indices -- except for
*cumulative* readings (counter registers, wheel angles, odometry poses) placed at
their log time: a coarse recording clock (ROS 1 simulation time advances in
steps of ``/clock``) stamps several successive readings alike, and since each
reading holds all the motion before it, the last of each group is kept, with a
note. Message indices count from 0 in the topic's log-time order.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from odocov.errors import LogFormatError
from odocov.io.bag.fastdecode import (
    Decoder,
    DecodeStats,
    FieldPlan,
    LayoutError,
    decode,
    get_path,
    leaf_type,
)
from odocov.io.bag.source import BagSource, TopicSummary
from odocov.io.options import TimeSource
from odocov.log import Duplicates, PositionKind, Positions

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

STAMP = ("header.stamp.sec", "header.stamp.nanosec")


def as_int64(value: Any) -> int:
    """An integer field as int64 (uint64 values above 2**63 wrap, as numpy's cast does)."""
    number = int(value)
    return number - (1 << 64) if number >= (1 << 63) else number


def seconds(t_ns: IntArray) -> FloatArray:
    """Nanoseconds (int64) as seconds (float64)."""
    return np.asarray(t_ns, dtype=np.int64).astype(np.float64) / 1e9


@dataclass
class Decoded:
    """The decoded fields of one topic, in time order.

    Attributes:
        topic: the topic.
        t_ns: (N,) time of each message [ns] (log time or header stamp).
        columns: one (N,) array per decoded field.
        index: (N,) each message's index in the topic's log-time order (messages
            left out keep the indices of the others).
        stats: messages decoded by the fast path and by deserialisation.
        notes: remarks for the report.
    """

    topic: str
    t_ns: IntArray
    columns: list[npt.NDArray[Any]]
    index: IntArray
    stats: DecodeStats = field(default_factory=DecodeStats)
    notes: list[str] = field(default_factory=list)

    def keep(self, mask: npt.NDArray[np.bool_]) -> None:
        """Leave out the messages where ``mask`` is False."""
        self.t_ns = self.t_ns[mask]
        self.columns = [c[mask] for c in self.columns]
        self.index = self.index[mask]


def has_stamp(fielddefs: Any, msgtype: str) -> bool:
    """True when the type has ``header.stamp``."""
    try:
        leaf_type(fielddefs, msgtype, STAMP[0])
    except LayoutError:
        return False
    return True


class OutOfOrder(Exception):
    """A topic's messages are stored out of time order from one block to the next, so it
    cannot be read block by block (the reader reads it whole and sorts it)."""


#: Messages decoded at a time when a topic is read block by block.
BLOCK_MESSAGES = 1 << 16


@dataclass(frozen=True)
class _Fields:
    """What to decode from a topic: the plan, the columns' types, header stamps or not."""

    plan: FieldPlan
    dtypes: list[np.dtype[Any]]
    header: bool


def _fields(
    bag: BagSource,
    info: TopicSummary,
    paths: Sequence[str],
    dtypes: Sequence[npt.DTypeLike],
    time: TimeSource,
    resolve: Callable[[object], tuple[list[str], list[str]]] | None,
    slow: Callable[[object], Sequence[Any]] | None,
) -> _Fields:
    msgtype = info.msgtype
    store_type = bag.reader_msgtype(msgtype)
    fielddefs = bag.fielddefs(msgtype)
    all_paths = list(paths)
    all_dtypes = [np.dtype(d) for d in dtypes]
    if time is TimeSource.HEADER:
        if not has_stamp(fielddefs, store_type):
            raise LogFormatError(
                f"{bag.path}: topic {info.name} ({msgtype}) has no header stamp; use --time log"
            )
        all_paths += list(STAMP)
        all_dtypes += [np.dtype(np.int64), np.dtype(np.int64)]
    extra = len(all_paths) - len(paths)
    ints = [d.kind in "iu" for d in all_dtypes]

    def default_resolve(_message: object) -> tuple[list[str], list[str]]:
        return list(all_paths), []

    def default_slow(message: object) -> list[Any]:
        return [get_path(message, p) for p in paths]

    base_resolve = resolve or default_resolve
    base_slow = slow or default_slow

    def full_resolve(message: object) -> tuple[list[str], list[str]]:
        found, match = base_resolve(message)
        if resolve is not None and extra:
            found = list(found) + list(STAMP)
        return list(found), list(match)

    def full_slow(message: object) -> list[Any]:
        values = list(base_slow(message))
        if extra:
            values += [get_path(message, p) for p in STAMP]
        return [as_int64(v) if is_int else v for v, is_int in zip(values, ints, strict=True)]

    plan = FieldPlan(
        msgtype=store_type,
        fielddefs=fielddefs,
        cdr=bag.is2,
        columns=len(all_paths),
        deserialize=bag.deserializer(msgtype),
        resolve=full_resolve,
        slow=full_slow,
    )
    return _Fields(plan, all_dtypes, time is TimeSource.HEADER)


def _in_log_time_order(
    t_log: IntArray, columns: list[npt.NDArray[Any]]
) -> tuple[IntArray, list[npt.NDArray[Any]]]:
    """Messages sorted by log time (stable: ties keep storage order); storage order is
    nearly always time order already, and then nothing is copied."""
    if np.any(t_log[1:] < t_log[:-1]):
        order = np.argsort(t_log, kind="stable")
        return t_log[order], [c[order] for c in columns]
    return t_log, columns


def _placed(
    bag: BagSource,
    info: TopicSummary,
    time: TimeSource,
    t_log: IntArray,
    columns: list[npt.NDArray[Any]],
    header: bool,
    first: int = 0,
    before: IntArray | None = None,
) -> tuple[IntArray, list[npt.NDArray[Any]]]:
    """Messages (in log-time order) placed at their log time or header stamp; time going
    backwards is an error naming the message (``first``: the index of the first message,
    ``before``: the time of the one before it, if any)."""
    if header:
        sec, nsec = columns[-2], columns[-1]
        t_ns = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
        columns = columns[:-2]
    else:
        t_ns = t_log
    times = t_ns if before is None else np.concatenate((before, t_ns))
    backwards = np.flatnonzero(times[1:] < times[:-1])
    if backwards.size:
        bad = int(backwards[0]) + 1
        index = first + bad - (0 if before is None else 1)
        raise LogFormatError(
            f"{bag.path}: topic {info.name}: {time.value} time goes backwards at message {index}"
            f" ({times[bad] / 1e9:.9f} s after {times[bad - 1] / 1e9:.9f} s)"
            + ("; try --time log" if time is TimeSource.HEADER else "")
        )
    return t_ns, columns


def decode_topic(
    bag: BagSource,
    info: TopicSummary,
    paths: Sequence[str],
    dtypes: Sequence[npt.DTypeLike],
    time: TimeSource,
    resolve: Callable[[object], tuple[list[str], list[str]]] | None = None,
    slow: Callable[[object], Sequence[Any]] | None = None,
) -> Decoded:
    """Decode fields of every message of a topic, in log-time order; times in ns.

    With ``TimeSource.HEADER`` the header stamps replace the log time. Duplicates
    are left to :func:`settle`.

    Args:
        bag: the open bag.
        info: the topic.
        paths: field paths, one per output column.
        dtypes: the numpy type of each column.
        time: log time or header stamps.
        resolve: message -> (paths of this message's layout, paths whose content
            must match), when the paths depend on the message (JointState joints).
        slow: message -> one value per column, for messages the fast path skips.

    Raises:
        LogFormatError: no messages, no header with ``TimeSource.HEADER``, a message
            that cannot be decoded, or time going backwards.
    """
    fields = _fields(bag, info, paths, dtypes, time, resolve, slow)
    try:
        t_log, columns, stats = decode(
            fields.plan, bag.batches(info.name), fields.dtypes, info.count
        )
    except LayoutError as err:
        raise LogFormatError(f"{bag.path}: topic {info.name}: {err}") from err
    t_log, columns = _in_log_time_order(t_log, columns)
    if t_log.size == 0:
        raise LogFormatError(f"{bag.path}: topic {info.name} has no messages")
    t_ns, columns = _placed(bag, info, time, t_log, columns, fields.header)
    index = np.arange(t_ns.shape[0], dtype=np.int64)
    return Decoded(info.name, t_ns, columns, index, stats)


def decode_blocks(
    bag: BagSource,
    info: TopicSummary,
    paths: Sequence[str],
    dtypes: Sequence[npt.DTypeLike],
    time: TimeSource,
    resolve: Callable[[object], tuple[list[str], list[str]]] | None = None,
    slow: Callable[[object], Sequence[Any]] | None = None,
) -> Iterator[Decoded]:
    """:func:`decode_topic` block by block (about :data:`BLOCK_MESSAGES` messages each).

    A block's messages are put in log-time order; the blocks must follow one another in
    time (they do where the storage holds a topic in time order, as the writers do).
    Every block shares one :class:`DecodeStats`, complete once the last is out.

    Raises:
        OutOfOrder: a block begins before the one before it ends (read the topic whole).
        LogFormatError: as :func:`decode_topic`.
    """
    fields = _fields(bag, info, paths, dtypes, time, resolve, slow)
    decoder = Decoder(fields.plan, fields.dtypes, BLOCK_MESSAGES)
    first = 0
    last_log: IntArray | None = None
    before: IntArray | None = None

    def block() -> Decoded:
        nonlocal first, last_log, before
        t_log, columns = _in_log_time_order(*decoder.take())
        if last_log is not None and t_log[0] < last_log[0]:
            raise OutOfOrder(info.name)
        last_log = t_log[-1:]
        t_ns, columns = _placed(bag, info, time, t_log, columns, fields.header, first, before)
        before = t_ns[-1:]
        index = np.arange(first, first + t_ns.shape[0], dtype=np.int64)
        first += t_ns.shape[0]
        return Decoded(info.name, t_ns, columns, index, decoder.stats)

    try:
        for batch in bag.batches(info.name):
            decoder.add(batch)
            if decoder.size >= BLOCK_MESSAGES:
                yield block()
        if decoder.size:
            yield block()
    except LayoutError as err:
        raise LogFormatError(f"{bag.path}: topic {info.name}: {err}") from err
    if first == 0:
        raise LogFormatError(f"{bag.path}: topic {info.name} has no messages")


class Settle:
    """The duplicate policy (see the module docstring) on a topic's blocks, in order.

    The coarse-clock rule keeps the last message of each group that shares a log time,
    so the last message of a block waits for the next block (:meth:`finish` gives it).

    Args:
        bag: the bag (for its path and whether the type has header stamps).
        topic: the topic.
        time: the time source the messages are placed at.
        cumulative: the columns are cumulative readings (counters, angles, poses).
    """

    def __init__(self, bag: BagSource, topic: str, time: TimeSource, *, cumulative: bool) -> None:
        self.bag, self.topic, self.time = bag, topic, time
        self.coarse = cumulative and time is TimeSource.LOG
        self.repeats = 0  # messages dropped by the coarse-clock rule
        self.duplicates = Duplicates(f"topic {topic}", "messages", 1e-9)
        self._held: Decoded | None = None

    def _hint(self) -> str:
        msgtype = self.bag.topics[self.topic].msgtype
        finer = self.time is TimeSource.LOG and has_stamp(
            self.bag.fielddefs(msgtype), self.bag.reader_msgtype(msgtype)
        )
        return " (the header stamps may be finer: --time header)" if finer else ""

    def block(self, decoded: Decoded) -> Decoded:
        """The next block with the policy applied (changed in place).

        Raises:
            LogFormatError: two messages at the same time with different values (other
                than cumulative readings at their log time), naming the topic and both.
        """
        if self.coarse:
            return self._coarse(decoded)
        if decoded.t_ns.shape[0] == 0:
            return decoded
        try:
            keep = self.duplicates.keep(
                decoded.t_ns,
                decoded.columns,
                Positions(PositionKind.MESSAGE, numbers=np.asarray(decoded.index)),
            )
        except LogFormatError as err:
            raise LogFormatError(f"{self.bag.path}: {err}{self._hint()}") from None
        if not keep.all():
            decoded.keep(keep)
        return decoded

    def _coarse(self, decoded: Decoded) -> Decoded:
        held, self._held = self._held, None
        if decoded.t_ns.shape[0] == 0:
            self._held = held
            return decoded
        if held is not None:
            decoded.t_ns = np.concatenate((held.t_ns, decoded.t_ns))
            decoded.columns = [
                np.concatenate(p) for p in zip(held.columns, decoded.columns, strict=True)
            ]
            decoded.index = np.concatenate((held.index, decoded.index))
        last = decoded.t_ns.shape[0] - 1
        self._held = Decoded(
            decoded.topic, decoded.t_ns[last:], [c[last:] for c in decoded.columns],
            decoded.index[last:], decoded.stats,
        )  # fmt: skip
        repeats = decoded.t_ns[1:] == decoded.t_ns[:-1]  # message i repeats the time of i + 1
        self.repeats += int(repeats.sum())
        decoded.keep(np.concatenate((~repeats, [False])))  # the last waits for the next block
        return decoded

    def finish(self) -> tuple[Decoded | None, list[str]]:
        """The message held back (coarse-clock rule), and the notes."""
        notes = []
        if self.repeats:
            notes.append(
                f"{self.repeats} messages on {self.topic} repeat the log time of the next one"
                " (a coarse recording clock, e.g. ROS 1 simulation time); the readings are"
                f" cumulative, so only the last of each such group is used{self._hint()}"
            )
        note = self.duplicates.note
        if note is not None:
            notes.append(note)
        held, self._held = self._held, None
        return held, notes


def settle(bag: BagSource, decoded: Decoded, time: TimeSource, *, cumulative: bool) -> None:
    """Apply the duplicate policy to a decoded topic (see the module docstring).

    Args:
        bag: the bag (for its path and whether the type has header stamps).
        decoded: the topic's columns, changed in place.
        time: the time source the messages are placed at.
        cumulative: the columns are cumulative readings (counters, angles, poses).

    Raises:
        LogFormatError: two messages at the same time with different values (other
            than cumulative readings at their log time), naming the topic and both.
    """
    policy = Settle(bag, decoded.topic, time, cumulative=cumulative)
    whole = Decoded(decoded.topic, decoded.t_ns, decoded.columns, decoded.index, decoded.stats)
    done = policy.block(whole)
    held, notes = policy.finish()
    if held is not None:
        done.t_ns = np.concatenate((done.t_ns, held.t_ns))
        done.columns = [np.concatenate(p) for p in zip(done.columns, held.columns, strict=True)]
        done.index = np.concatenate((done.index, held.index))
    decoded.t_ns, decoded.columns, decoded.index = done.t_ns, done.columns, done.index
    decoded.notes += notes
