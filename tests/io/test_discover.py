"""odocov.io.discover: the one rule for what a log is, and the search for logs.

Known answers first (each form of log, the split-bag naming rule, the messages of
the paths that are not logs), then the search (order, hidden folders, links, a log
named twice, missing paths), then the property that reading and searching agree:
a directory is one log for ``read_log`` exactly when the search keeps it whole.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from odocov.errors import LogFormatError
from odocov.io import LogKind, MissingLog, detect_kind, find_logs, log_kind, read_log
from odocov.io.discover import is_split_bag
from tests.vehicles import REPO, ROBOT_TOML

SAMPLES = REPO / "sample_logs"


def touch(path: Path, text: str = "") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def folder(root: Path, *names: str) -> Path:
    """A directory holding empty files of these names."""
    root.mkdir(parents=True)
    for name in names:
        touch(root / name)
    return root


# --- what a log is ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("run.mcap", LogKind.MCAP),
        ("run.MCAP", LogKind.MCAP),
        ("run.bag", LogKind.ROS1),
        ("run_0.db3", LogKind.ROS2),
    ],
)
def test_detect_kind_by_suffix(tmp_path: Path, name: str, kind: LogKind) -> None:
    path = touch(tmp_path / name)
    assert detect_kind(path) is kind
    assert log_kind(path) is kind


@pytest.mark.parametrize(
    ("names", "kind"),
    [
        (["encoders.csv"], LogKind.CSV),
        (["encoders.csv", "fixes.csv", "run.mcap"], LogKind.CSV),  # CSV comes first
        (["metadata.yaml"], LogKind.ROS2),
        (["metadata.yaml", "bag.mcap", "other.mcap"], LogKind.ROS2),  # the metadata says
        (["run_0.db3"], LogKind.ROS2),
        (["a.db3", "b.db3"], LogKind.ROS2),
        (["run_0.mcap"], LogKind.ROS2),  # a split bag of one part
        (["run_0.mcap", "run_1.mcap", "run_2.mcap"], LogKind.ROS2),
        (["x_y_10.mcap", *(f"x_y_{i}.mcap" for i in range(10))], LogKind.ROS2),
        (["run.mcap"], None),
        (["a.mcap", "b.mcap"], None),
        (["run_1.mcap", "run_2.mcap"], None),  # rosbag2 counts from 0
        (["run_0.mcap", "run_2.mcap"], None),  # a gap
        (["a_0.mcap", "b_1.mcap"], None),  # two names
        (["run_0.mcap", "run_00.mcap"], None),  # index 0 twice
        (["fixes.csv"], None),
        (["notes.txt", "run.bag"], None),
        ([], None),
    ],
)
def test_directory_kinds(tmp_path: Path, names: list[str], kind: LogKind | None) -> None:
    assert log_kind(folder(tmp_path / "d", *names)) is kind


def test_split_bag_rule() -> None:
    assert is_split_bag([Path("bag_0.mcap"), Path("bag_1.mcap")])
    assert is_split_bag([Path("rosbag2_2024_01_01-12_00_00_0.mcap")])
    assert not is_split_bag([])
    assert not is_split_bag([Path("bag.mcap")])
    assert not is_split_bag([Path("bag_0.mcap"), Path("bag_0.db3")])


def test_missing_path_is_not_a_log(tmp_path: Path) -> None:
    assert log_kind(tmp_path / "missing.mcap") is None


def refusal(path: Path) -> str:
    """The one-line message with which both detect_kind and read_log refuse ``path``."""
    messages = []
    for call in (detect_kind, read_log):
        with pytest.raises(LogFormatError) as info:
            call(path)
        messages.append(str(info.value))
    assert messages[0] == messages[1] and "\n" not in messages[0]
    return messages[0]


@pytest.mark.parametrize("name", ["run.txt", "run.csv", "encoders.csv", "run", "run.bag.gz"])
def test_unknown_suffix(tmp_path: Path, name: str) -> None:
    path = touch(tmp_path / name, "t,left,right\n0,0,0\n")
    assert refusal(path).startswith(f"{path}: unknown log format")


def test_nonexistent_path(tmp_path: Path) -> None:
    path = tmp_path / "missing.mcap"
    assert refusal(path) == f"{path}: no such file or directory"


def test_a_link_loop_or_a_link_to_nothing_says_so(tmp_path: Path) -> None:
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    (tmp_path / "gone").symlink_to(tmp_path / "never")
    assert refusal(tmp_path / "a") == f"{tmp_path / 'a'}: a loop of symbolic links, not a log"
    assert refusal(tmp_path / "gone") == (
        f"{tmp_path / 'gone'}: a symbolic link to nothing ({tmp_path / 'never'} does not exist)"
    )
    assert find_logs([tmp_path / "a"]) == [
        MissingLog(tmp_path / "a", f"{tmp_path / 'a'}: a loop of symbolic links, not a log")
    ]


def test_empty_directory(tmp_path: Path) -> None:
    assert refusal(tmp_path) == (
        f"{tmp_path}: not a log directory (expected encoders.csv + fixes.csv, or a ROS 2"
        " bag with metadata.yaml / .db3 / .mcap files)"
    )


def test_folder_of_one_mcap_log_names_the_file(tmp_path: Path) -> None:
    root = folder(tmp_path / "d", "run.mcap", "truth.csv")
    assert refusal(root) == (
        f"{root}: not a log directory but a folder holding one .mcap log; name the file"
        f" ({root / 'run.mcap'})"
    )


def test_folder_of_mcap_logs_says_so_in_one_line(tmp_path: Path) -> None:
    root = folder(tmp_path / "d", "b.mcap", "a.mcap", "c.mcap")
    text = refusal(root)
    assert text.startswith(f"{root}: not a log directory but a folder of 3 separate .mcap logs")
    assert "(a.mcap ... c.mcap)" in text and "NAME_0.mcap, NAME_1.mcap" in text


# --- finding the logs that arguments name -----------------------------------------------


def test_find_logs_searches_directories(tmp_path: Path) -> None:
    root = tmp_path / "logs"
    touch(root / "z" / "encoders.csv")
    touch(root / "a" / "sub" / "encoders.csv")
    touch(root / "a" / "sub" / "inner" / "encoders.csv")  # inside a log: not a log of its own
    touch(root / "m" / "one.mcap")
    touch(root / "m" / "two.bag")
    touch(root / "m" / "notes.txt")
    touch(root / "bag2" / "metadata.yaml")
    touch(root / "bag2" / "bag2_0.mcap")  # a ROS 2 bag directory: one log
    touch(root / "split" / "part_1.mcap")
    touch(root / "split" / "part_0.mcap")  # a split bag without metadata.yaml: one log
    touch(root / "sqlite" / "run_0.db3")
    touch(root / ".hidden" / "encoders.csv")
    touch(root / "m" / ".partial.mcap")
    single = root / "z"
    found = find_logs([root, single, tmp_path / "absent"])
    assert found == [
        root / "a" / "sub",
        root / "bag2",
        root / "m" / "one.mcap",
        root / "m" / "two.bag",
        root / "split",
        root / "sqlite",
        root / "z",
        MissingLog(tmp_path / "absent", f"{tmp_path / 'absent'}: no such file or directory"),
    ]  # z named again is kept once


def test_a_log_is_kept_as_given(tmp_path: Path) -> None:
    single = touch(tmp_path / "run" / "encoders.csv").parent
    assert find_logs([single]) == [single]
    other = touch(tmp_path / "notes.txt")  # a file: its reader will say what is wrong
    assert find_logs([other]) == [other]


def test_a_directory_without_logs_costs_only_itself(tmp_path: Path) -> None:
    empty = folder(tmp_path / "empty", "notes.txt")
    log = touch(tmp_path / "run.mcap")
    found = find_logs([empty, log])
    assert found[1] == log
    assert isinstance(found[0], MissingLog) and found[0].path == empty
    assert found[0].message.startswith(f"{empty}: no logs found in this directory")


def test_links_and_loops(tmp_path: Path) -> None:
    root = tmp_path / "logs"
    run = touch(root / "a" / "run.bag")
    (root / "a" / "loop").symlink_to(root, target_is_directory=True)
    (root / "b").symlink_to(root / "a", target_is_directory=True)  # the same folder again
    (tmp_path / "alias.bag").symlink_to(run)
    (root / "self").symlink_to(root / "self")  # a link to itself: neither a log nor a folder
    (root / "gone.bag").symlink_to(tmp_path / "nothing.bag")  # a link to nothing
    assert find_logs([root]) == [run]
    assert find_logs([run, tmp_path / "alias.bag", root]) == [run]  # one file, three names


def test_a_searched_folder_reached_through_a_link_holds_the_same_logs(tmp_path: Path) -> None:
    # Only links are resolved in a search; every other entry's real path is its name in
    # the real folder: the same logs through two names of a folder are found once.
    outside = touch(tmp_path / "elsewhere" / "run.bag")
    root = tmp_path / "logs"
    own = touch(root / "own.bag")
    (root / "link.bag").symlink_to(outside)
    via = tmp_path / "via"
    via.symlink_to(root, target_is_directory=True)
    assert find_logs([outside, via]) == [outside, via / "own.bag"]
    assert find_logs([via, root]) == [via / "link.bag", via / "own.bag"]
    assert find_logs([root, own]) == [root / "link.bag", own]


def test_order_is_the_order_given(tmp_path: Path) -> None:
    logs = [touch(tmp_path / f"{name}.mcap") for name in ("c", "a", "b")]
    assert find_logs(logs) == logs
    assert find_logs([tmp_path]) == sorted(logs)


# --- reading and searching agree ---------------------------------------------------------


LAYOUTS = [
    ["encoders.csv", "fixes.csv"],
    ["metadata.yaml", "bag_0.mcap"],
    ["run_0.db3"],
    ["bag_0.mcap", "bag_1.mcap"],
    ["bag_0.mcap"],
    ["run.mcap"],
    ["a.mcap", "b.mcap"],
    ["a_1.mcap", "a_2.mcap"],
    ["a.bag", "b.bag"],
    ["fixes.csv"],
]


@pytest.mark.parametrize("names", LAYOUTS, ids=["+".join(n) for n in LAYOUTS])
def test_read_log_and_the_search_agree(tmp_path: Path, names: list[str]) -> None:
    root = folder(tmp_path / "d", *names)
    one_log = find_logs([root]) == [root]
    try:
        detect_kind(root)
        readable = True
    except LogFormatError:
        readable = False
    assert one_log == readable == (log_kind(root) is not None)
    if not one_log:  # the search lists the log files inside, or reports none
        inside = [p for p in find_logs([root]) if isinstance(p, Path)]
        assert inside == sorted(root / n for n in names if Path(n).suffix in (".mcap", ".bag"))


# --- what is not a regular file is refused before anything opens it ---------------------------


@pytest.mark.parametrize("name", ["run.mcap", "run.bag", "run_0.db3", "plain"])
def test_a_fifo_is_not_a_log(tmp_path: Path, name: str) -> None:
    fifo = tmp_path / name
    os.mkfifo(fifo)
    with pytest.raises(LogFormatError) as info:
        read_log(fifo)  # opening it would block until a writer came
    assert (
        str(info.value) == f"{fifo}: is a FIFO, not a log (logs are regular files or directories)"
    )


def test_a_device_is_not_a_log() -> None:
    with pytest.raises(LogFormatError, match=r"^/dev/zero: is a character device, not a log"):
        detect_kind(Path("/dev/zero"))


@pytest.mark.parametrize(
    ("names", "special"),
    [
        (["encoders.csv"], "fixes.csv"),
        (["fixes.csv"], "encoders.csv"),
        (["metadata.yaml"], "bag_0.db3"),
        (["bag_0.db3"], "metadata.yaml"),
        (["metadata.yaml"], "bag_0.mcap"),
    ],
)
def test_a_fifo_inside_a_log_is_refused_by_name(
    tmp_path: Path, names: list[str], special: str
) -> None:
    log = folder(tmp_path / "run", *names)
    os.mkfifo(log / special)
    with pytest.raises(LogFormatError) as info:
        read_log(log)
    assert str(info.value) == (
        f"{log / special}: is a FIFO, not a regular file; refusing to read it (it could block or"
        " never end)"
    )


def test_a_log_linked_to_a_device_is_refused(tmp_path: Path) -> None:
    log = folder(tmp_path / "run", "encoders.csv")
    (log / "fixes.csv").symlink_to("/dev/zero")  # reading it would never end
    with pytest.raises(LogFormatError, match=r"fixes.csv: is a character device, not a regular"):
        read_log(log)


def test_verify_is_not_blocked_by_fifos(tmp_path: Path) -> None:
    """A real process, with a timeout: a read of a FIFO would hang it."""
    good = tmp_path / "logs" / "good"
    good.mkdir(parents=True)
    for name in ("encoders.csv", "fixes.csv"):
        (good / name).write_bytes((SAMPLES / "fb_2m" / name).read_bytes())
    os.mkfifo(tmp_path / "logs" / "pipe.mcap")
    csv_fifo = folder(tmp_path / "logs" / "csv_fifo", "encoders.csv")
    os.mkfifo(csv_fifo / "fixes.csv")
    logs = tmp_path / "logs"
    done = subprocess.run(
        [sys.executable, "-m", "odocov", "verify", str(logs), str(logs / "pipe.mcap"),
         "--params", str(ROBOT_TOML), "--jobs", "1"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert done.stderr.splitlines() == [
        f"odocov: error: {csv_fifo / 'fixes.csv'}: is a FIFO, not a regular file; refusing to"
        " read it (it could block or never end)",
        f"odocov: error: {tmp_path / 'logs' / 'pipe.mcap'}: is a FIFO, not a log (logs are"
        " regular files or directories)",
    ]
    assert "inside   d2" in done.stdout
