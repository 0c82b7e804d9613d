"""Open a robot log with rosbags and hand out the raw messages of a topic, fast.

Every bag goes through rosbags' :class:`~rosbags.highlevel.AnyReader` (topics,
types, counts, type definitions, and the general message path). Three storage
back ends have a faster raw path beside it, used for the topics odocov decodes:

- MCAP: chunks located through the summary's chunk indexes (the ``mcap``
  library), messages through the per-channel message indexes, so a chunk's
  messages come out as offsets into the decompressed chunk, no per-message
  Python work;
- sqlite3: one ``SELECT timestamp, data`` on the storage file, in batches;
- ROS 1: the chunk index rosbags has read already, chunks decompressed once
  and the message records gathered with numpy.

Anything a fast path does not recognise (no summary, an unknown compression,
odd records) goes through ``AnyReader.messages`` instead; results are equal.

Traps handled here (see ``shared/realdata``): a ROS 2 directory is opened
through its storage files, not through ``metadata.yaml`` (whose topic ids may
be ordered differently from the storage's), unless the bag is compressed;
split bags and bags without ``metadata.yaml`` are a list of storage files; a
type definition rosbags cannot parse (service events) only makes that type
undecodable instead of the whole bag unreadable.
"""

from __future__ import annotations

import functools
import itertools
import re
import sqlite3
import struct
import zlib
from collections.abc import Callable, Iterator, Sequence
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path, PurePath
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _get_typestore

from odocov.errors import LogFormatError
from odocov.io.fastdecode import RawBatch

IntArray = npt.NDArray[np.int64]

#: Types for ROS 2 bags that carry no definitions (sqlite3 bags before Iron). The
#: common messages (JointState, Odometry, poses, std_msgs) are the same in every distro.
DEFAULT_STORE = Stores.ROS2_HUMBLE

#: Messages per batch on the sqlite3 and general paths.
BATCH_SIZE = 65536

#: Message bytes fetched per sqlite3 query (one concatenated blob).
SQLITE_QUERY_BYTES = 16 << 20

MCAP_MAGIC = b"\x89MCAP0\r\n"


class FastPathUnavailable(Exception):
    """A fast raw path does not apply to this file (the general path is used)."""


def normalize_msgtype(msgtype: str) -> str:
    """``pkg/Type`` -> ``pkg/msg/Type`` (rosbag2 test bags write both forms)."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _natural_key(path: Path) -> list[Any]:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", path.name)]


@functools.cache
def _default_store() -> Any:
    # Built once per process (about 50 ms); never modified.
    return _get_typestore(DEFAULT_STORE)


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a log.

    Attributes:
        name: topic name.
        msgtype: message type (``pkg/msg/Type``), or ``""`` when connections disagree.
        count: number of messages (from the storage's own index).
        connections: rosbags connections that make up the topic.
    """

    name: str
    msgtype: str
    count: int
    connections: tuple[Connection, ...]


class _LenientAnyReader(AnyReader):
    """AnyReader that skips type definitions rosbags cannot parse.

    Used only after the plain AnyReader refused a bag for that reason (e.g. the
    ``srv/..._Event`` definitions of rosbag2 service-event topics): the other
    topics stay readable, and the unparsable types are reported.
    """

    skipped: dict[str, str]

    def _open(self) -> None:
        assert self.stack is not None
        for reader in self.readers:
            self.stack.enter_context(reader)
        connections = [c for r in self.readers for c in r.connections]
        types: dict[str, Any] = {}
        if self.default_typestore is not None:
            types.update(self.default_typestore.fielddefs)
        self.skipped = {}
        seen: set[str] = set()
        for conn in connections:
            if conn.msgdef.format == MessageDefinitionFormat.NONE or conn.msgtype in seen:
                continue
            seen.add(conn.msgtype)
            try:
                if conn.msgdef.format == MessageDefinitionFormat.MSG:
                    parsed = get_types_from_msg(conn.msgdef.data, conn.msgtype)
                else:
                    parsed = {}
                    sep = "=" * 80 + "\n"
                    if conn.msgdef.data.startswith(f"{sep}IDL: "):
                        for block in conn.msgdef.data.split(sep)[1:]:
                            parsed.update(get_types_from_idl(block.split("\n", 1)[1]))
                    else:
                        parsed.update(get_types_from_idl(conn.msgdef.data))
            except Exception as err:  # rosbags raises several kinds on bad definitions
                self.skipped[conn.msgtype] = str(err).strip().splitlines()[0][:80]
                continue
            types.update(parsed)
        store = _get_typestore(Stores.EMPTY)
        store.register(types)
        self.connections = connections
        self.typestore = store


