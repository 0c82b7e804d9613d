"""A log's wheel data read once: held in memory when short, spooled to disk when long.

Readers decode a log's wheel data block by block (a CSV block of lines, an MCAP chunk,
a sqlite3 window). :func:`gather` takes those blocks: a log of one block is that block,
an :class:`~odocov.log.EncoderSamples` (or :class:`~odocov.log.OdometryTrack`) as
before; while more blocks hold at most :data:`HOLD_SAMPLES` samples they stay in memory
as read, and the log's wheel data are a :class:`~odocov.log.WheelStream` over them;
beyond that they go, as raw numbers (24 bytes a sample), to an unlinked temporary
file, which the stream reads back block by block. So a log is decoded once, memory
stays bounded however long it is, and what the first reading learnt (how many samples,
their first and last time, the first that is not finite) is known before anything else
reads it. Where no temporary file can be written, the stream decodes the log again.
"""

from __future__ import annotations

import math
import os
import tempfile
import weakref
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from odocov.log import (
    EncoderSamples,
    NonFinite,
    OdometryTrack,
    Positions,
    SampleOrigin,
    WheelBlock,
    WheelData,
    WheelStream,
    WheelUnit,
    first_nonfinite,
    join_blocks,
)

__all__ = ["HOLD_SAMPLES", "gather"]

#: Wheel samples a log may have and still be held in memory (about 48 MB of numbers).
HOLD_SAMPLES = 1 << 21

#: Reads a log's wheel data again, block by block, in time order.
Blocks = Callable[[], Iterator[WheelData]]


@dataclass(frozen=True)
class _Record:
    """Where one block's numbers lie in the spool file."""

    offset: int
    samples: int
    columns: tuple[np.dtype[np.generic], ...]  # t, then left/right or pose, then line numbers
    widths: tuple[int, ...]  # values per sample of each column (pose: 3)
    positions: Positions  # the block's positions without their numbers (kind, first)
    numbered: bool  # the last column holds the positions' numbers


class _Spool:
    """An unlinked temporary file of blocks of wheel data, and how to read them back."""

    def __init__(self) -> None:
        # Open as long as the stream that reads it lives (unlinked: gone with it).
        self.file: IO[bytes] = tempfile.TemporaryFile(prefix="odocov-")  # noqa: SIM115
        weakref.finalize(self, self.file.close)  # closed (and gone) with the last reader
        self.records: list[_Record] = []
        self.size = 0

    def write(self, data: WheelData) -> None:
        positions = data.origin.positions if data.origin is not None else Positions()
        arrays: list[npt.NDArray[Any]] = [data.t_s]
        if isinstance(data, OdometryTrack):
            arrays.append(data.pose)
        else:
            arrays += [data.left, data.right]
        if positions.numbers is not None:
            arrays.append(positions.numbers)
        arrays = [np.ascontiguousarray(a) for a in arrays]
        for a in arrays:
            self.file.write(a.tobytes() if a.ndim > 1 else memoryview(a))  # type: ignore[arg-type]
        self.records.append(
            _Record(
                offset=self.size,
                samples=len(data),
                columns=tuple(a.dtype for a in arrays),
                widths=tuple(1 if a.ndim == 1 else int(a.shape[1]) for a in arrays),
                positions=Positions(positions.kind, positions.first),
                numbered=positions.numbers is not None,
            )
        )
        self.size += sum(a.nbytes for a in arrays)

    def read(self, unit: WheelUnit | None, origin: SampleOrigin | None) -> Iterator[WheelBlock]:
        self.file.flush()
        first = 0
        for record in self.records:
            n = record.samples
            arrays = []
            offset = record.offset
            for dtype, width in zip(record.columns, record.widths, strict=True):
                size = n * width * dtype.itemsize
                raw = os.pread(self.file.fileno(), size, offset)
                if len(raw) != size:
                    raise OSError("the temporary file of a long log is shorter than written")
                values = np.frombuffer(raw, dtype=dtype)
                arrays.append(values if width == 1 else values.reshape(n, width))
                offset += size
            positions = record.positions
            if record.numbered:
                positions = Positions(positions.kind, positions.first, arrays.pop())
            yield WheelBlock(first, _block(arrays, unit, _with_positions(origin, positions)))
            first += n


