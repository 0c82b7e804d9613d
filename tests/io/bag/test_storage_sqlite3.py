"""The sqlite3 back end: a database that is not UTF-8 (rows one by one, same messages),
and opening a file with odocov's counting queries (what rosbags' own reader gives)."""

from __future__ import annotations

import sqlite3
from contextlib import closing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader

from odocov.errors import LogFormatError
from odocov.io import read_log
from odocov.io.bag.source import BagSource
from odocov.io.bag.storage_sqlite3 import CountingSqlite3Reader, Sqlite3Storage
from odocov.io.bag.writer import write_bag
from tests.io.bags import Kit, general, raw, samples, storage_file


def utf16_copy(db3: Path, target: Path) -> Path:
    """The same tables and rows in a UTF-16 database (where TEXT would not keep BLOB bytes)."""
    target.parent.mkdir(parents=True)
    with closing(sqlite3.connect(db3)) as src, closing(sqlite3.connect(target)) as out:
        out.execute('PRAGMA encoding = "UTF-16le"')
        tables = src.execute("SELECT name, sql FROM sqlite_master WHERE type = 'table'")
        for name, sql in tables.fetchall():
            out.execute(sql)
            rows = src.execute(f"SELECT * FROM {name}").fetchall()
            if rows:
                marks = ",".join("?" * len(rows[0]))
                out.executemany(f"INSERT INTO {name} VALUES ({marks})", rows)
        indexes = src.execute("SELECT sql FROM sqlite_master WHERE type = 'index' AND sql NOT NULL")
        for (sql,) in indexes.fetchall():
            out.execute(sql)
        out.commit()
        assert out.execute("PRAGMA encoding").fetchone() == ("UTF-16le",)
    return target


def test_a_utf16_database_is_read_row_by_row(kit: Kit) -> None:
    log = kit.sample_log(n=300)
    db3 = next(write_bag(log, kit.tmp_path / "bag", "ros2-sqlite3", "ticks").glob("*.db3"))
    copy = utf16_copy(db3, kit.tmp_path / "utf16" / "run.db3")
    with BagSource(db3) as bag, BagSource(copy) as other:
        file, owner, conns = storage_file(bag, "/wheel/left_ticks")
        expected = raw(Sqlite3Storage().batches(file, owner, conns))
        file, owner, conns = storage_file(other, "/wheel/left_ticks")
        assert raw(Sqlite3Storage().batches(file, owner, conns)) == expected
        assert other.time_range("/wheel/left_ticks") == bag.time_range("/wheel/left_ticks")
    assert len(expected) == 300
    assert (samples(read_log(copy)).left == samples(log).left).all()