def _explain_open_error(path: Path, message: str) -> str:
    """One line for a reader error: what is wrong with the file and what to try."""
    text = message.strip().splitlines()[0] if message.strip() else "unreadable"
    lower = text.lower()
    if "seems to be empty" in lower:
        return f"{path}: empty file (0 bytes), not a log"
    if "database" in lower or "apsw" in lower or "sqlite" in lower:
        return f"{path}: not a readable rosbag2 sqlite3 database ({text})"
    if "not indexed" in lower:
        return f"{path}: the ROS 1 bag has no index (recording interrupted?); try `rosbag reindex`"
    if "index looks damaged" in lower or "could not read" in lower:
        return (
            f"{path}: the ROS 1 bag is truncated or damaged ({text}); try `rosbag reindex`"
            " on a copy"
        )
    if "end magic" in lower or "truncated" in lower or "footer" in lower:
        return (
            f"{path}: the file looks truncated ({text}); an MCAP can be repaired with"
            " `mcap recover IN -o OUT`"
        )
    if "magic is invalid" in lower or "codec can't decode" in lower:
        kind = "an MCAP" if path.suffix == ".mcap" else "a ROS 1 bag"
        return f"{path}: not {kind} file (its first bytes are wrong)"
    if "profile is not ros2" in lower:
        return f"{path}: an MCAP file but not of the ROS 2 profile (odocov reads ROS 2 CDR MCAP)"
    if "metadata" in lower:
        return f"{path}: bad rosbag2 metadata.yaml ({text})"
    return f"{path}: cannot read this log ({text})"


def _metadata_files(path: Path) -> list[Path] | None:
    """The storage files a bag directory's metadata.yaml lists; None when the bag is
    compressed (then rosbags' directory reader must decompress) or the file is odd."""
    try:
        from ruamel.yaml import YAML  # rosbags' own YAML library

        doc = YAML(typ="safe").load((path / "metadata.yaml").read_text(encoding="utf-8"))
        info = doc["rosbag2_bagfile_information"]
        mode = str(info.get("compression_mode") or "").lower()
        names = [PurePath(str(x)).name for x in info["relative_file_paths"]]
    except Exception:  # let rosbags read it and say what is wrong
        return None
    if mode not in ("", "none") or not names:
        return None
    files = [path / name for name in names]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise LogFormatError(
            f"{path}: metadata.yaml lists storage files that are missing: {', '.join(missing)}"
        )
    return files


def resolve_storage(path: Path) -> tuple[list[Path], list[str]]:
    """The files (or the bag directory) to hand to AnyReader, and notes about the choice.

    Raises:
        LogFormatError: a directory holds no storage files, or two kinds of them
            without a ``metadata.yaml`` to say which bag is meant.
    """
    if not path.is_dir():
        return [path], []
    meta = path / "metadata.yaml"
    if meta.is_file():
        files = _metadata_files(path)
        return (files, []) if files else ([path], [])
    mcaps = sorted(path.glob("*.mcap"), key=_natural_key)
    dbs = sorted(path.glob("*.db3"), key=_natural_key)
    if mcaps and dbs:
        raise LogFormatError(
            f"{path}: holds both .mcap and .db3 files and no metadata.yaml, so which bag is"
            " meant is unclear; pass one storage file as the log"
        )
    files = mcaps or dbs
    if not files:
        raise LogFormatError(f"{path}: no metadata.yaml, .mcap or .db3 files in this directory")
    notes = []
    if len(files) > 1:
        notes.append(
            f"no metadata.yaml: read {len(files)} storage files as one split bag"
            f" ({files[0].name} ... {files[-1].name})"
        )
    return files, notes


