"""Opening bags: storage files of a bag directory, split bags, damaged and foreign files."""

from __future__ import annotations

import shutil
import sqlite3
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2.reader import DirectoryReader
from rosbags.rosbag2.storage_mcap import McapReader

from odocov.errors import LogFormatError, OdocovError
from odocov.io import LogKind, detect_kind, read_log
from odocov.io.bag.source import DIRECTORY, BagSource, storage_of
from odocov.io.bag.storage_sqlite3 import CountingSqlite3Reader
from odocov.io.bag.writer import write_bag
from odocov.log import EncoderSamples, Log
from tests.io.bags import INT32, Kit, Stream, error_line, general, raw, samples, storage_file


@pytest.mark.parametrize(
    ("fmt", "name", "storage"),
    [("mcap", "r.mcap", "mcap"), ("ros2-sqlite3", "r", "sqlite3"), ("ros1", "r.bag", "ros1")],
)
def test_storage_and_first_message(kit: Kit, fmt: str, name: str, storage: str) -> None:
    log = kit.sample_log(n=30, t0=2.0)
    with BagSource(write_bag(log, kit.tmp_path / name, fmt, "ticks")) as bag:
        assert bag.storage == storage
        assert bag.is2 == (fmt != "ros1")
        first = bag.first_message("/wheel/left_ticks")
        assert first.data == samples(log).left[0]  # type: ignore[attr-defined]
        assert bag.start_ns == 2_000_000_000
        assert bag.message_count == 2 * 30 + 3  # two tick topics, three fixes


def test_ros2_directory_file_and_direct_storage_file(kit: Kit) -> None:
    log = kit.sample_log(n=50)
    bagdir = write_bag(log, kit.tmp_path / "bag", "ros2-sqlite3", "ticks")
    assert detect_kind(bagdir) is LogKind.ROS2
    db3 = next(bagdir.glob("*.db3"))
    np.testing.assert_array_equal(samples(read_log(bagdir)).left, samples(read_log(db3)).left)
    with BagSource(bagdir) as bag:
        assert bag.files == [db3]  # opened through the storage file metadata.yaml lists


def test_directory_without_metadata_is_a_split_bag(kit: Kit) -> None:
    """Storage files without metadata.yaml are read as one bag (rolling reindex case)."""
    enc = samples(kit.sample_log(n=300))
    parts = kit.tmp_path / "parts"
    parts.mkdir()
    for i, (a, b) in enumerate([(0, 100), (100, 200), (200, 300)]):
        piece = Log("p", EncoderSamples(enc.t_s[a:b], enc.left[a:b], enc.right[a:b]))
        path = write_bag(piece, kit.tmp_path / f"p{i}.mcap", "mcap", "ticks")
        shutil.move(path, parts / f"run_{i}.mcap")
    back = read_log(parts)
    np.testing.assert_array_equal(samples(back).left, enc.left)
    assert any("split bag" in n for n in back.notes)


def test_directory_with_two_storage_kinds_is_refused(kit: Kit) -> None:
    log = kit.sample_log(n=10)
    mixed = kit.tmp_path / "mixed"
    mixed.mkdir()
    shutil.move(write_bag(log, kit.tmp_path / "a.mcap", "mcap", "ticks"), mixed / "a.mcap")
    db = write_bag(log, kit.tmp_path / "b", "ros2-sqlite3", "ticks")
    shutil.move(next(db.glob("*.db3")), mixed / "b.db3")
    with pytest.raises(OdocovError, match=r"both \.mcap and \.db3"):
        read_log(mixed)


