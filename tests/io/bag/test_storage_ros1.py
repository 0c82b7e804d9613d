"""The ROS 1 back end: no per-message index kept, and bags without an index read by scanning."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Reader as RosbagsReader
from rosbags.rosbag1 import Writer

from odocov.io import read_log
from odocov.io.bag.source import BagSource
from odocov.io.bag.storage_ros1 import Ros1Reader
from odocov.log import Log
from odocov.params import load_params
from odocov.replay import replay
from tests.io.bags import INT32, Kit, held, samples


def chunked_bag(kit: Kit, name: str, compression: str | None = None) -> tuple[Path, Log]:
    """The sample run as ROS 1 tick topics and fixes in many small chunks."""
    log = kit.sample_log(n=1500)
    enc = samples(log)
    ros = kit.ros(True)
    path = kit.tmp_path / f"{name}.bag"
    writer = Writer(path)
    writer.chunk_threshold = 4096  # about 80 messages a chunk
    if compression:
        writer.set_compression(Writer.CompressionFormat[compression.upper()])
    with writer:
        left = writer.add_connection("/wheel/left_ticks", INT32, typestore=ros.store)
        right = writer.add_connection("/wheel/right_ticks", INT32, typestore=ros.store)
        fix = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=ros.store)
        fixes = {kit.ns(float(t)): k for k, t in enumerate(log.fixes.t_s)}
        for i, t in enumerate(enc.t_s):
            t_ns = kit.ns(float(t))
            for conn, value in ((left, enc.left[i]), (right, enc.right[i])):
                raw = ros.store.serialize_ros1(ros.integer(INT32, int(value)), INT32)
                writer.write(conn, t_ns, raw)
            if t_ns in fixes:
                x, y, yaw = log.fixes.pose[fixes[t_ns]]
                message = ros.pose_stamped(t_ns, x, y, yaw)
                writer.write(fix, t_ns, ros.store.serialize_ros1(message, fix.msgtype))
    return path, log


def index_pos(path: Path) -> tuple[int, int]:
    """(offset of the header's index_pos value, its value) of a ROS 1 bag."""
    head = path.read_bytes()[:4096]
    at = head.index(b"index_pos=") + len(b"index_pos=")
    return at, int(struct.unpack_from("<Q", head, at)[0])


def test_no_message_index_is_kept_and_the_messages_are_rosbags(kit: Kit) -> None:
    path, _ = chunked_bag(kit, "run", "lz4")
    with BagSource(path) as bag:
        (reader,) = bag.reader.readers
        assert isinstance(reader, Ros1Reader)
        assert all(not entries for entries in reader.indexes.values())
        assert len(reader.entries) > 10
        conns = list(bag.topics["/wheel/left_ticks"].connections)
        ours = [(int(t), bytes(d)) for _, t, d in bag.reader.messages(connections=conns)]
        fast = [(int(b.t_ns[i]), b.message(i)) for b in bag.batches("/wheel/left_ticks")
                for i in range(len(b))]  # fmt: skip
        assert bag.topics["/wheel/left_ticks"].count == 1500
        assert bag.time_range("/wheel/left_ticks") == (ours[0][0], ours[-1][0])
    with RosbagsReader(path) as theirs:
        wanted = [c for c in theirs.connections if c.topic == "/wheel/left_ticks"]
        expected = [(int(t), bytes(d)) for _, t, d in theirs.messages(connections=wanted)]
    assert ours == expected
    assert fast == expected


@pytest.mark.parametrize("compression", [None, "bz2", "lz4"])
@pytest.mark.parametrize("how", ["index_pos 0", "index cut off"])
def test_a_bag_without_its_index_is_read_by_scanning(
    kit: Kit, how: str, compression: str | None
) -> None:
    path, log = chunked_bag(kit, "run", compression)
    at, pos = index_pos(path)
    data = bytearray(path.read_bytes())
    if how == "index_pos 0":  # what an interrupted `rosbag record` leaves in the header
        data[at : at + 8] = bytes(8)
    else:  # the connection and chunk-info records at the end never written
        del data[pos:]
    cut = kit.tmp_path / "cut.bag"
    cut.write_bytes(bytes(data))
    whole, scanned = read_log(path), read_log(cut)
    why = "it has no index" if how == "index_pos 0" else "its index is missing"
    assert f"the ROS 1 bag was read by scanning its records: {why}" in " ".join(scanned.notes)
    np.testing.assert_array_equal(held(scanned).t_s, held(whole).t_s)
    np.testing.assert_array_equal(samples(scanned).left, samples(log).left)
    np.testing.assert_array_equal(scanned.fixes.pose, whole.fixes.pose)
    params = load_params(kit.params())
    np.testing.assert_array_equal(replay(scanned, params).end.cov, replay(whole, params).end.cov)


def test_a_last_chunk_cut_short_is_left_out(kit: Kit) -> None:
    path, _ = chunked_bag(kit, "run")
    with BagSource(path) as bag:
        (reader,) = bag.reader.readers
        assert isinstance(reader, Ros1Reader)
        last = max(reader.entries, key=lambda e: e.pos)
    cut = kit.tmp_path / "cut.bag"
    cut.write_bytes(path.read_bytes()[: last.datapos + last.datasize // 2])  # inside it
    with BagSource(cut) as bag:
        note = " ".join(bag.notes)
        count = bag.topics["/wheel/left_ticks"].count
    assert "is cut short, left out" in note
    log = read_log(cut)
    assert 1400 < count < 1500
    n = len(log.wheels)  # the right topic may have lost one message more than the left
    assert n in (count - 1, count)
    np.testing.assert_array_equal(held(log).t_s, held(read_log(path)).t_s[:n])