class BagSource:
    """An open bag: its topics, type definitions, and raw messages per topic.

    Use as a context manager. ``reader`` is the rosbags AnyReader.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.files, self.notes = resolve_storage(path)
        self.skipped_types: dict[str, str] = {}
        self.reader: AnyReader = self._open()
        self.is2 = bool(self.reader.is2)
        self.topics = self._summarise()

    # -- opening ---------------------------------------------------------

    @property
    def default_store(self) -> Any:
        """Types for bags without definitions (built on first use)."""
        return _default_store()

    def _open(self) -> AnyReader:
        default = None
        while True:
            try:
                reader = AnyReader(self.files, default_typestore=default)
                reader.open()
                return reader
            except AnyReaderError as err:
                text = " ".join(str(a) for a in err.args)
                if "no type definitions" in text.lower() and default is None:
                    default = self.default_store  # an old bag: use the default types
                    continue
                if not ("parse" in text.lower() or "hash mismatch" in text.lower()):
                    raise LogFormatError(_explain_open_error(self.path, text)) from err
                first = err
                break
            except Exception as err:  # damaged files make rosbags raise all sorts
                raise LogFormatError(_explain_open_error(self.path, str(err))) from err
        try:
            lenient = _LenientAnyReader(self.files, default_typestore=self.default_store)
            lenient.open()
        except Exception as err:
            raise LogFormatError(_explain_open_error(self.path, str(first))) from err
        self.skipped_types = dict(lenient.skipped)
        for msgtype, why in sorted(self.skipped_types.items()):
            self.notes.append(f"the type definition of {msgtype} cannot be parsed ({why})")
        return lenient

    def close(self) -> None:
        """Close the files."""
        with suppress(Exception):
            self.reader.close()

    def __enter__(self) -> BagSource:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _summarise(self) -> dict[str, TopicSummary]:
        grouped: dict[str, list[Connection]] = {}
        for conn in self.reader.connections:
            grouped.setdefault(conn.topic, []).append(conn)
        topics = {}
        for name, conns in sorted(grouped.items()):
            types = {normalize_msgtype(c.msgtype) for c in conns}
            topics[name] = TopicSummary(
                name=name,
                msgtype=types.pop() if len(types) == 1 else "",
                count=sum(max(int(c.msgcount), 0) for c in conns),
                connections=tuple(conns),
            )
        return topics

    # -- facts -----------------------------------------------------------

    @property
    def storage(self) -> str:
        """``mcap``, ``sqlite3``, ``ros1`` or ``rosbag2`` (a compressed bag directory)."""
        suffixes = {p.suffix for p in self.files}
        if not self.is2:
            return "ros1"
        if suffixes == {".mcap"}:
            return "mcap"
        if suffixes == {".db3"}:
            return "sqlite3"
        return "rosbag2"

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message [ns], None for a bag without messages."""
        if not self.reader.message_count:
            return None
        return int(self.reader.start_time)

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message [ns], None for a bag without messages."""
        if not self.reader.message_count:
            return None
        return int(self.reader.end_time) - 1

    @property
    def message_count(self) -> int:
        """Messages in the log."""
        return int(self.reader.message_count)

    def _stores(self) -> Iterator[Any]:
        """The bag's own types, then (ROS 2 only) the default types, built only if needed."""
        yield self.reader.typestore
        if self.is2:
            yield self.default_store

    def _store_for(self, msgtype: str) -> Any:
        for store in self._stores():
            if msgtype in store.fielddefs:
                return store
        why = self.skipped_types.get(msgtype)
        extra = f": its definition cannot be parsed ({why})" if why else ""
        raise LogFormatError(f"{self.path}: no type definition for {msgtype}{extra}")

    def fielddefs(self, msgtype: str) -> Any:
        """rosbags field definitions that describe ``msgtype`` (and the types it uses)."""
        return self._store_for(self.reader_msgtype(msgtype)).fielddefs

    def reader_msgtype(self, msgtype: str) -> str:
        """The type name as the typestore knows it (``pkg/Type`` or ``pkg/msg/Type``)."""
        for store in self._stores():
            if msgtype in store.fielddefs:
                return msgtype
            parts = msgtype.split("/")
            short = f"{parts[0]}/{parts[-1]}"
            if short in store.fielddefs:
                return short
        return msgtype

    def deserializer(self, msgtype: str) -> Callable[[bytes], object]:
        """raw bytes -> message object, for one type (errors become LogFormatError)."""
        name = self.reader_msgtype(msgtype)
        store = self._store_for(name)
        func = store.deserialize_cdr if self.is2 else store.deserialize_ros1

        def deserialize(data: bytes) -> object:
            try:
                return func(data, name)
            except Exception as err:
                raise LogFormatError(
                    f"{self.path}: a {msgtype} message cannot be decoded ({err})"
                ) from err

        return deserialize

    # -- messages ----------------------------------------------------------

    def first_message(self, topic: str) -> object | None:
        """The first message of a topic (deserialised), None when it has none."""
        info = self.topics[topic]
        if info.count == 0:
            return None
        if self.storage == "mcap":  # one chunk with numpy beats rosbags' chunk walk
            for batch in self.batches(topic):
                if len(batch):
                    first = int(np.argmin(batch.t_ns))
                    return self.deserializer(info.msgtype)(batch.message(first))
            return None
        try:
            for conn, _, data in self.reader.messages(connections=list(info.connections)):
                return self.deserializer(conn.msgtype)(data)
        except LogFormatError:
            raise
        except Exception as err:
            raise LogFormatError(f"{self.path}: cannot read topic {topic} ({err})") from err
        return None

    def batches(self, topic: str) -> Iterator[RawBatch]:
        """Every message of a topic as raw batches (storage order within a file).

        Raises:
            LogFormatError: the storage is damaged.
        """
        info = self.topics[topic]
        if not info.connections:
            return
        by_file: dict[int, list[Connection]] = {}
        for conn in info.connections:
            by_file.setdefault(id(conn.owner), []).append(conn)
        for conns in by_file.values():
            owner = conns[0].owner
            file = Path(getattr(owner, "path", ""))
            try:
                source = self._fast_source(file, owner, conns)
            except FastPathUnavailable:
                source = None
            try:
                yield from source if source is not None else self._general(conns)
            except Exception as err:
                text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
                raise LogFormatError(
                    f"{self.path}: topic {topic}: {file.name or 'the bag'} is damaged ({text})"
                ) from err

    def _fast_source(
        self, file: Path, owner: Any, conns: list[Connection]
    ) -> Iterator[RawBatch] | None:
        if not file.is_file():
            return None
        if self.is2 and file.suffix == ".mcap":
            return _mcap_batches(file, conns)
        if self.is2 and file.suffix == ".db3":
            return _sqlite_batches(file, conns)
        if not self.is2:
            return _ros1_batches(file, owner, conns)
        return None

    def _general(self, conns: list[Connection]) -> Iterator[RawBatch]:
        times: list[int] = []
        datas: list[bytes] = []
        for _, t_ns, data in self.reader.messages(connections=conns):
            times.append(t_ns)
            datas.append(data)
            if len(datas) >= BATCH_SIZE:
                yield RawBatch.from_messages(times, datas)
                times, datas = [], []
        if datas:
            yield RawBatch.from_messages(times, datas)

    def time_range(self, topic: str) -> tuple[int, int] | None:
        """(first, last) log time of a topic [ns] when cheap to learn, else None."""
        info = self.topics[topic]
        if info.count == 0:
            return None
        lows, highs = [], []
        for conn in info.connections:
            owner = conn.owner
            file = Path(getattr(owner, "path", ""))
            try:
                if self.is2 and file.suffix == ".mcap" and file.is_file():
                    rng = _mcap_time_range(file, conn.topic)
                elif self.is2 and file.suffix == ".db3" and file.is_file():
                    rng = _sqlite_time_range(file, conn.id)
                elif not self.is2:
                    index = getattr(owner, "indexes", {}).get(conn.id)
                    rng = (index[0].time, index[-1].time) if index else None
                else:
                    return None
            except Exception:
                return None
            if rng is not None:
                lows.append(rng[0])
                highs.append(rng[1])
        if not lows:
            return None
        return int(min(lows)), int(max(highs))


