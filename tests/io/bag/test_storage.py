"""The raw storage back ends against rosbags' own message path, and the registry that picks them."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest
from rosbags.interfaces import Connection

from odocov.io.bag.fastdecode import RawBatch
from odocov.io.bag.source import DIRECTORY, STORAGES, BagSource, storage_of
from odocov.io.bag.storage import FastPathUnavailable, Storage, normalize_msgtype
from odocov.io.bag.writer import write_bag
from tests.io.bags import Kit, general, raw, storage_file

CASES = [
    ("mcap", "r.mcap", None),
    ("mcap", "z.mcap", "zstd"),
    ("ros2-sqlite3", "r", None),
    ("ros1", "r.bag", None),
    ("ros1", "b.bag", "bz2"),
    ("ros1", "l.bag", "lz4"),
]


@pytest.mark.parametrize(("fmt", "name", "compression"), CASES)
def test_back_end_gives_the_messages_rosbags_gives(
    kit: Kit, fmt: str, name: str, compression: str | None
) -> None:
    log = kit.sample_log(n=3000)
    path = write_bag(log, kit.tmp_path / name, fmt, "jointstate", kit.n0, compression=compression)
    with BagSource(path) as bag:
        for topic, info in bag.topics.items():
            file, owner, conns = storage_file(bag, topic)
            backend = storage_of(file)
            assert backend is not None and backend.name == bag.storage
            fast = raw(backend.batches(file, owner, conns))  # no FastPathUnavailable here
            expected = general(bag, conns)
            assert len(fast) == info.count
            assert sorted(fast) == sorted(expected), topic  # storage order may differ in time
            times = [t for t, _ in expected]
            assert backend.time_range(file, owner, conns) == (min(times), max(times))
            assert bag.time_range(topic) == (min(times), max(times))


def test_registry_picks_by_suffix() -> None:
    assert {suffix: s.name for suffix, s in STORAGES.items()} == {
        ".mcap": "mcap",
        ".db3": "sqlite3",
        ".bag": "ros1",
    }


def test_no_file_back_end_for_a_directory_or_another_suffix(tmp_path: Path) -> None:
    """A directory (named like a storage file or not) gets the directory back end, which
    serves only a rosbag2 directory reader's bag; another suffix gets none."""
    (tmp_path / "run.mcap").mkdir()
    (tmp_path / "run.db3-wal").write_bytes(b"")
    assert storage_of(tmp_path / "run.mcap") is DIRECTORY
    assert storage_of(tmp_path / "run.db3-wal") is None
    with pytest.raises(FastPathUnavailable, match="not a rosbag2 bag directory"):
        DIRECTORY.batches(tmp_path / "run.mcap", object(), [])


@pytest.mark.parametrize("sized", [True, False])
def test_message_frames_are_decompressed_with_or_without_their_size(sized: bool) -> None:
    """rosbag2's message compression: one zstd frame a message; a frame that does not
    say its size (another writer's) is decompressed as a stream."""
    import zstandard

    from odocov.io.bag.storage_directory import _decompressed

    rng = np.random.default_rng(5)
    messages = [bytes(rng.integers(0, 3, int(n), dtype=np.uint8)) for n in rng.integers(0, 90, 50)]
    pack = zstandard.ZstdCompressor(write_content_size=sized)
    frames = [pack.compress(m) for m in messages]
    known = zstandard.get_frame_parameters(frames[1]).content_size != zstandard.CONTENTSIZE_UNKNOWN
    assert known == sized
    t_ns = np.arange(50, dtype=np.int64) * 7
    batches = [RawBatch.from_messages(t_ns[:20], frames[:20]),
               RawBatch.from_messages(t_ns[20:], frames[20:])]  # fmt: skip
    out = list(_decompressed([iter(batches[:1]), iter(batches[1:])]))
    assert raw(out) == list(zip(t_ns.tolist(), messages, strict=True))


class Refusing:
    """A back end that never applies (stands for one that finds an odd file)."""

    name = "mcap"
    first_batch_is_cheap = False

    def __init__(self) -> None:
        self.calls = 0

    def batches(self, file: Path, owner: object, conns: Sequence[Connection]) -> Iterator[RawBatch]:
        self.calls += 1
        raise FastPathUnavailable("refused")

    def time_range(
        self, file: Path, owner: object, conns: Sequence[Connection]
    ) -> tuple[int, int] | None:
        return None


def test_a_registered_back_end_is_used_and_may_refuse(
    kit: Kit, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write_bag(kit.sample_log(n=500), kit.tmp_path / "r.mcap", "mcap", "ticks")
    with BagSource(path) as bag:
        before = raw(bag.batches("/wheel/left_ticks"))
    refusing = Refusing()
    registered: Storage = refusing
    monkeypatch.setitem(STORAGES, ".mcap", registered)
    with BagSource(path) as bag:
        after = raw(bag.batches("/wheel/left_ticks"))
        assert bag.time_range("/wheel/left_ticks") is None
    assert refusing.calls == 1
    assert after == before
    assert np.all(np.diff([t for t, _ in after]) > 0)


def test_message_types_are_matched_in_both_spellings() -> None:
    assert normalize_msgtype("test_msgs/BasicTypes") == "test_msgs/msg/BasicTypes"
    assert normalize_msgtype("std_msgs/msg/String") == "std_msgs/msg/String"
    assert normalize_msgtype("test_msgs/srv/BasicTypes_Event") == "test_msgs/srv/BasicTypes_Event"
