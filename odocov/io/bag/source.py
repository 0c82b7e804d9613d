"""Open a robot log with rosbags and hand out the raw messages of a topic, fast.

Every bag goes through rosbags' :class:`~rosbags.highlevel.AnyReader` (topics,
types, counts, type definitions, and the general message path). The storage
files of the topics odocov decodes are read by a raw back end beside it, picked
by file suffix from :data:`STORAGES` (one module per storage: MCAP indexes,
sqlite3 queries, the ROS 1 chunk index; see :mod:`odocov.io.bag.storage`).
Anything a back end does not recognise (no summary, an unknown compression, odd
records) goes through ``AnyReader.messages`` instead; results are equal.

Traps handled here (see the real bags in ``tests/data``): a ROS 2 directory is opened
through its storage files, not through ``metadata.yaml`` (whose topic ids may
be ordered differently from the storage's), unless the bag is compressed (then
rosbags' directory reader opens it, and :data:`DIRECTORY` reads the files it opened);
split bags and bags without ``metadata.yaml`` are a list of storage files; a
type definition rosbags cannot parse (service events) only makes that type
undecodable instead of the whole bag unreadable.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Iterable, Iterator
from contextlib import suppress
from dataclasses import dataclass
from pathlib import Path, PurePath
from types import TracebackType
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _get_typestore

from odocov.errors import LogFormatError
from odocov.io.bag.fastdecode import RawBatch
from odocov.io.bag.storage import BATCH_SIZE, FastPathUnavailable, Storage, normalize_msgtype
from odocov.io.bag.storage_directory import DirectoryStorage
from odocov.io.bag.storage_mcap import McapStorage
from odocov.io.bag.storage_ros1 import Ros1Reader, Ros1Storage
from odocov.io.bag.storage_sqlite3 import CountingSqlite3Reader, Sqlite3Storage

#: Types for ROS 2 bags that carry no definitions (sqlite3 bags before Iron). The
#: common messages (JointState, Odometry, poses, std_msgs) are the same in every distro.
DEFAULT_STORE = Stores.ROS2_HUMBLE

#: The raw back end of each storage file suffix. AnyReader reads a ``.bag`` as ROS 1
#: and anything else as ROS 2, so the suffix decides both.
STORAGES: dict[str, Storage] = {
    ".mcap": McapStorage(),
    ".db3": Sqlite3Storage(),
    ".bag": Ros1Storage(),
}


def _file_storage(file: Path) -> Storage | None:
    return STORAGES.get(file.suffix) if file.is_file() else None


#: The raw back end of a compressed bag directory (its files by their own back ends).
DIRECTORY = DirectoryStorage(_file_storage)


def storage_of(file: Path) -> Storage | None:
    """The raw back end for a storage file or a compressed bag directory (which
    AnyReader is given only then, :func:`resolve_storage`), None for an unknown suffix."""
    if file.is_dir():
        return DIRECTORY
    return _file_storage(file)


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


def _odocov_readers(reader: AnyReader) -> AnyReader:
    """``reader`` (not yet open) with odocov's readers in place of two of rosbags'.

    ROS 1 (:class:`Ros1Reader`): rosbags' own keeps a Python tuple per message; odocov's
    reads the index records of a chunk when it reads the chunk, and reads bags without
    an index. sqlite3 (:class:`CountingSqlite3Reader`): the same connections and
    metadata, counted in one scan instead of a join (0.39 s to 0.08 s for 1 M messages).
    """
    if not reader.is2:
        reader.readers = [Ros1Reader(Path(str(path))) for path in reader.paths]
        return reader
    for bag in reader.readers:
        storage = getattr(bag, "storage", None)
        if type(storage) is Sqlite3Reader:
            bag.storage = CountingSqlite3Reader(storage.path)  # type: ignore[union-attr]
        elif isinstance(storage, DirectoryReader):  # its storages are made when it opens
            plugins = dict(storage.STORAGE_PLUGINS)
            if plugins.get("sqlite3") is Sqlite3Reader:
                plugins["sqlite3"] = CountingSqlite3Reader
                storage.STORAGE_PLUGINS = plugins
    return reader


def _explain_open_error(path: Path, message: str) -> str:
    """One line for a reader error: what is wrong with the file and what to try."""
    text = message.strip().splitlines()[0] if message.strip() else "unreadable"
    lower = text.lower()
    if "seems to be empty" in lower:
        return f"{path}: empty file (0 bytes), not a log"
    if "database" in lower or "apsw" in lower or "sqlite" in lower:
        return f"{path}: not a readable rosbag2 sqlite3 database ({text})"
    if "index looks damaged" in lower or "could not read" in lower:
        return f"{path}: the ROS 1 bag is truncated or damaged ({text})"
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
                reader = _odocov_readers(AnyReader(self.files, default_typestore=default))
                reader.open()
                self._ros1_notes(reader)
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
            _odocov_readers(lenient).open()
            self._ros1_notes(lenient)
        except Exception as err:
            raise LogFormatError(_explain_open_error(self.path, str(first))) from err
        self.skipped_types = dict(lenient.skipped)
        for msgtype, why in sorted(self.skipped_types.items()):
            self.notes.append(f"the type definition of {msgtype} cannot be parsed ({why})")
        return lenient

    def _ros1_notes(self, reader: AnyReader) -> None:
        for part in reader.readers:
            note = getattr(part, "note", None)
            if note:
                name = Path(getattr(part, "path", "")).name
                self.notes.append(f"{name}: {note}" if len(reader.readers) > 1 else note)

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
        backends = {storage_of(p) for p in self.files}
        only = backends.pop() if len(backends) == 1 else None
        return only.name if only is not None else "rosbag2"

    @property
    def start_ns(self) -> int | None:
        """Log time of the first message [ns], None for a bag without messages (or
        without time stamps)."""
        if not self._timed:
            return None
        return int(self.reader.start_time)

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message [ns], None for a bag without messages (or
        without time stamps)."""
        if not self._timed:
            return None
        return int(self.reader.end_time) - 1

    @property
    def _timed(self) -> bool:
        """Whether the bag has messages and a time range (rosbags gives an empty range,
        start after end, for a storage whose messages carry no time stamps)."""
        reader = self.reader
        return bool(reader.message_count) and int(reader.start_time) < int(reader.end_time)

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
        backends = {storage_of(p) for p in self.files}
        if all(b is not None and b.first_batch_is_cheap for b in backends):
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
        for file, owner, conns in _by_file(self.topics[topic].connections):
            backend = storage_of(file)
            source = None
            if backend is not None:
                try:
                    source = backend.batches(file, owner, conns)
                except FastPathUnavailable:
                    source = None
            try:
                yield from source if source is not None else self._general(conns)
            except Exception as err:
                text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
                raise LogFormatError(
                    f"{self.path}: topic {topic}: {file.name or 'the bag'} is damaged ({text})"
                ) from err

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
        for file, owner, conns in _by_file(info.connections):
            backend = storage_of(file)
            if backend is None:
                return None
            try:
                span = backend.time_range(file, owner, conns)
            except Exception:  # a damaged storage: the rate is then estimated elsewhere
                return None
            if span is not None:
                lows.append(span[0])
                highs.append(span[1])
        if not lows:
            return None
        return int(min(lows)), int(max(highs))


def _by_file(conns: Iterable[Connection]) -> list[tuple[Path, object, list[Connection]]]:
    """The connections grouped by the storage file that holds them: (file, owner, conns)."""
    groups: dict[int, list[Connection]] = {}
    for conn in conns:
        groups.setdefault(id(conn.owner), []).append(conn)
    return [
        (Path(getattr(group[0].owner, "path", "")), group[0].owner, group)
        for group in groups.values()
    ]