# -- MCAP ------------------------------------------------------------------


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    if compression == "zstd":
        import zstandard

        return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    raise FastPathUnavailable(f"chunk compression {compression!r}")


def _mcap_summary(file: Path) -> Any:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    with file.open("rb") as handle:
        try:
            summary = make_reader(handle).get_summary()
        except (McapError, struct.error, ValueError, EOFError) as err:
            raise FastPathUnavailable(str(err)) from err
    if summary is None or not summary.chunk_indexes:
        raise FastPathUnavailable("no summary or no chunk index")
    return summary


def _mcap_channel_ids(summary: Any, conns: Sequence[Connection]) -> set[int]:
    wanted = {(c.topic, normalize_msgtype(c.msgtype)) for c in conns}
    ids = set()
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        name = normalize_msgtype(schema.name) if schema is not None else ""
        if (channel.topic, name) in wanted:
            ids.add(int(channel.id))
    return ids


def _read_message_index(handle: Any, offset: int, channel: int) -> npt.NDArray[np.uint64]:
    """(k, 2) [log_time, offset in chunk] of one MessageIndex record."""
    handle.seek(offset)
    head = handle.read(15)
    if len(head) != 15 or head[0] != 0x07:
        raise FastPathUnavailable("bad message index record")
    (cid,) = struct.unpack_from("<H", head, 9)
    (size,) = struct.unpack_from("<I", head, 11)
    if cid != channel or size % 16:
        raise FastPathUnavailable("bad message index record")
    body = handle.read(size)
    if len(body) != size:
        raise FastPathUnavailable("truncated message index")
    return np.frombuffer(body, dtype="<u8").reshape(-1, 2)


