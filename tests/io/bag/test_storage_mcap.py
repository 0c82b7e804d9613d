"""The MCAP back end on files the mcap library writes in its rarer forms."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

from odocov.io.bag.source import BagSource
from odocov.io.bag.storage import FastPathUnavailable
from odocov.io.bag.storage_mcap import McapStorage
from tests.io.bags import raw, storage_file


def write_mcap(
    path: Path, values: Sequence[int], stamps: Sequence[int] | None = None, **writer_options: Any
) -> Path:
    """std_msgs/Int32 messages on /ticks, 1 ns apart (or 1000 + ``stamps`` ns), written by
    the mcap library."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    int32 = store.types["std_msgs/msg/Int32"]
    with path.open("wb") as handle:
        writer: Any = Writer(handle, **writer_options)  # the mcap library is partly untyped
        writer.start(profile="ros2", library="odocov tests")
        schema = writer.register_schema(
            name="std_msgs/msg/Int32", encoding="ros2msg", data=b"int32 data"
        )
        channel = writer.register_channel(topic="/ticks", message_encoding="cdr", schema_id=schema)
        for i, value in enumerate(values):
            data = bytes(store.serialize_cdr(int32(data=value), "std_msgs/msg/Int32"))
            t = 1000 + (i if stamps is None else stamps[i])
            writer.add_message(channel, log_time=t, data=data, publish_time=t)
        writer.finish()
    return path


def test_a_file_the_back_end_cannot_serve_goes_the_general_way(tmp_path: Path) -> None:
    path = write_mcap(tmp_path / "plain.mcap", [5, -3, 7], use_chunking=False)
    with BagSource(path) as bag:
        file, owner, conns = storage_file(bag, "/ticks")
        with pytest.raises(FastPathUnavailable, match="no chunk index"):
            McapStorage().batches(file, owner, conns)
        decode = bag.deserializer("std_msgs/msg/Int32")
        values = [decode(data).data for _, data in raw(bag.batches("/ticks"))]  # type: ignore[attr-defined]
        assert values == [5, -3, 7]
        assert bag.time_range("/ticks") is None  # not cheap to learn without indexes


def test_chunks_without_message_indexes_are_walked(tmp_path: Path) -> None:
    """Checked against the mcap library's reader (rosbags 0.11.9's own message path finds no
    messages in such a file, so it cannot be the reference here)."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, IndexType

    values = list(range(-500, 1500, 3))
    path = write_mcap(
        tmp_path / "noindex.mcap", values, index_types=IndexType.CHUNK,
        compression=CompressionType.LZ4, chunk_size=1024,
    )  # fmt: skip
    with BagSource(path) as bag:
        file, owner, conns = storage_file(bag, "/ticks")
        batches = list(McapStorage().batches(file, owner, conns))  # the fast path serves it
        assert len(batches) > 1  # several small chunks
        decode = bag.deserializer("std_msgs/msg/Int32")
        assert [decode(data).data for _, data in raw(batches)] == values  # type: ignore[attr-defined]
    with path.open("rb") as handle:
        expected = [(m.log_time, m.data) for _, _, m in make_reader(handle).iter_messages()]
    assert raw(batches) == expected


def write_two_channels(path: Path, ticks: Sequence[int], other: Sequence[int]) -> Path:
    """Int32 messages on /ticks and /other at the given stamps [ns], in the order given
    (ticks first, then other, alternating), in small chunks."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    data = bytes(
        store.serialize_cdr(store.types["std_msgs/msg/Int32"](data=1), "std_msgs/msg/Int32")
    )
    with path.open("wb") as handle:
        writer: Any = Writer(handle, chunk_size=1024)
        writer.start(profile="ros2", library="odocov tests")
        schema = writer.register_schema(
            name="std_msgs/msg/Int32", encoding="ros2msg", data=b"int32 data"
        )
        ids = [writer.register_channel(topic=t, message_encoding="cdr", schema_id=schema)
               for t in ("/ticks", "/other")]  # fmt: skip
        for a, b in zip(ticks, other, strict=True):
            writer.add_message(ids[0], log_time=a, data=data, publish_time=a)
            writer.add_message(ids[1], log_time=b, data=data, publish_time=b)
        writer.finish()
    return path


def test_a_time_range_reads_only_the_chunks_that_can_hold_its_ends(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Stamps out of order across many small chunks, whose time ranges overlap and are
    set by another channel's earlier and later messages: the first and last stamp the
    mcap library's reader finds, from a few chunks' indexes; with chunk indexes whose
    time ranges are wrong, from all of them."""
    import copy
    import dataclasses

    import numpy as np
    from mcap.reader import make_reader

    import odocov.io.bag.storage_mcap as storage_mcap

    rng = np.random.default_rng(3)
    k = np.arange(3000)
    ticks = (10_000 + k * 10 + rng.integers(-3000, 3000, k.size)).tolist()
    other = (10_000 + k * 10 + rng.integers(-9000, 9000, k.size)).tolist()
    path = write_two_channels(tmp_path / "shuffled.mcap", ticks, other)
    with path.open("rb") as handle:
        times = [
            m.log_time for _, c, m in make_reader(handle).iter_messages() if c.topic == "/ticks"
        ]
    expected = (min(times), max(times))
    assert expected == (min(ticks), max(ticks))
    read: list[int] = []
    index_of = storage_mcap._read_message_index

    def counted(handle: Any, offset: int, channel: int) -> Any:
        read.append(offset)
        return index_of(handle, offset, channel)

    monkeypatch.setattr(storage_mcap, "_read_message_index", counted)
    with BagSource(path) as bag:
        file, owner, conns = storage_file(bag, "/ticks")
        chunks = len(storage_mcap._summary(file).chunk_indexes)
        assert chunks > 50
        assert McapStorage().time_range(file, owner, conns) == expected
        assert 2 < len(read) < chunks // 2
        # A writer whose chunk indexes claim a time range narrower than their messages'.
        wrong = copy.copy(storage_mcap._summary(file))
        wrong.chunk_indexes = [
            dataclasses.replace(c, message_end_time=c.message_start_time)
            for c in wrong.chunk_indexes
        ]
        monkeypatch.setattr(storage_mcap, "_summary", lambda _: wrong)
        read.clear()
        assert McapStorage().time_range(file, owner, conns) == expected
        assert len(read) >= chunks