def test_windows_of_row_ids_give_every_message_once_in_order(
    kit: Kit, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The messages of a topic read in many windows (of at least 64 rows, the rows of
    both tick topics taking turns) are those of one window, and rosbags' own."""
    log = kit.sample_log(n=700)
    db3 = next(write_bag(log, kit.tmp_path / "bag", "ros2-sqlite3", "ticks").glob("*.db3"))
    with BagSource(db3) as bag:
        file, owner, conns = storage_file(bag, "/wheel/left_ticks")
        whole = list(Sqlite3Storage().batches(file, owner, conns))
        monkeypatch.setattr("odocov.io.bag.storage_sqlite3.QUERY_BYTES", 1)
        windows = list(Sqlite3Storage().batches(file, owner, conns))
        assert len(whole) == 1 and len(windows) > 10
        assert raw(windows) == raw(whole) == sorted(general(bag, conns))
        assert len(raw(whole)) == 700


@pytest.mark.parametrize("indexed", [True, False])
def test_a_topics_time_range_is_its_first_and_last_stamp_in_any_row_order(
    tmp_path: Path, indexed: bool
) -> None:
    """The ends of the timestamp index (or, without it, a scan): rows written out of time
    order, a sparse topic met only well inside the table, a topic of one message."""
    rng = np.random.default_rng(9)
    stamps = rng.permutation(5000) * 1000 + 17  # rows out of time order
    topic = np.where(np.arange(5000) % 97 == 5, 2, 1)
    topic[(stamps > 2_000_000) & (stamps < 2_003_000)] = 3  # a few rows mid-table in time
    db3 = handmade(
        tmp_path / "run.db3", 4, True, list(zip(topic.tolist(), stamps.tolist(), strict=True))
    )
    with closing(sqlite3.connect(db3)) as db:
        db.execute("INSERT INTO messages(topic_id, timestamp, data) VALUES (4, 123456789, x'00')")
        if not indexed:
            db.execute("DROP INDEX timestamp_idx")
        db.commit()
    reader = CountingSqlite3Reader(db3)
    reader.open()
    try:
        for k in (1, 2, 3, 4):
            conns = [c for c in reader.connections if c.topic == f"/topic_{k}"]
            expected = (123456789, 123456789)
            if k < 4:
                mine = stamps[topic == k]
                expected = (int(mine.min()), int(mine.max()))
            assert Sqlite3Storage().time_range(db3, reader, conns) == expected
    finally:
        reader.close()


# --- opening: odocov's counting queries give what rosbags' own reader gives ---------------

REAL_DB3 = sorted((Path(__file__).resolve().parents[2] / "data").rglob("*.db3"))


def opened(reader_class: type[Sqlite3Reader], db3: Path) -> tuple[Any, ...]:
    """Schema, message types, metadata and connections (without their owner) of a file."""
    reader = reader_class(db3)
    reader.open()
    try:
        conns = [c._replace(owner=None) for c in reader.connections]
        return reader.schema, reader.msgtypes, reader.metadata, conns
    finally:
        reader.close()


def handmade(path: Path, topics: int, qos: bool, messages: list[tuple[int, int]]) -> Path:
    """A .db3 file written with sqlite3: ``topics`` topics (schema 1 without ``qos``, else
    2), and messages (topic id, time stamp) with a few bytes each."""
    with closing(sqlite3.connect(path)) as db:
        extra = ", offered_qos_profiles TEXT NOT NULL" if qos else ""
        db.execute(
            "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,"
            f" serialization_format TEXT NOT NULL{extra})"
        )
        db.execute(
            "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL,"
            " timestamp INTEGER NOT NULL, data BLOB NOT NULL)"
        )
        db.execute("CREATE INDEX timestamp_idx ON messages (timestamp ASC)")
        for i in range(1, topics + 1):
            row = [i, f"/topic_{i}", "std_msgs/msg/Int32", "cdr"]
            row += ["[]"] if qos else []
            db.execute(f"INSERT INTO topics VALUES ({','.join('?' * len(row))})", row)
        db.executemany(
            "INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)",
            [(topic, t, b"\x00\x01\x00\x00\x07\x00\x00\x00") for topic, t in messages],
        )
        db.commit()
    return path


@pytest.mark.parametrize("db3", REAL_DB3, ids=[p.parent.name for p in REAL_DB3])
def test_opening_a_real_file_gives_what_rosbags_gives(db3: Path) -> None:
    ours = opened(CountingSqlite3Reader, db3)
    assert ours == opened(Sqlite3Reader, db3)
    assert sum(c.msgcount for c in ours[3]) > 0


def test_opening_handmade_files_gives_what_rosbags_gives(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    spread = [(1 + i % 3, 10 * i) for i in range(50)]
    shuffled = zip(rng.integers(1, 13, 400), rng.permutation(400), strict=True)
    cases = {
        "schema1": handmade(tmp_path / "s1.db3", 3, False, spread),
        "empty": handmade(tmp_path / "empty.db3", 2, True, []),
        # messages of a topic id that the topics table does not list (counted in the total)
        "orphans": handmade(tmp_path / "orphans.db3", 2, True, [(1, 5), (2, 7), (9, 3), (9, 11)]),
        # more topics than one scan counts: a GROUP BY, out of time order
        "many": handmade(
            tmp_path / "many.db3", 12, True,
            [(int(k), int(t)) for k, t in shuffled],
        ),
    }  # fmt: skip
    for name, db3 in cases.items():
        ours = opened(CountingSqlite3Reader, db3)
        assert ours == opened(Sqlite3Reader, db3), name
    _, _, metadata, conns = opened(CountingSqlite3Reader, cases["orphans"])
    assert [c.msgcount for c in conns] == [1, 1] and metadata.message_count == 4
    assert (metadata.start_time, metadata.end_time) == (3, 12)
    assert opened(CountingSqlite3Reader, cases["schema1"])[0] == 1
    assert opened(CountingSqlite3Reader, cases["empty"])[2].message_count == 0


def test_a_bag_is_opened_with_the_counting_reader(kit: Kit) -> None:
    log = kit.sample_log(n=120)
    bag = write_bag(log, kit.tmp_path / "bag", "ros2-sqlite3", "ticks")
    for path in (bag, next(bag.glob("*.db3"))):
        with BagSource(path) as source:
            storages = [r.storage for r in source.reader.readers]  # type: ignore[union-attr]
            assert [type(s) for s in storages] == [CountingSqlite3Reader]
            counts = {c.topic: c.msgcount for c in source.reader.connections}
            assert counts["/wheel/left_ticks"] == 120
    not_db = kit.tmp_path / "nothing.db3"
    not_db.write_bytes(b"not a database at all" * 10)
    with pytest.raises(LogFormatError, match=r"nothing\.db3"):
        BagSource(not_db)