def _read_chunk(handle: Any, index: Any) -> bytes:
    handle.seek(index.chunk_start_offset)
    record = handle.read(index.chunk_length)
    if len(record) != index.chunk_length or record[0] != 0x06:
        raise LogFormatError(f"MCAP chunk at offset {index.chunk_start_offset} is truncated")
    _, _, usize, crc = struct.unpack_from("<QQQI", record, 9)
    (clen,) = struct.unpack_from("<I", record, 37)
    compression = record[41 : 41 + clen].decode()
    (rlen,) = struct.unpack_from("<Q", record, 41 + clen)
    start = 49 + clen
    data = _decompress(record[start : start + rlen], compression, usize)
    if len(data) != usize:
        raise LogFormatError(f"MCAP chunk at offset {index.chunk_start_offset}: size mismatch")
    if crc and zlib.crc32(data) != crc:
        raise LogFormatError(f"MCAP chunk at offset {index.chunk_start_offset}: checksum mismatch")
    return data


def _walk_chunk(data: bytes, channels: set[int]) -> tuple[list[int], list[int]]:
    """Offsets and log times of the message records of ``channels`` in a chunk."""
    offsets, times = [], []
    pos, end = 0, len(data)
    unpack = struct.unpack_from
    while pos + 9 <= end:
        opcode = data[pos]
        (size,) = unpack("<Q", data, pos + 1)
        if opcode == 0x05 and size >= 22:
            (cid,) = unpack("<H", data, pos + 9)
            if cid in channels:
                offsets.append(pos)
                times.append(unpack("<Q", data, pos + 15)[0])
        pos += 9 + size
    return offsets, times


def _mcap_batches(file: Path, conns: Sequence[Connection]) -> Iterator[RawBatch]:
    summary = _mcap_summary(file)
    channels = _mcap_channel_ids(summary, conns)
    if not channels:
        raise FastPathUnavailable("channels not found")
    for compression in {index.compression for index in summary.chunk_indexes}:
        if compression not in ("", "lz4", "zstd"):
            raise FastPathUnavailable(f"chunk compression {compression!r}")
        try:
            __import__({"": "zlib", "lz4": "lz4.frame", "zstd": "zstandard"}[compression])
        except ImportError as err:
            raise FastPathUnavailable(f"no decompressor for {compression}") from err
    return _mcap_iter(file, summary, channels)