def _with_positions(origin: SampleOrigin | None, positions: Positions) -> SampleOrigin | None:
    if origin is None:
        return None
    return SampleOrigin(
        origin.source, positions, origin.deltas_summed, origin.counts_given,
        origin.counter_bits, origin.max_wheel_speed_mps,
    )  # fmt: skip


def _block(
    arrays: list[npt.NDArray[Any]], unit: WheelUnit | None, origin: SampleOrigin | None
) -> WheelData:
    if unit is None:
        return OdometryTrack(arrays[0], arrays[1], origin=origin)
    return EncoderSamples(arrays[0], arrays[1], arrays[2], unit, origin=origin)


def _unit(data: WheelData) -> WheelUnit | None:
    return data.unit if isinstance(data, EncoderSamples) else None


def gather(
    read: Blocks, origin: SampleOrigin | None, hold: int | None = None
) -> WheelData | WheelStream:
    """Read a log's wheel data once: in memory when short, else a stream of spooled blocks.

    Args:
        read: decodes the wheel data block by block (each block's origin names its
            samples, the first being 0); called again only if no spool file can be
            written.
        origin: where the data come from and how they were read (positions aside).
        hold: samples a log may have and be held (default :data:`HOLD_SAMPLES`).

    Returns:
        The wheel data of a log of one block, or a :class:`WheelStream` (of the blocks
        held in memory, or spooled).

    Raises:
        Whatever ``read`` raises (the log is malformed).
    """
    limit = HOLD_SAMPLES if hold is None else hold
    held: list[WheelData] = []
    seen: WheelData | None = None  # the first block, for a log without samples
    spool: _Spool | None = None
    spool_failed = False
    count = 0
    t_first = t_last = math.nan
    nonfinite: NonFinite | None = None
    unit: WheelUnit | None = None
    for data in read():
        seen = data if seen is None else seen
        if len(data) == 0:
            continue
        if count == 0:
            t_first, unit = data.t_first_s, _unit(data)
        t_last = data.t_last_s
        if nonfinite is None:
            nonfinite = first_nonfinite(data, count)
        count += len(data)
        if spool is None and not spool_failed:
            held.append(data)
            if count > limit:
                try:
                    spool = _Spool()
                    for part in held:
                        spool.write(part)
                except OSError:  # no temporary file: the stream will decode the log again
                    spool, spool_failed = None, True
                held = []
        elif spool is not None:
            spool.write(data)
    if spool is None and not spool_failed:
        if len(held) <= 1:  # a short log: one block, as read
            return held[0] if held else join_blocks([seen or _empty(origin)], origin)
        reader = _held(held)  # the blocks as read: no copy of them joined
    elif spool is not None:
        reader = _spooled(spool, unit, origin)
    else:
        reader = _decoded(read)
    return WheelStream(unit, count, t_first, t_last, reader, origin, nonfinite)


def _spooled(
    spool: _Spool, unit: WheelUnit | None, origin: SampleOrigin | None
) -> Callable[[], Iterator[WheelBlock]]:
    def reader() -> Iterator[WheelBlock]:
        return spool.read(unit, origin)

    return reader


def _held(blocks: list[WheelData]) -> Callable[[], Iterator[WheelBlock]]:
    def reader() -> Iterator[WheelBlock]:
        first = 0
        for data in blocks:
            yield WheelBlock(first, data)
            first += len(data)

    return reader


def _decoded(read: Blocks) -> Callable[[], Iterator[WheelBlock]]:
    def reader() -> Iterator[WheelBlock]:
        first = 0
        for data in read():
            if len(data):
                yield WheelBlock(first, data)
                first += len(data)

    return reader


def _empty(origin: SampleOrigin | None) -> WheelData:
    return EncoderSamples(np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
                          origin=origin)  # fmt: skip
