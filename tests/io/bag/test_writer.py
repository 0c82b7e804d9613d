"""Bags of every format written with odocov.io.bag.writer (rosbags writers) and read back."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from odocov.errors import OdocovError
from odocov.io import read_log
from odocov.io.bag.decode import read_bag
from odocov.io.bag.source import BagSource
from odocov.io.bag.writer import (
    JOINT_TOPIC,
    LEFT_TICKS_TOPIC,
    REFERENCE_TOPIC,
    RIGHT_TICKS_TOPIC,
    write_bag,
)
from odocov.io.csvdir import write_csv_log
from odocov.log import EncoderSamples, Fixes, Log, OdometryTrack, WheelUnit
from odocov.params import load_params
from odocov.propagation import Method
from odocov.replay import replay
from tests.io.bags import Kit, counts, held, samples

BAG_FORMATS = ("mcap", "ros2-sqlite3", "ros1")
SHAPES = ("jointstate", "ticks")


def out_path(tmp_path: Path, fmt: str, name: str = "run") -> Path:
    return tmp_path / {"mcap": f"{name}.mcap", "ros1": f"{name}.bag"}.get(fmt, name)


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_round_trip(kit: Kit, fmt: str, shape: str) -> None:
    log = kit.sample_log()
    enc = samples(log)
    path = write_bag(log, out_path(kit.tmp_path, fmt), fmt, shape, kit.n0)
    report = read_bag(path)
    back = report.log
    t_ns = np.round(enc.t_s * 1e9).astype(np.int64)
    np.testing.assert_array_equal(held(back).t_s, t_ns / 1e9)
    if shape == "ticks":
        np.testing.assert_array_equal(samples(back).left, enc.left)
        np.testing.assert_array_equal(samples(back).right, enc.right)
    else:  # counts -> rad -> counts
        assert samples(back).unit is WheelUnit.RADIANS
        np.testing.assert_allclose(counts(back).left, enc.left, rtol=0, atol=1e-9)
        np.testing.assert_allclose(counts(back).right, enc.right, rtol=0, atol=1e-9)
    np.testing.assert_allclose(back.fixes.pose, log.fixes.pose, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.fixes.has_cov, log.fixes.has_cov)
    np.testing.assert_allclose(back.fixes.cov, log.fixes.cov, rtol=1e-15, atol=0)
    assert "no covariance given in 1 of 3 fixes (1 with an all-zero covariance)" in back.notes[0]
    # Every message went through the numpy decoder, none through full deserialisation.
    assert all(s.slow == 0 and s.fast > 0 for s in report.stats.values())


@pytest.mark.parametrize("fmt", BAG_FORMATS)
def test_fixes_without_heading_or_covariance_read_back_the_same(kit: Kit, fmt: str) -> None:
    log = kit.sample_log()
    fixes = log.fixes
    known = np.array([[True, True, True], [True, True, False], [True, True, False]])
    cov = fixes.cov.copy()
    cov[2] = [[4e-6, 1e-6, 0.0], [1e-6, 5e-6, 0.0], [0.0, 0.0, 0.0]]
    partial = Fixes(fixes.t_s, fixes.pose, cov, fixes.has_cov, known)
    path = write_bag(
        Log("p", log.wheels, partial), out_path(kit.tmp_path, fmt), fmt, "ticks", kit.n0
    )
    back = read_log(path).fixes
    np.testing.assert_array_equal(back.known, known)
    np.testing.assert_array_equal(back.has_cov, [True, False, True])  # heading aside
    np.testing.assert_allclose(back.pose[:, :2], fixes.pose[:, :2], rtol=0, atol=1e-12)
    assert np.isnan(back.pose[1:, 2]).all()
    np.testing.assert_allclose(back.cov, partial.cov, rtol=1e-15, atol=0)


def test_topic_names_of_written_bags(kit: Kit) -> None:
    log = kit.sample_log(n=20)
    joint = write_bag(log, kit.tmp_path / "j.mcap", "mcap", "jointstate", kit.n0)
    ticks = write_bag(log, kit.tmp_path / "t.bag", "ros1", "ticks")
    with BagSource(joint) as bag:
        assert set(bag.topics) == {JOINT_TOPIC, REFERENCE_TOPIC}
        message = bag.first_message(JOINT_TOPIC)
        assert list(message.name) == ["left_wheel_joint", "right_wheel_joint"]  # type: ignore[attr-defined]
    with BagSource(ticks) as bag:
        assert set(bag.topics) == {LEFT_TICKS_TOPIC, RIGHT_TICKS_TOPIC, REFERENCE_TOPIC}
        assert bag.topics[LEFT_TICKS_TOPIC].msgtype == "std_msgs/msg/Int32"


def test_same_run_same_result_in_every_format(kit: Kit) -> None:
    """One run as CSV and as every bag format and shape: the same replayed endpoint."""
    log = kit.sample_log()
    enc = samples(log)
    params = load_params(kit.params())
    # Times on the nanosecond grid, so that CSV and bags hold the very same times.
    t = np.round(enc.t_s * 1e9) / 1e9
    log = Log(log.source, EncoderSamples(t, enc.left, enc.right), log.fixes)
    csv_dir = kit.tmp_path / "csv"
    write_csv_log(csv_dir, t, enc.left, enc.right, log.fixes)
    paths = [csv_dir]
    for fmt in BAG_FORMATS:
        for shape in SHAPES:
            paths.append(
                write_bag(log, out_path(kit.tmp_path, fmt, f"{shape}"), fmt, shape, kit.n0)
            )
    results = [replay(read_log(path), params, Method.EXACT) for path in paths]
    first = results[0]
    for path, result in zip(paths[1:], results[1:], strict=True):
        assert result.steps == first.steps, path
        np.testing.assert_allclose(result.end.pose, first.end.pose, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(result.end.cov, first.end.cov, rtol=1e-7, atol=1e-18)


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_ros1_compressed(kit: Kit, compression: str) -> None:
    log = kit.sample_log(n=3000)
    plain = read_log(write_bag(log, kit.tmp_path / "plain.bag", "ros1", "jointstate", kit.n0))
    packed = write_bag(
        log, kit.tmp_path / "c.bag", "ros1", "jointstate", kit.n0, compression=compression
    )
    back = read_log(packed)
    np.testing.assert_array_equal(samples(back).left, samples(plain).left)
    np.testing.assert_array_equal(held(back).t_s, held(plain).t_s)


def test_mcap_zstd_chunks(kit: Kit) -> None:
    log = kit.sample_log(n=3000)
    path = write_bag(log, kit.tmp_path / "z.mcap", "mcap", "ticks", compression="zstd")
    report = read_bag(path)
    np.testing.assert_array_equal(samples(report.log).right, samples(log).right)
    assert report.stats[f"{LEFT_TICKS_TOPIC} + {RIGHT_TICKS_TOPIC}"].slow == 0


def test_wheel_angles_are_written_as_they_are(kit: Kit) -> None:
    """A log of joint angles is written as JointState without n0, and reads back the same."""
    enc = samples(kit.sample_log(n=100))
    angles = EncoderSamples(enc.t_s, enc.left * 1e-3, enc.right * -2e-3, WheelUnit.RADIANS)
    back = read_log(write_bag(Log("a", angles), kit.tmp_path / "a.bag", "ros1", "jointstate"))
    assert samples(back).unit is WheelUnit.RADIANS
    np.testing.assert_array_equal(samples(back).left, angles.left)
    np.testing.assert_array_equal(samples(back).right, angles.right)


def test_write_bag_refuses_bad_arguments(kit: Kit) -> None:
    log = kit.sample_log(n=10)
    enc = samples(log)
    target = write_bag(log, kit.tmp_path / "x.mcap", "mcap", "ticks")
    with pytest.raises(OdocovError, match="exists already"):
        write_bag(log, target, "mcap", "ticks")
    with pytest.raises(OdocovError, match="counts_per_revolution"):
        write_bag(log, kit.tmp_path / "y.mcap", "mcap", "jointstate")
    with pytest.raises(OdocovError, match="unknown bag format"):
        write_bag(log, kit.tmp_path / "y.bag", "ros3", "ticks")
    with pytest.raises(OdocovError, match="compression"):
        write_bag(log, kit.tmp_path / "y.bag", "ros1", "ticks", compression="zstd")
    half = Log("h", EncoderSamples(enc.t_s, enc.left + 0.5, enc.right))
    with pytest.raises(OdocovError, match="whole numbers"):
        write_bag(half, kit.tmp_path / "h.bag", "ros1", "ticks")
    angles = Log("a", EncoderSamples(enc.t_s, enc.left, enc.right, WheelUnit.RADIANS))
    with pytest.raises(OdocovError, match="radians; tick topics carry counts"):
        write_bag(angles, kit.tmp_path / "a.bag", "ros1", "ticks")
    odometry = Log("o", OdometryTrack(enc.t_s, np.zeros((len(enc), 3))))
    with pytest.raises(OdocovError, match="odometry track is not written"):
        write_bag(odometry, kit.tmp_path / "o.bag", "ros1", "jointstate", kit.n0)
    assert not any((kit.tmp_path / n).exists() for n in ("y.mcap", "y.bag", "h.bag", "a.bag"))


def test_ticks_wrap_like_a_32_bit_register(kit: Kit) -> None:
    n = 100
    k = np.arange(n, dtype=np.float64)
    t = k * 0.01
    left = 2**31 - 50 + k * 7.0  # crosses the int32 limit
    right = -(2**31) + 40 - k * 3.0  # crosses it backwards
    path = write_bag(
        Log("w", EncoderSamples(t, left, right)), kit.tmp_path / "w.bag", "ros1", "ticks"
    )
    back = samples(read_log(path))
    np.testing.assert_array_equal(np.diff(back.left), np.diff(left))
    np.testing.assert_array_equal(np.diff(back.right), np.diff(right))
    assert math.isclose(float(np.diff(back.left).sum()), 7.0 * (n - 1))