def _mcap_iter(file: Path, summary: Any, channels: set[int]) -> Iterator[RawBatch]:
    chunk_indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    with file.open("rb") as handle:
        for index in chunk_indexes:
            here = [c for c in channels if c in index.message_index_offsets]
            if index.message_index_offsets and not here:
                continue
            data = _read_chunk(handle, index)
            if here:
                entries = np.concatenate(
                    [_read_message_index(handle, index.message_index_offsets[c], c) for c in here]
                )
                offsets = entries[:, 1].astype(np.int64)
                t_ns = entries[:, 0].astype(np.int64)
            else:  # a chunk without message indexes: walk its records
                offs, times = _walk_chunk(data, channels)
                offsets = np.asarray(offs, dtype=np.int64)
                t_ns = np.asarray(times, dtype=np.uint64).astype(np.int64)
            if offsets.size == 0:
                continue
            order = np.lexsort((offsets, t_ns))  # time order, ties in record order
            offsets, t_ns = offsets[order], t_ns[order]
            buf = np.frombuffer(data, dtype=np.uint8)
            if offsets.min() < 0 or offsets.max() + 31 > buf.size:
                raise LogFormatError("a message index points outside its chunk")
            if np.any(buf[offsets] != 0x05):
                raise LogFormatError("a message index does not point at a message")
            size = buf[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").reshape(-1)
            lengths = size.astype(np.int64) - 22
            starts = offsets + 31
            if np.any(lengths < 0) or np.any(starts + lengths > buf.size):
                raise LogFormatError("a message record runs past its chunk")
            yield RawBatch(t_ns, buf, starts, lengths)


def _mcap_time_range(file: Path, topic: str) -> tuple[int, int] | None:
    summary = _mcap_summary(file)
    ids = {c.id for c in summary.channels.values() if c.topic == topic}
    lows, highs = [], []
    with file.open("rb") as handle:
        for index in summary.chunk_indexes:
            for cid in ids & set(index.message_index_offsets):
                entries = _read_message_index(handle, index.message_index_offsets[cid], cid)
                if entries.size:
                    lows.append(int(entries[:, 0].min()))
                    highs.append(int(entries[:, 0].max()))
    if not lows:
        return None
    return min(lows), max(highs)


# -- sqlite3 -----------------------------------------------------------------


def _sqlite_connect(file: Path) -> sqlite3.Connection:
    try:
        return sqlite3.connect(f"{file.resolve().as_uri()}?mode=ro&immutable=1", uri=True)
    except sqlite3.Error as err:
        raise FastPathUnavailable(str(err)) from err


def _sqlite_topic_ids(con: sqlite3.Connection, conns: Sequence[Connection]) -> list[int]:
    wanted = {(c.topic, normalize_msgtype(c.msgtype)) for c in conns}
    rows = con.execute("SELECT id, name, type FROM topics").fetchall()
    return [int(i) for i, name, typ in rows if (name, normalize_msgtype(typ)) in wanted]


def _sqlite_batches(file: Path, conns: Sequence[Connection]) -> Iterator[RawBatch]:
    """Batches of one topic of a sqlite3 storage file."""
    con = _sqlite_connect(file)
    try:
        ids = _sqlite_topic_ids(con, conns)
        if not ids:
            raise FastPathUnavailable("topic ids not found")
        marks = ",".join("?" * len(ids))
        (encoding,) = con.execute("PRAGMA encoding").fetchone()
        lo, hi = con.execute("SELECT MIN(id), MAX(id) FROM messages").fetchone()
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
        return _sqlite_rows(con, ids)
    span = int(np.clip(SQLITE_QUERY_BYTES // max(int(first[0] or 1), 1), 64, BATCH_SIZE))
    return _sqlite_concat(con, ids, int(lo), int(hi), span)


def _sqlite_concat(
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


def _sqlite_rows(con: sqlite3.Connection, ids: list[int]) -> Iterator[RawBatch]:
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


def _sqlite_time_range(file: Path, topic_id: int) -> tuple[int, int] | None:
    con = _sqlite_connect(file)
    try:
        row = con.execute(
            "SELECT MIN(timestamp), MAX(timestamp) FROM messages WHERE topic_id = ?", (topic_id,)
        ).fetchone()
    finally:
        con.close()
    if row is None or row[0] is None:
        return None
    return int(row[0]), int(row[1])


# -- ROS 1 -------------------------------------------------------------------


def _ros1_header_fields(data: bytes, start: int, size: int) -> dict[bytes, tuple[int, int]]:
    """name -> (value offset, value length) of a ROS 1 record header."""
    fields = {}
    pos, end = start, start + size
    while pos + 4 <= end:
        (flen,) = struct.unpack_from("<I", data, pos)
        pos += 4
        item = data[pos : pos + flen]
        eq = item.find(b"=")
        if eq < 0 or pos + flen > end:
            raise LogFormatError("damaged ROS 1 record header")
        fields[bytes(item[:eq])] = (pos + eq + 1, flen - eq - 1)
        pos += flen
    return fields


def _ros1_records(data: bytes, offsets: IntArray) -> tuple[IntArray, IntArray]:
    """(starts, lengths) of the message data of the MSGDATA records at ``offsets``.

    Records with the same header layout as the first are located with numpy;
    others (a connection record in front, another field order) one by one.
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    n = offsets.size
    starts = np.zeros(n, dtype=np.int64)
    lengths = np.zeros(n, dtype=np.int64)
    if n == 0:
        return starts, lengths
    first = int(offsets[0])
    (hlen,) = struct.unpack_from("<I", data, first)
    fields = _ros1_header_fields(data, first + 4, hlen)
    op_at = fields.get(b"op", (-1, 0))[0]
    fast = np.zeros(n, dtype=bool)
    if op_at >= 0 and data[op_at] == 0x02 and offsets.max() + 4 + hlen + 4 <= buf.size:
        hl = buf[offsets[:, None] + np.arange(4)].copy().view("<u4").reshape(-1)
        rel = op_at - first
        fast = (hl == hlen) & (buf[offsets + rel] == 0x02)
        name_rel = op_at - 3 - first  # the bytes 'op=' in front of the value
        fast &= np.all(
            buf[offsets[:, None] + name_rel + np.arange(3)] == np.frombuffer(b"op=", np.uint8),
            axis=1,
        )
        good = offsets[fast]
        dl = buf[(good + 4 + hlen)[:, None] + np.arange(4)].copy().view("<u4").reshape(-1)
        starts[fast] = good + 8 + hlen
        lengths[fast] = dl
    for i in np.flatnonzero(~fast):
        pos = int(offsets[i])
        while True:  # skip connection records in front of the message, as rosbags does
            (size,) = struct.unpack_from("<I", data, pos)
            fields = _ros1_header_fields(data, pos + 4, size)
            op = data[fields[b"op"][0]] if b"op" in fields else -1
            (dlen,) = struct.unpack_from("<I", data, pos + 4 + size)
            if op == 0x07:
                pos += 8 + size + dlen
                continue
            if op != 0x02:
                raise LogFormatError("a ROS 1 index entry does not point at message data")
            starts[i] = pos + 8 + size
            lengths[i] = dlen
            break
    if np.any(starts + lengths > buf.size):
        raise LogFormatError("a ROS 1 message runs past its chunk")
    return starts, lengths


def _ros1_batches(file: Path, owner: Any, conns: Sequence[Connection]) -> Iterator[RawBatch]:
    indexes = getattr(owner, "indexes", None)
    chunks = getattr(owner, "chunks", None)
    if not isinstance(indexes, dict) or not isinstance(chunks, dict):
        raise FastPathUnavailable("rosbags internals changed")
    lists = [indexes.get(c.id, []) for c in conns]
    count = sum(len(x) for x in lists)
    if count == 0:
        return iter(())
    first = next(x[0] for x in lists if x)
    if getattr(first, "_fields", None) != ("time", "chunk_pos", "offset"):
        raise FastPathUnavailable("rosbags internals changed")
    try:
        # IndexData is a (time, chunk_pos, offset) tuple: flatten without per-entry objects.
        flat = itertools.chain.from_iterable(itertools.chain.from_iterable(lists))
        table = np.fromiter(flat, dtype=np.int64, count=3 * count).reshape(-1, 3)
        details = {pos: (c.datapos, c.datasize, c.decompressor) for pos, c in chunks.items()}
    except (AttributeError, TypeError, ValueError) as err:
        raise FastPathUnavailable("rosbags internals changed") from err
    return _ros1_iter(file, table, details)


def _ros1_iter(
    file: Path, table: IntArray, details: dict[int, tuple[int, int, Callable[[bytes], bytes]]]
) -> Iterator[RawBatch]:
    # Group by chunk (chunks in file order), time order inside each chunk.
    order = np.lexsort((table[:, 2], table[:, 0], table[:, 1]))
    table = table[order]
    cuts = np.flatnonzero(np.diff(table[:, 1])) + 1
    with file.open("rb") as handle:
        for rows in np.split(table, cuts):
            chunk_pos = int(rows[0, 1])
            datapos, datasize, decompressor = details[int(chunk_pos)]
            handle.seek(datapos)
            raw = handle.read(datasize)
            if len(raw) != datasize:
                raise LogFormatError(f"chunk at {chunk_pos} is truncated")
            data = decompressor(raw)
            starts, lengths = _ros1_records(data, rows[:, 2])
            yield RawBatch(rows[:, 0].copy(), np.frombuffer(data, dtype=np.uint8), starts, lengths)
