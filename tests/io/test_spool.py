"""odocov.io.spool: long logs read block by block replay exactly as logs held whole.

The block sizes and the number of samples a log may hold are made small, so that a
log of a few thousand samples is decoded in many blocks and spooled to disk.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pytest

from odocov.errors import LogFormatError
from odocov.io import csvdir, read_log, spool
from odocov.io.bag import columns
from odocov.io.bag.writer import write_bag
from odocov.io.csvdir import write_csv_log
from odocov.log import EncoderSamples, Log, PositionKind, Positions, SampleOrigin, WheelStream
from odocov.propagation import Method
from odocov.replay import Replay, replay
from odocov.wheels import encoder_counts
from tests.io.bags import held, sample_log
from tests.io.csvlogs import make_log
from tests.vehicles import SEED_VEHICLE

BAG_FORMATS = ("mcap", "ros2-sqlite3", "ros1")
SAMPLES = 3001


def small_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks of 97 messages or about 2 kB of lines; logs beyond 500 samples spooled."""
    monkeypatch.setattr(columns, "BLOCK_MESSAGES", 97)
    monkeypatch.setattr(csvdir, "BLOCK_BYTES", 2000)
    monkeypatch.setattr(spool, "HOLD_SAMPLES", 500)


def write(log: Log, tmp_path: Path, fmt: str, shape: str = "jointstate") -> Path:
    if fmt == "csv":
        wheels = held(log)
        assert isinstance(wheels, EncoderSamples)
        root = tmp_path / "run"
        write_csv_log(root, wheels.t_s, wheels.left, wheels.right, log.fixes)
        return root
    name = {"mcap": "run.mcap", "ros1": "run.bag"}.get(fmt, "run")
    return write_bag(log, tmp_path / name, fmt, shape, SEED_VEHICLE.counts_per_revolution)


def replayed(log: Log, method: Method) -> Replay:
    return replay(log, SEED_VEHICLE, method, at_times=log.fixes.t_s, track_every=7)


def assert_same_replay(a: Replay, b: Replay) -> None:
    assert a.steps == b.steps
    for x, y in ((a.end, b.end), (a.at, b.at)):
        np.testing.assert_array_equal(x.pose, y.pose)
        np.testing.assert_array_equal(x.cov, y.cov)
    assert a.track is not None and b.track is not None
    np.testing.assert_array_equal(a.track.pose, b.track.pose)
    np.testing.assert_array_equal(a.track.cov, b.track.cov)
    np.testing.assert_array_equal(a.track_t_s, b.track_t_s)
    np.testing.assert_array_equal(a.check.sigma_cov, b.check.sigma_cov)


@pytest.mark.parametrize("method", list(Method))
@pytest.mark.parametrize("fmt", ["csv", *BAG_FORMATS])
def test_a_long_log_read_in_blocks_replays_bit_for_bit_as_held_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str, method: Method
) -> None:
    path = write(sample_log(SAMPLES), tmp_path, fmt)
    whole = read_log(path)
    assert not isinstance(whole.wheels, WheelStream)
    small_blocks(monkeypatch)
    streamed = read_log(path)
    assert isinstance(streamed.wheels, WheelStream)
    assert len(streamed.wheels) == len(whole.wheels) == SAMPLES
    assert streamed.wheels.t_first_s == whole.wheels.t_first_s
    assert streamed.wheels.t_last_s == whole.wheels.t_last_s
    assert streamed.notes == whole.notes
    assert_same_replay(replayed(whole, method), replayed(streamed, method))