@pytest.mark.parametrize("fmt", ["mcap-dir", "sqlite3"])
@pytest.mark.parametrize("mode", ["file", "message"])
def test_a_compressed_ros2_bag_is_read_through_its_storage_files(
    kit: Kit, mode: str, fmt: str
) -> None:
    """rosbags' directory reader opens it (and decompresses the files of ``file``
    compression); the directory back end reads the files it opened with their own back
    ends and decompresses ``message`` frames itself: the messages rosbags gives, and the
    sqlite3 files through odocov's counting reader."""
    ros = kit.ros(False)
    enc = samples(kit.sample_log(n=200))
    stamps = [kit.ns(float(t)) for t in enc.t_s]
    streams: list[Stream] = [
        (
            topic,
            INT32,
            [(t, ros.integer(INT32, int(c))) for t, c in zip(stamps, counts, strict=True)],
        )
        for topic, counts in (("/left_ticks", enc.left), ("/right_ticks", enc.right))
    ]
    path = kit.write("zbag", fmt, streams, ros, compression=mode)
    with BagSource(path) as bag:
        assert bag.storage == "rosbag2"  # the directory itself, opened by rosbags
        (directory,) = [r.storage for r in bag.reader.readers]  # type: ignore[union-attr]
        assert isinstance(directory, DirectoryReader)
        kinds = {"sqlite3": CountingSqlite3Reader, "mcap-dir": McapReader}
        assert [type(s) for s in directory.storages] == [kinds[fmt]]
        for topic in ("/left_ticks", "/right_ticks"):
            file, owner, conns = storage_file(bag, topic)
            backend = storage_of(file)
            assert backend is DIRECTORY and owner is directory
            fast = raw(backend.batches(file, owner, conns))  # no FastPathUnavailable
            assert fast == general(bag, conns) and len(fast) == 200
            assert backend.time_range(file, owner, conns) == (stamps[0], stamps[-1])
    back = samples(read_log(path))
    np.testing.assert_array_equal(back.left, enc.left)
    np.testing.assert_array_equal(back.right, enc.right)


def test_a_damaged_frame_of_a_message_compressed_bag_is_one_clear_error(kit: Kit) -> None:
    """A message whose zstd frame is broken: the log's error names the bag and the topic
    (no traceback from the decompressor)."""
    ros = kit.ros(False)
    stamps = [kit.ns(0.01 * k) for k in range(100)]
    streams: list[Stream] = [
        (topic, INT32, [(t, ros.integer(INT32, k)) for k, t in enumerate(stamps)])
        for topic in ("/left_ticks", "/right_ticks")
    ]
    path = kit.write("zbad", "sqlite3", streams, ros, compression="message")
    (db3,) = path.glob("*.db3")
    with closing(sqlite3.connect(db3)) as con:
        con.execute("UPDATE messages SET data = x'28b52ffd00deadbeef' WHERE id = 50")
        con.commit()
    with pytest.raises(LogFormatError, match=r"zbad: topic /(left|right)_ticks: .*damaged"):
        read_log(path)


def damaged(kit: Kit, fmt: str, how: str) -> Path:
    suffix = {"mcap": ".mcap", "ros1": ".bag"}[fmt]
    good = write_bag(kit.sample_log(n=2000), kit.tmp_path / f"good{suffix}", fmt, "ticks")
    data = good.read_bytes()
    bad = kit.tmp_path / f"bad_{how}{suffix}"
    if how == "truncated":
        bad.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        bad.write_bytes(bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8)))
    elif how == "empty":
        bad.write_bytes(b"")
    elif how == "flipped":  # damage inside the message data
        middle = bytearray(data)
        for k in range(len(data) // 3, len(data) // 3 + 64):
            middle[k] ^= 0xFF
        bad.write_bytes(bytes(middle))
    return bad


@pytest.mark.parametrize("how", ["truncated", "garbage", "empty"])
@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_damaged_files_give_one_line(kit: Kit, fmt: str, how: str) -> None:
    path = damaged(kit, fmt, how)
    with pytest.raises(OdocovError) as excinfo:
        read_log(path)
    assert str(path) in error_line(excinfo)


@pytest.mark.parametrize("fmt", ["mcap", "ros1"])
def test_flipped_bytes_give_one_line_or_a_log(kit: Kit, fmt: str) -> None:
    """Damage inside the message data may hit only padding or a count: then it reads."""
    path = damaged(kit, fmt, "flipped")
    try:
        read_log(path)
    except OdocovError as err:
        assert "\n" not in str(err) and str(path) in str(err)


def test_empty_file_is_named_as_such(kit: Kit) -> None:
    with pytest.raises(LogFormatError, match=r"empty file \(0 bytes\), not a log"):
        read_log(damaged(kit, "ros1", "empty"))


def test_garbage_sqlite_and_foreign_files(kit: Kit) -> None:
    bagdir = kit.tmp_path / "fake"
    bagdir.mkdir()
    (bagdir / "fake.db3").write_bytes(b"SQLite format 3\x00" + b"\x00" * 200)
    with pytest.raises(LogFormatError) as excinfo:
        read_log(bagdir)
    assert "fake" in error_line(excinfo)
    other = kit.tmp_path / "notes.txt"
    other.write_text("hello")
    with pytest.raises(LogFormatError, match="unknown log format"):
        read_log(other)
