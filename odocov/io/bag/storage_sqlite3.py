"""The sqlite3 back end: one query per window of rows on a rosbag2 ``.db3`` storage file.

The messages of a topic come out of ``SELECT ... FROM messages`` as one
concatenated blob per window of row ids (``group_concat``), so there is one
Python object per query, not per message. A database that is not UTF-8 (where
a BLOB read as TEXT would not keep its bytes) is read row by row instead.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import ReaderMetadata, parse_qos
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

from odocov.errors import LogFormatError
from odocov.io.bag.fastdecode import RawBatch
from odocov.io.bag.storage import (
    BATCH_SIZE,
    FastPathUnavailable,
    normalize_msgtype,
    wanted_channels,
)

#: Message bytes fetched per query (one concatenated blob), about the decoder's slice
#: (:data:`odocov.io.bag.fastdecode.DECODE_BYTES`). 16 MB windows made the decoding of
#: the 1 M-message benchmark bag's JointStates three times as slow as the same messages'
#: in an .mcap's chunks (out of the cache); with 1 MB its replay took 0.89-0.94 s against
#: 1.01-1.07 s (in process, after a first run; 512 kB and 2 MB as fast), the 10 M one's
#: 9.1 s against 10.7-13.3 s, and the query's blob and strings are small: a peak of
#: 127-131 MB against 159-161 MB.
QUERY_BYTES = 1 << 20


class Sqlite3Storage:
    """Raw messages of a ``.db3`` storage file (see :class:`~odocov.io.bag.storage.Storage`)."""

    name = "sqlite3"
    first_batch_is_cheap = False  # the first window need not hold the earliest message

    def batches(self, file: Path, owner: object, conns: Sequence[Connection]) -> Iterator[RawBatch]:
        """Every message of ``conns`` in ``file``, in row (recording) order."""
        con = _connect(file)
        try:
            ids = _topic_ids(con, conns)
            if not ids:
                raise FastPathUnavailable("topic ids not found")
            marks = ",".join("?" * len(ids))
            (encoding,) = con.execute("PRAGMA encoding").fetchone()
            # Two queries: SQLite finds a lone MIN or MAX of the row id at once, but scans
            # the whole table for the two together (0.08 s for 1 M messages).
            (lo,) = con.execute("SELECT MIN(id) FROM messages").fetchone()
            (hi,) = con.execute("SELECT MAX(id) FROM messages").fetchone()
            first = con.execute(
                f"SELECT length(data) FROM messages WHERE topic_id IN ({marks}) LIMIT 1", ids
            ).fetchone()
        except (sqlite3.Error, FastPathUnavailable) as err:
            con.close()
            raise FastPathUnavailable(str(err)) from err
        if lo is None or first is None:
            con.close()
            return iter(())
        if str(encoding).upper() != "UTF-8":
            return _rows(con, ids)
        span = int(np.clip(QUERY_BYTES // max(int(first[0] or 1), 1), 64, BATCH_SIZE))
        return _windows(con, ids, int(lo), int(hi), span)

    def time_range(
        self, file: Path, owner: object, conns: Sequence[Connection]
    ) -> tuple[int, int] | None:
        """First and last log time [ns] of the topic, each from the timestamp index.

        ``ORDER BY timestamp LIMIT 1`` walks rosbag2's ``timestamp_idx`` from either end
        to the topic's first row there: 0.2-0.5 ms for each topic of the 10 M-message
        benchmark bag, where ``MIN`` and ``MAX`` with the topic's filter scan the whole
        table (1.5 s and 0.9 s). A topic met only far from both ends costs up to one walk
        of the index; a table without the index is scanned, as the aggregate did.
        """
        con = _connect(file)
        try:
            ids = _topic_ids(con, conns)
            marks = ",".join("?" * len(ids))
            ends = [
                con.execute(
                    f"SELECT timestamp FROM messages WHERE topic_id IN ({marks})"
                    f" AND timestamp IS NOT NULL ORDER BY timestamp {order} LIMIT 1",
                    ids,
                ).fetchone()
                for order in ("ASC", "DESC")
            ]
        finally:
            con.close()
        if ends[0] is None or ends[1] is None:
            return None
        return int(ends[0][0]), int(ends[1][0])


def _connect(file: Path) -> sqlite3.Connection:
    try:
        return sqlite3.connect(f"{file.resolve().as_uri()}?mode=ro&immutable=1", uri=True)
    except sqlite3.Error as err:
        raise FastPathUnavailable(str(err)) from err


def _topic_ids(con: sqlite3.Connection, conns: Sequence[Connection]) -> list[int]:
    """The storage's own ids of the connections' topics, matched by name and type."""
    wanted = wanted_channels(conns)
    rows = con.execute("SELECT id, name, type FROM topics").fetchall()
    return [int(i) for i, name, typ in rows if (name, normalize_msgtype(typ)) in wanted]


def _windows(
    con: sqlite3.Connection, ids: list[int], lo: int, hi: int, span: int
) -> Iterator[RawBatch]:
    """Messages of a topic, one window of row ids per query, as one concatenated blob.

    One row per query instead of one Python tuple per message: group_concat joins
    the data (a BLOB read as TEXT keeps its bytes in a UTF-8 database), the time
    stamps and the lengths in the same pass over the same rows.
    """
    marks = ",".join("?" * len(ids))
    query = (
        "SELECT CAST(group_concat(data, '') AS BLOB), group_concat(timestamp),"
        " group_concat(length(data)) FROM messages WHERE id >= ? AND id < ?"
        f" AND topic_id IN ({marks})"
    )
    try:
        for a in range(lo, hi + 1, span):
            blob, times, sizes = con.execute(query, (a, a + span, *ids)).fetchone()
            if times is None:
                continue
            t_ns = np.fromstring(times, dtype=np.int64, sep=",")
            lengths = np.fromstring(sizes or "", dtype=np.int64, sep=",")
            data = bytes(blob or b"")
            if t_ns.size != lengths.size or int(lengths.sum()) != len(data):
                raise LogFormatError("message rows without data in the sqlite3 storage")
            starts = np.zeros(lengths.size, dtype=np.int64)
            np.cumsum(lengths[:-1], out=starts[1:])
            yield RawBatch(t_ns, np.frombuffer(data, dtype=np.uint8), starts, lengths)
    finally:
        con.close()


def _rows(con: sqlite3.Connection, ids: list[int]) -> Iterator[RawBatch]:
    marks = ",".join("?" * len(ids))
    try:
        # Row order (recording order); the reader sorts by time afterwards, which is
        # cheaper than ORDER BY timestamp through the index.
        cursor = con.execute(
            f"SELECT timestamp, data FROM messages WHERE topic_id IN ({marks})", ids
        )
        while rows := cursor.fetchmany(BATCH_SIZE):
            times, datas = zip(*rows, strict=True)
            yield RawBatch.from_messages(times, datas)
    finally:
        con.close()


# --- opening a .db3 file: its topics and their counts ------------------------------------

#: Topics counted with one ``sum(topic_id = k)`` each in a single scan of the messages
#: table; more are counted with ``GROUP BY`` (a sort), which costs the same for any number.
#: Measured on the 1 M-message benchmark bag: 17 ms a term, 160 ms for the sort.
_SUMMED_TOPICS = 8


class CountingSqlite3Reader(Sqlite3Reader):
    """rosbags' sqlite3 storage reader, opened with odocov's queries.

    rosbags counts each topic's messages with a join of the topics and the messages
    table grouped by topic, and takes the time range and the total with one more scan
    (0.44 s for the 1 M-message benchmark bag, 4.7 s for 10 M). This reader counts them
    in one scan of the messages table (0.08 s and 0.74 s for two topics) and takes the
    first and last time stamps from the timestamp index; schema detection, message
    definitions and connections follow the rosbag2 storage schemas 1 to 4 as rosbags
    reads them, and everything else (the messages, closing) is rosbags' own.
    """

    def _open(self) -> None:
        if self.dbconn is None:
            raise ReaderError(f"Cannot open database {self.path}: not connected.")
        db = self.dbconn

        def rows(sql: str) -> list[tuple[Any, ...]]:
            return list(db.cursor().execute(sql))

        tables = {name for (name,) in rows("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not {"messages", "topics"} <= tables:
            raise ReaderError(f"Cannot open database {self.path} or database missing tables.")
        columns = {row[1] for row in rows("PRAGMA table_info(topics)")}
        if "schema" in tables:
            found = rows("SELECT schema_version FROM schema")
            schema = int(found[0][0]) if found else -1
        else:
            schema = 2 if "offered_qos_profiles" in columns else 1
        msgtypes: list[dict[str, str]] = []
        if schema >= 4:
            msgtypes = [
                {"name": name, "encoding": encoding, "msgdef": msgdef, "digest": digest}
                for name, encoding, msgdef, digest in rows(
                    "SELECT topic_type, encoding, encoded_message_definition,"
                    " type_description_hash FROM message_definitions ORDER BY id"
                )
            ]
        formats = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}

        def definition(msgtype: str) -> MessageDefinition:
            for entry in msgtypes:
                if entry["name"] == msgtype:
                    return MessageDefinition(formats[entry["encoding"]], entry["msgdef"])
            return MessageDefinition(MessageDefinitionFormat.NONE, "")

        qos = ", offered_qos_profiles" if schema >= 2 else ", ''"
        digest = ", type_description_hash" if schema >= 4 else ", ''"
        topics = rows(
            f"SELECT id, name, type, serialization_format{qos}{digest} FROM topics ORDER BY id"
        )
        counts = _topic_counts(rows, [int(t[0]) for t in topics])
        connections = []
        for cid, name, msgtype, fmt, profiles, hashed in topics:
            ext = ConnectionExtRosbag2(fmt, parse_qos(profiles) if schema >= 2 else [])
            count = counts.get(cid, 0)
            connections.append(
                Connection(cid, name, msgtype, definition(msgtype), hashed, count, ext, self)
            )
        self.connections = connections
        ((first,),) = rows("SELECT MIN(timestamp) FROM messages")
        ((last,),) = rows("SELECT MAX(timestamp) FROM messages")
        total = sum(counts.values())
        self.schema = schema
        self.msgtypes = msgtypes
        if first is None or last is None:
            self.metadata = ReaderMetadata(0, 2**63 - 1, 0, total, None, None, None, None)
        else:
            end = int(last) + 1
            self.metadata = ReaderMetadata(
                end - int(first), int(first), end, total, None, None, None, None
            )


def _topic_counts(rows: Callable[[str], list[tuple[Any, ...]]], ids: list[int]) -> dict[int, int]:
    """Messages of each topic id (every id that has messages, listed or not)."""
    if 0 < len(ids) <= _SUMMED_TOPICS:
        terms = ", ".join(f"total(topic_id = {i})" for i in ids)
        ((*sums, everything),) = rows(f"SELECT {terms}, count(*) FROM messages")
        counts = {i: int(n) for i, n in zip(ids, sums, strict=True)}
        if int(everything) == sum(counts.values()):
            return counts
    return {i: int(n) for i, n in rows("SELECT topic_id, count(*) FROM messages GROUP BY topic_id")}
