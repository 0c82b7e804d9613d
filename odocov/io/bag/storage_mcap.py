"""The MCAP back end: messages located through the chunk and message indexes.

Chunks are found through the summary's chunk indexes (read with the ``mcap``
library), messages through the per-channel message indexes, so a chunk's messages
come out as offsets into the decompressed chunk, with no per-message Python work.
A chunk without message indexes has its records walked once. The ``mcap``
library's own message iterator is far slower for this (the README's reader
benchmark: 18.5 s against 0.17 s for the raw bytes of 10^6 messages).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from rosbags.interfaces import Connection

from odocov.errors import LogFormatError
from odocov.io.bag.fastdecode import RawBatch
from odocov.io.bag.storage import FastPathUnavailable, normalize_msgtype, wanted_channels


class McapStorage:
    """Raw messages of an ``.mcap`` storage file (see :class:`~odocov.io.bag.storage.Storage`)."""

    name = "mcap"
    first_batch_is_cheap = True  # one chunk with numpy beats rosbags' chunk walk

    def batches(self, file: Path, owner: object, conns: Sequence[Connection]) -> Iterator[RawBatch]:
        """Every message of ``conns`` in ``file``, one batch per chunk, chunks in file order."""
        summary = _summary(file)
        channels = _channel_ids(summary, conns)
        if not channels:
            raise FastPathUnavailable("channels not found")
        for compression in {index.compression for index in summary.chunk_indexes}:
            if compression not in ("", "lz4", "zstd"):
                raise FastPathUnavailable(f"chunk compression {compression!r}")
            try:
                __import__({"": "zlib", "lz4": "lz4.frame", "zstd": "zstandard"}[compression])
            except ImportError as err:
                raise FastPathUnavailable(f"no decompressor for {compression}") from err
        return _iter_batches(file, summary, channels)

    def time_range(
        self, file: Path, owner: object, conns: Sequence[Connection]
    ) -> tuple[int, int] | None:
        """First and last log time [ns] of the topic, from the message indexes alone.

        Only the indexes of the chunks that can hold the first or the last message are
        read: chunks in order of their first message time until one starts after the
        earliest stamp found, and in reverse order of their last message time until one
        ends before the latest (a chunk's messages lie within its time range; where a
        chunk read says otherwise, every index is read). The 10 M-message benchmark file
        reads 2 of its 1300 chunks' indexes instead of all of them (160 MB).
        """
        summary = _summary(file)
        topics = {c.topic for c in conns}
        ids = {c.id for c in summary.channels.values() if c.topic in topics}
        chunks = [
            (index, sorted(ids & set(index.message_index_offsets)))
            for index in summary.chunk_indexes
            if ids & set(index.message_index_offsets)
        ]
        with file.open("rb") as handle:
            return _time_range(handle, chunks)


def _time_range(handle: Any, chunks: list[tuple[Any, list[int]]]) -> tuple[int, int] | None:
    """(first, last) stamp of the channels in ``chunks`` (chunk index, channel ids)."""
    honest = True
    read: dict[int, npt.NDArray[np.uint64]] = {}  # by chunk offset: each index read once

    def stamps(index: Any, here: list[int]) -> npt.NDArray[np.uint64]:
        nonlocal honest
        at = int(index.chunk_start_offset)
        if at in read:
            return read[at]
        found = np.concatenate(
            [_read_message_index(handle, index.message_index_offsets[c], c)[:, 0] for c in here]
        )
        read[at] = found
        if found.size and not (
            int(index.message_start_time) <= int(found.min())
            and int(found.max()) <= int(index.message_end_time)
        ):
            honest = False  # the chunk index's time range is wrong: trust none of them
        return found

    low: int | None = None
    high: int | None = None
    for index, here in sorted(chunks, key=lambda c: int(c[0].message_start_time)):
        if low is not None and low <= int(index.message_start_time):
            break
        found = stamps(index, here)
        if found.size:
            low = int(found.min()) if low is None else min(low, int(found.min()))
    for index, here in sorted(chunks, key=lambda c: -int(c[0].message_end_time)):
        if high is not None and high >= int(index.message_end_time):
            break
        found = stamps(index, here)
        if found.size:
            high = int(found.max()) if high is None else max(high, int(found.max()))
    if not honest:
        every = [stamps(index, here) for index, here in chunks]
        every = [f for f in every if f.size]
        low = min(int(f.min()) for f in every) if every else None
        high = max(int(f.max()) for f in every) if every else None
    if low is None or high is None:
        return None
    return low, high


def _decompress(data: memoryview, compression: str, size: int) -> bytes | memoryview:
    if compression == "":
        return data
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    if compression == "zstd":
        import zstandard

        return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
    raise FastPathUnavailable(f"chunk compression {compression!r}")


def _summary(file: Path) -> Any:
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


def _channel_ids(summary: Any, conns: Sequence[Connection]) -> set[int]:
    wanted = wanted_channels(conns)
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


def _read_chunk(handle: Any, index: Any) -> memoryview:
    """The records of a chunk, decompressed (an uncompressed chunk's are not copied)."""
    handle.seek(index.chunk_start_offset)
    record = handle.read(index.chunk_length)
    if len(record) != index.chunk_length or record[0] != 0x06:
        raise LogFormatError(f"MCAP chunk at offset {index.chunk_start_offset} is truncated")
    _, _, usize, crc = struct.unpack_from("<QQQI", record, 9)
    (clen,) = struct.unpack_from("<I", record, 37)
    compression = record[41 : 41 + clen].decode()
    (rlen,) = struct.unpack_from("<Q", record, 41 + clen)
    start = 49 + clen
    records = memoryview(record)[start : start + rlen]
    data = memoryview(_decompress(records, compression, usize))
    if len(data) != usize:
        raise LogFormatError(f"MCAP chunk at offset {index.chunk_start_offset}: size mismatch")
    if crc and zlib.crc32(data) != crc:
        raise LogFormatError(f"MCAP chunk at offset {index.chunk_start_offset}: checksum mismatch")
    return data


def _walk_chunk(data: memoryview, channels: set[int]) -> tuple[list[int], list[int]]:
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


def _iter_batches(file: Path, summary: Any, channels: set[int]) -> Iterator[RawBatch]:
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
