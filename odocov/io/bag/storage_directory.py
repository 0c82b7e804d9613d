"""A compressed rosbag2 bag directory: its storage files read by the back ends of their kind.

A bag whose ``metadata.yaml`` names zstd compression is opened through rosbags'
:class:`~rosbags.rosbag2.reader.DirectoryReader`: with ``file`` compression it
decompresses each storage file to a temporary one when it opens, with ``message``
compression it decompresses each message as its ``messages()`` yields it -- a Python
call, a tuple and a decompression a message, 2.2 s for 100 000 JointState messages
whose uncompressed bag reads in 0.15 s. This back end reads the storage files the
directory reader opened (the temporary files, or the originals) with the back end of
their kind (:data:`odocov.io.bag.source.STORAGES`), and with ``message`` compression
decompresses each batch's messages in one loop over the batch: the same bytes as
rosbags gives, without a Python object per message beyond the batch's.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection
from rosbags.rosbag2.reader import DirectoryReader

from odocov.io.bag.fastdecode import RawBatch
from odocov.io.bag.storage import FastPathUnavailable, Storage

#: The back end of a storage file by its path (None: none serves it).
BackendOf = Callable[[Path], "Storage | None"]


class DirectoryStorage:
    """Raw messages of a compressed rosbag2 directory (a :class:`DirectoryReader`'s).

    Args:
        backend_of: the back end of one storage file.
    """

    name = "rosbag2"
    first_batch_is_cheap = False  # as for its sqlite3 files; rosbags finds the first

    def __init__(self, backend_of: BackendOf) -> None:
        self.backend_of = backend_of

    def _parts(self, owner: object) -> tuple[list[tuple[Path, Any, Storage]], bool]:
        """(storage file, its rosbags reader, its back end) of each of the directory's
        files in order, and whether each message is compressed."""
        if not isinstance(owner, DirectoryReader):
            raise FastPathUnavailable("not a rosbag2 bag directory")
        mode = (owner.metadata.compression_mode or "").lower()
        form = (owner.metadata.compression_format or "").lower()
        if mode not in ("", "none", "file", "message") or (mode == "message" and form != "zstd"):
            raise FastPathUnavailable(f"compression {mode!r} {form!r}")
        parts = []
        for storage in owner.storages:  # opened: the temporary files of file compression
            path = Path(str(getattr(storage, "path", "")))
            backend = self.backend_of(path)
            if backend is None:
                raise FastPathUnavailable(f"no back end for {path.name}")
            parts.append((path, storage, backend))
        return parts, mode == "message"

    def batches(self, file: Path, owner: object, conns: Sequence[Connection]) -> Iterator[RawBatch]:
        """Every message of ``conns`` in the directory, file by file in the bag's order."""
        parts, per_message = self._parts(owner)
        # Each file's back end is asked before the first batch, so that one that does not
        # apply sends the whole topic to the general path.
        sources = [backend.batches(path, storage, conns) for path, storage, backend in parts]
        return _decompressed(sources) if per_message else _chained(sources)

    def time_range(
        self, file: Path, owner: object, conns: Sequence[Connection]
    ) -> tuple[int, int] | None:
        """First and last log time [ns] of the topic over the directory's files."""
        parts, _ = self._parts(owner)
        spans = [backend.time_range(path, storage, conns) for path, storage, backend in parts]
        found = [s for s in spans if s is not None]
        if not found:
            return None
        return min(s[0] for s in found), max(s[1] for s in found)


def _chained(sources: list[Iterator[RawBatch]]) -> Iterator[RawBatch]:
    for source in sources:
        yield from source


def _decompressed(sources: list[Iterator[RawBatch]]) -> Iterator[RawBatch]:
    """The batches with each message's zstd frame decompressed (rosbag2's ``message``
    compression: one frame per message)."""
    import zstandard  # (a dependency; imported only for such a bag)

    unpack = zstandard.ZstdDecompressor()

    def one(frame: memoryview) -> bytes:
        try:
            return unpack.decompress(frame)
        except zstandard.ZstdError:  # a frame that does not say its size
            return unpack.decompressobj().decompress(frame)

    for batch in _chained(sources):
        view = batch.buf.data  # a memoryview of the batch's bytes
        starts, lengths = batch.starts.tolist(), batch.lengths.tolist()
        datas = [one(view[s : s + n]) for s, n in zip(starts, lengths, strict=True)]
        yield RawBatch.from_messages(batch.t_ns, datas)
