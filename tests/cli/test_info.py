"""``odocov info`` through click's CliRunner: the text, the JSON, and one-line errors."""

from __future__ import annotations

import json
import sqlite3
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from odocov.cli.main import cli
from odocov.io.bag.writer import write_bag
from odocov.io.csvdir import write_csv_log
from odocov.log import EncoderSamples, Fixes, Log

N0 = 4000.0


def run(*args: str | Path) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def sample_log(n: int = 201) -> Log:
    t = 1_700_000_000.0 + np.linspace(0.0, 0.01 * (n - 1), n)
    counts = np.linspace(0.0, 25.0 * (n - 1), n)
    fixes = Fixes(
        t_s=t[[0, -1]],
        pose=np.array([[0.0, 0.0, 0.0], [1.0, 0.1, 0.2]]),
        cov=np.array([np.eye(3) * 1e-6, np.eye(3) * 1e-6]),
        has_cov=np.array([True, True]),
    )
    return Log("sample", EncoderSamples(t, counts, np.round(counts * 1.1)), fixes)


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    return write_bag(sample_log(), tmp_path / "run.mcap", "mcap", "jointstate", N0)


def test_info_text(bag: Path) -> None:
    result = run("info", bag)
    assert result.exit_code == 0, result.output
    out = result.output
    assert "storage    mcap, 1 file" in out
    assert "(2023-11-14 22:13:20 UTC)" in out
    assert "2.000 s, 203 messages" in out
    assert "/joint_states    sensor_msgs/msg/JointState" in out
    assert "100.0 Hz  encoder" in out
    assert "encoder    /joint_states (sensor_msgs/JointState, joints left_wheel_joint /" in out
    assert "flags: --encoder-topic /joint_states" in out
    assert "flags: --reference-topic /reference/pose" in out


def test_info_json(bag: Path, tmp_path: Path) -> None:
    out = tmp_path / "info.json"
    result = run("info", bag, "--json", out)
    assert result.exit_code == 0, result.output
    doc = json.loads(out.read_text())
    assert doc["storage"] == "mcap"
    assert doc["messages"] == 203
    assert doc["duration"] == pytest.approx(2.0)
    topics = {t["name"]: t for t in doc["topics"]}
    assert topics["/joint_states"]["count"] == 201
    assert topics["/joint_states"]["rate_hz"] == pytest.approx(100.0)
    assert doc["encoder"]["kind"] == "jointstate"
    assert doc["encoder"]["flags"] == "--encoder-topic /joint_states"
    assert doc["reference"]["topic"] == "/reference/pose"
    assert run("info", bag, "--json", out).exit_code == 2  # exists: --force needed
    assert run("info", bag, "--json", out, "--force").exit_code == 0


def test_info_json_to_stdout(tmp_path: Path) -> None:
    path = write_bag(sample_log(), tmp_path / "ticks.bag", "ros1", "ticks")
    result = run("info", path, "--json", "-")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    assert doc["storage"] == "ros1"
    assert (
        doc["encoder"]["flags"] == "--left-topic /wheel/left_ticks --right-topic /wheel/right_ticks"
    )


def test_info_honours_the_topic_flags(tmp_path: Path) -> None:
    path = write_bag(sample_log(), tmp_path / "bag", "ros2-sqlite3", "ticks")
    result = run("info", path, "--left-topic", "/wheel/right_ticks", "--right-topic",
                 "/wheel/left_ticks")  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "encoder    /wheel/right_ticks + /wheel/left_ticks" in result.output


def test_info_csv_log(tmp_path: Path) -> None:
    log = sample_log()
    enc = log.wheels
    assert isinstance(enc, EncoderSamples)
    write_csv_log(tmp_path / "csv", enc.t_s, enc.left, enc.right, log.fixes)
    result = run("info", tmp_path / "csv")
    assert result.exit_code == 0, result.output
    assert "encoders   201 samples" in result.output
    assert "2 fixes, 2 with covariance" in result.output


@pytest.mark.parametrize(
    ("args", "phrase"),
    [
        (["--encoder-topic", "/odom"], "no topic '/odom' (--encoder-topic)"),
        (["--reference-topic", "/joint_states"], "--reference-topic needs"),
    ],
)
def test_info_errors_are_one_line(bag: Path, args: list[str], phrase: str) -> None:
    result = run("info", bag, *args)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("odocov: error: ")
    assert phrase in lines[0]
    assert "Traceback" not in result.output


@pytest.mark.parametrize("content", [b"", b"#ROSBAG V2.0\n" + b"\x00" * 20, b"\x89MCAP0\r\n"])
def test_info_bad_files(tmp_path: Path, content: bytes) -> None:
    suffix = ".mcap" if content.startswith(b"\x89") else ".bag"
    path = tmp_path / f"bad{suffix}"
    path.write_bytes(content)
    result = run("info", path)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0]


def test_info_missing_path(tmp_path: Path) -> None:
    result = run("info", tmp_path / "nothing.mcap")
    assert result.exit_code == 2
    assert "no such file or directory" in result.stderr


@pytest.mark.parametrize("value", ["world", "world:", ":base", "a:b:c", "same:same"])
def test_reference_frame_flag_is_parsed_at_the_flag(bag: Path, value: str) -> None:
    result = run("info", bag, "--reference-frame", value)
    assert result.exit_code == 2
    assert f"--reference-frame: {value!r} is not PARENT:CHILD" in result.output


def test_info_of_messages_without_time_stamps(tmp_path: Path) -> None:
    # rosbags gives such a storage an empty time range (start 2^63 - 1, end 0): the
    # summary says the time is unknown instead of printing that range.
    db3 = tmp_path / "untimed.db3"
    with closing(sqlite3.connect(db3)) as db:
        db.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL,"
                   " type TEXT NOT NULL, serialization_format TEXT NOT NULL)")  # fmt: skip
        db.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER,"
                   " timestamp INTEGER, data BLOB)")  # fmt: skip
        db.execute("INSERT INTO topics VALUES (1, '/x', 'std_msgs/msg/Int32', 'cdr')")
        db.executemany("INSERT INTO messages VALUES (?, 1, NULL, x'00')", [(1,), (2,)])
        db.commit()
    result = run("info", db3)
    assert result.exit_code == 0, result.output
    assert "time       unknown: 2 messages without time stamps" in result.output
    doc = json.loads(run("info", db3, "--json", "-").output)
    assert doc["start"] is None and doc["messages"] == 2