def test_a_stream_reads_back_the_samples_and_their_lines(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write(sample_log(SAMPLES), tmp_path, "csv")
    wheels = held(read_log(path))
    small_blocks(monkeypatch)
    stream = read_log(path).wheels
    assert isinstance(stream, WheelStream)
    blocks = list(stream.blocks())
    assert len(blocks) > 5
    assert [b.first for b in blocks] == list(np.cumsum([0] + [len(b.data) for b in blocks[:-1]]))
    back = stream.materialize()
    assert isinstance(back, EncoderSamples)
    assert isinstance(wheels, EncoderSamples)
    np.testing.assert_array_equal(back.t_s, wheels.t_s)
    np.testing.assert_array_equal(back.left, wheels.left)
    np.testing.assert_array_equal(back.right, wheels.right)
    assert back.origin is not None
    assert back.origin.where(SAMPLES - 1) == f"encoders.csv, line {SAMPLES + 1}"  # header: 1


def test_without_a_temporary_file_the_stream_decodes_the_log_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write(sample_log(SAMPLES), tmp_path, "mcap")
    whole = read_log(path)
    small_blocks(monkeypatch)

    def no_file(*args: object, **kwargs: object) -> None:
        raise OSError("no space left on device")

    monkeypatch.setattr(tempfile, "TemporaryFile", no_file)
    streamed = read_log(path)
    assert isinstance(streamed.wheels, WheelStream)
    assert_same_replay(replayed(whole, Method.EXACT), replayed(streamed, Method.EXACT))


def test_a_log_that_changes_between_readings_is_an_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write(sample_log(SAMPLES), tmp_path, "csv")
    small_blocks(monkeypatch)
    monkeypatch.setattr(tempfile, "TemporaryFile", _no_file)
    log = read_log(path)
    encoders = path / "encoders.csv"
    lines = encoders.read_text().splitlines(keepends=True)
    encoders.write_text("".join(lines[:-100]))  # cut short after the first reading
    with pytest.raises(LogFormatError, match=r"encoders.csv: reads differently from the first"):
        replayed(log, Method.EXACT)


def _no_file(*args: object, **kwargs: object) -> None:
    raise OSError("read-only file system")


def csv_error(root: Path) -> str:
    with pytest.raises(LogFormatError) as excinfo:
        read_log(root)
    return str(excinfo.value)


@pytest.mark.parametrize(
    ("row", "line"),
    [
        ("0.5,1,1\n", 1000),  # time going back
        ("{t},5,5\n", 2500),  # a repeated time with other counts
    ],
)
def test_errors_in_a_long_csv_log_name_the_same_line_as_held_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, row: str, line: int
) -> None:
    rows = ["t,left,right\n"] + [f"{0.01 * i:.2f},{i},{i}\n" for i in range(SAMPLES)]
    t_before = rows[line - 1].split(",")[0]
    rows.insert(line, row.format(t=t_before))
    text = "".join(rows)
    whole = csv_error(make_log(tmp_path, text, name="whole"))
    small_blocks(monkeypatch)
    streamed = csv_error(make_log(tmp_path, text, name="streamed"))
    assert streamed.replace("streamed", "whole") == whole
    assert f"line {line + 1}" in whole


def test_duplicates_across_block_boundaries_are_dropped_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rows = ["t,left,right\n"] + [f"{0.01 * i:.2f},{i},{i}\n" for i in range(SAMPLES)]
    for line in (2000, 1000, 10):
        rows.insert(line, rows[line - 1])  # a row written twice
    text = "".join(rows)
    whole = read_log(make_log(tmp_path, text, name="whole"))
    small_blocks(monkeypatch)
    streamed = read_log(make_log(tmp_path, text, name="streamed"))
    assert isinstance(streamed.wheels, WheelStream)
    assert len(streamed.wheels) == len(whole.wheels) == SAMPLES
    assert [n.replace("streamed", "whole") for n in streamed.notes] == list(whole.notes)
    assert "3 exact duplicate rows dropped" in whole.notes[0]


def test_gather_holds_a_short_log_as_read() -> None:
    origin = SampleOrigin("encoders.csv", Positions(PositionKind.LINE, 2))
    data = EncoderSamples(np.arange(3.0), np.arange(3), np.arange(3), origin=origin)
    assert spool.gather(lambda: iter([data]), origin) is data


def test_encoder_counts_of_a_stream_are_those_of_the_log_held_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = write(sample_log(SAMPLES), tmp_path, "ros1")
    whole = encoder_counts(held(read_log(path)), SEED_VEHICLE)
    small_blocks(monkeypatch)
    log = read_log(path)
    assert isinstance(log.wheels, WheelStream)
    counts = encoder_counts(log.wheels, SEED_VEHICLE)
    np.testing.assert_array_equal(counts.t_s, whole.t_s)
    np.testing.assert_array_equal(counts.left, whole.left)
    np.testing.assert_array_equal(counts.right, whole.right)
