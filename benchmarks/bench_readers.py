"""Reader throughput: ``odocov replay`` on JointState bags against the straightforward script.

For each storage (a ROS 2 ``.mcap`` file, a ROS 2 sqlite3 bag directory, a ROS 1
``.bag``) the benchmark writes N ``sensor_msgs/JointState`` messages at 1 kHz
(joints ``left_wheel_joint``/``right_wheel_joint``) plus one
``PoseWithCovarianceStamped`` fix per second, with the rosbags writers, into a
temporary directory. Then it times, each in a fresh worker process after its
imports (so that the peak resident memory belongs to that one run):

- ``odocov``: ``odocov replay LOG --params P --json OUT`` called in-process
  through the click group;
- ``baseline``: the straightforward script: rosbags ``AnyReader``, deserialise
  every message, collect into numpy arrays, build the Log, same replay call.

- ``cat``: ``cat`` reading the storage files to ``/dev/null``, the disk's (or page
  cache's) own speed, timed the same way.

Every figure is the median of ``--repeat`` runs (default 5) with its minimum and
maximum; the three kinds of run take turns, so that a busy moment of the machine
hits all of them alike, and the load average (``/proc/loadavg``) before and after
every run and the whole is recorded. Both readers must give the same endpoint. The
message bytes are made
by serialising one message with rosbags and patching time stamp and positions with
numpy (checked against rosbags' serialiser on a sample); that only keeps
generation fast, the containers are written by rosbags' own writers.

    python benchmarks/bench_readers.py                 # 300 000 messages
    python benchmarks/bench_readers.py --messages 1000000 --raw --write
    python benchmarks/bench_readers.py --messages 10000000 --no-baseline --dir /var/tmp/bags
    python benchmarks/bench_readers.py --messages 1000000 --no-baseline \
        --formats sqlite3,sqlite3-message,sqlite3-file \
        --json benchmarks/results/readers_compressed.json

``--raw`` also times reading the raw messages of the .mcap file alone: through
AnyReader, through the ``mcap`` library, and through odocov's fast path.
Figures are printed; ``--write`` writes them to ``benchmarks/results/readers.json``
(or ``readers_<N>.json`` for another message count), ``--json PATH`` anywhere.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _results import compile_bytecode, write_results

from odocov.params import load_params

JOINT_TOPIC = "/joint_states"
FIX_TOPIC = "/reference/pose"
JOINTS = ("left_wheel_joint", "right_wheel_joint")
#: The paper's vehicle, the one the sample logs and the tests use.
ROBOT_TOML = Path(__file__).resolve().parents[1] / "sample_logs" / "robot.toml"
N0 = load_params(ROBOT_TOML).counts_per_revolution
T0_NS = 1_700_000_000_000_000_000
FORMATS = ("mcap", "sqlite3", "ros1")
#: Further formats (``--formats``): a sqlite3 bag with rosbag2's zstd compression of
#: each message or of the whole file (a bag directory rosbags' directory reader opens).
COMPRESSED = {"sqlite3-message": "MESSAGE", "sqlite3-file": "FILE"}


# -- generation --------------------------------------------------------------------


def wheel_counts(n: int, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative counts of a weaving run at about 0.28 m/s (whole counts, as encoders give)."""
    k = np.arange(n)
    base = 0.5 * N0 / rate_hz  # counts per sample
    left = np.floor(np.cumsum(base * (1 + 0.2 * np.sin(k / (5 * rate_hz)))))
    right = np.floor(np.cumsum(base * (1 + 0.2 * np.cos(k / (7 * rate_hz)))))
    return left, right


def joint_bytes(store: Any, ros1: bool, t_ns: np.ndarray, rad: np.ndarray) -> list[bytes]:
    """Serialised JointState messages: one by rosbags, the rest patched, a sample re-checked."""
    types = store.types

    def message(i: int) -> Any:
        t = int(t_ns[i])
        stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        header = (
            types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="base_link")
            if ros1
            else types["std_msgs/msg/Header"](stamp=stamp, frame_id="base_link")
        )
        return types["sensor_msgs/msg/JointState"](
            header=header, name=list(JOINTS), position=rad[i].copy(),
            velocity=np.zeros(0), effort=np.zeros(0),
        )  # fmt: skip

    def serialize(i: int) -> bytes:
        msgtype = "sensor_msgs/msg/JointState"
        if ros1:
            return bytes(store.serialize_ros1(message(i), msgtype))
        return bytes(store.serialize_cdr(message(i), msgtype))

    n = t_ns.shape[0]
    template = serialize(0)
    size = len(template)
    pos_at = template.find(rad[0].astype("<f8").tobytes())
    assert pos_at > 0
    rows = np.tile(np.frombuffer(template, np.uint8), (n, 1))
    rows[:, 4:8] = (t_ns // 10**9).astype("<i4").view(np.uint8).reshape(n, 4)
    rows[:, 8:12] = (t_ns % 10**9).astype("<u4").view(np.uint8).reshape(n, 4)
    rows[:, pos_at : pos_at + 16] = rad.astype("<f8").view(np.uint8).reshape(n, 16)
    blob = rows.tobytes()
    del rows
    out = [blob[i * size : (i + 1) * size] for i in range(n)]
    for i in np.linspace(0, n - 1, 50).astype(int):
        assert out[i] == serialize(int(i)), "patched bytes differ from rosbags' serialiser"
    return out


def fix_bytes(store: Any, ros1: bool, t_ns: int, x: float, y: float) -> bytes:
    types = store.types
    stamp = types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    header = (
        types["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="map")
        if ros1
        else types["std_msgs/msg/Header"](stamp=stamp, frame_id="map")
    )
    cov = np.zeros(36)
    cov[0] = cov[7] = 1e-6
    cov[35] = 1e-7
    msgtype = "geometry_msgs/msg/PoseWithCovarianceStamped"
    message = types[msgtype](
        header=header,
        pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=types["geometry_msgs/msg/Pose"](
                position=types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=cov,
        ),
    )
    if ros1:
        return bytes(store.serialize_ros1(message, msgtype))
    return bytes(store.serialize_cdr(message, msgtype))


def write_logs(root: Path, n: int, rate_hz: float, formats: tuple[str, ...]) -> dict[str, Path]:
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    t_ns = T0_NS + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    left, right = wheel_counts(n, rate_hz)
    rad = np.stack([left, right], axis=1) * 2 * math.pi / N0
    fix_rows = np.arange(0, n, int(rate_hz))
    paths: dict[str, Path] = {}
    for fmt in formats:
        ros1 = fmt == "ros1"
        store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        joints = joint_bytes(store, ros1, t_ns, rad)
        fixes = {int(t_ns[k]): fix_bytes(store, ros1, int(t_ns[k]), 0.0, 0.0) for k in fix_rows}
        started = time.perf_counter()
        if ros1:
            path = root / "run.bag"
            with Writer1(path) as w1:
                cj = w1.add_connection(JOINT_TOPIC, "sensor_msgs/msg/JointState", typestore=store)
                cf = w1.add_connection(
                    FIX_TOPIC, "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=store
                )
                for i in range(n):
                    w1.write(cj, int(t_ns[i]), joints[i])
                    if int(t_ns[i]) in fixes:
                        w1.write(cf, int(t_ns[i]), fixes[int(t_ns[i])])
        else:
            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            bagdir = root / f"run_{fmt}"
            w2 = Writer(bagdir, version=9, storage_plugin=plugin)
            if fmt in COMPRESSED:  # rosbag2's zstd compression of each message or the file
                w2.set_compression(CompressionMode[COMPRESSED[fmt]], CompressionFormat.ZSTD)
            with w2:
                cj = w2.add_connection(JOINT_TOPIC, "sensor_msgs/msg/JointState", typestore=store)
                cf = w2.add_connection(
                    FIX_TOPIC, "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=store
                )
                for i in range(n):
                    w2.write(cj, int(t_ns[i]), joints[i])
                    if int(t_ns[i]) in fixes:
                        w2.write(cf, int(t_ns[i]), fixes[int(t_ns[i])])
            path = bagdir
            if fmt == "mcap":
                path = root / "run.mcap"
                (bagdir / f"{bagdir.name}.mcap").rename(path)
        del joints
        size = sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir()))
        print(f"  wrote {fmt:8s} {path.name:12s} {size / 1e6:7.1f} MB"
              f" in {time.perf_counter() - started:5.1f} s", flush=True)  # fmt: skip
        paths[fmt] = path
    return paths


def bags(root: Path, n: int, rate_hz: float, formats: tuple[str, ...]) -> dict[str, Path]:
    """The bags of :func:`write_logs` in ``root``: those already there for the same
    message count (``root/N``) are reused, the others written."""
    folder = root / str(n)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for fmt in formats:
        existing = folder / {"mcap": "run.mcap", "ros1": "run.bag"}.get(fmt, f"run_{fmt}")
        done = folder / f".{fmt}.complete"
        if done.exists():
            print(f"  reusing {existing}", flush=True)
            paths[fmt] = existing
            continue
        paths.update(write_logs(folder, n, rate_hz, (fmt,)))
        done.touch()
    return paths


# -- the two readers (run inside a worker) ------------------------------------------------


def baseline(path: Path, params_path: Path) -> Any:
    """The straightforward script: AnyReader, deserialise each message, numpy, replay."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from odocov.log import EncoderSamples, Fixes, Log
    from odocov.replay import replay

    files = [path] if path.is_file() else sorted(path.glob("*.db3")) + sorted(path.glob("*.mcap"))
    store = get_typestore(Stores.ROS2_HUMBLE)
    t, left, right, ft, poses, covs = [], [], [], [], [], []
    with AnyReader(files, default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic in (JOINT_TOPIC, FIX_TOPIC)]
        for conn, t_ns, raw in reader.messages(connections=conns):
            msg: Any = reader.deserialize(raw, conn.msgtype)
            if conn.topic == JOINT_TOPIC:
                names = list(msg.name)
                t.append(t_ns)
                left.append(msg.position[names.index(JOINTS[0])])
                right.append(msg.position[names.index(JOINTS[1])])
            else:
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                ft.append(t_ns)
                poses.append((p.x, p.y, math.atan2(2 * (q.w * q.z + q.x * q.y),
                                                    1 - 2 * (q.y**2 + q.z**2))))  # fmt: skip
                c = msg.pose.covariance.reshape(6, 6)[np.ix_([0, 1, 5], [0, 1, 5])]
                covs.append(c)
    scale = N0 / (2 * math.pi)
    encoders = EncoderSamples(np.array(t) / 1e9, np.array(left) * scale, np.array(right) * scale)
    cov = np.array(covs)
    fixes = Fixes(np.array(ft) / 1e9, np.array(poses), cov, np.any(cov != 0, axis=(1, 2)))
    result = replay(Log(str(path), encoders, fixes), load_params(params_path))
    return [float(v) for v in result.end.pose[0]]


def odocov_replay(path: Path, params_path: Path, out: Path) -> Any:
    from odocov.cli.main import cli

    code = cli.main(
        ["replay", str(path), "--params", str(params_path), "--json", str(out), "--force"],
        standalone_mode=False,
    )
    assert code in (0, None), code
    return json.loads(out.read_text())["endpoint"]["pose"]


def raw_reads(path: Path) -> dict[str, float]:
    """Seconds to get the raw bytes of every JointState message of an .mcap file."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from odocov.io.bag.source import BagSource

    out = {}
    started = time.perf_counter()
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic == JOINT_TOPIC]
        n = sum(1 for _ in reader.messages(connections=conns))
    out["anyreader"] = time.perf_counter() - started
    started = time.perf_counter()
    with path.open("rb") as handle:
        m = sum(1 for _ in make_reader(handle).iter_messages(topics=[JOINT_TOPIC]))
    out["mcap_library"] = time.perf_counter() - started
    started = time.perf_counter()
    with BagSource(path) as bag:
        k = sum(len(b) for b in bag.batches(JOINT_TOPIC))
    out["odocov_fast_path"] = time.perf_counter() - started
    assert n == m == k
    return out


def memory_mb(field: str) -> float:
    """VmRSS (now) or VmHWM (peak) of this process [MB]; both restart at exec."""
    with open("/proc/self/status", encoding="ascii") as handle:
        for line in handle:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1e3
    return float("nan")


def worker(which: str, path: Path, params_path: Path, out: Path) -> None:
    # Imports happen before the clock starts.
    import rosbags.highlevel  # noqa: F401

    import odocov.cli.main
    import odocov.io.bag.decode  # noqa: F401

    before = memory_mb("VmRSS")
    started = time.perf_counter()
    if which == "cat":
        files = [path] if path.is_file() else sorted(path.iterdir())
        subprocess.run(["cat", *map(str, files)], check=True, stdout=subprocess.DEVNULL)
        result: Any = None
    elif which == "raw":
        result = raw_reads(path)
    elif which == "baseline":
        result = baseline(path, params_path)
    else:
        result = odocov_replay(path, params_path, out)
    seconds = time.perf_counter() - started
    # Not ru_maxrss: Linux carries it over from the parent through fork and exec.
    peak = memory_mb("VmHWM")
    print(json.dumps({"seconds": seconds, "peak_rss_mb": peak, "rss_before_mb": before,
                      "result": result}))  # fmt: skip


def measure(which: str, path: Path, params_path: Path, out: Path) -> dict[str, Any]:
    """One run in a fresh process, with the 1-minute load average before and after it."""
    load_before = loadavg()[0]
    proc = subprocess.run(
        [sys.executable, __file__, "--worker", which, str(path), str(params_path), str(out)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    run = dict(json.loads(proc.stdout.strip().splitlines()[-1]))
    run["load1_before"], run["load1_after"] = load_before, loadavg()[0]
    return run


def loadavg() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    with open("/proc/loadavg", encoding="ascii") as handle:
        return [float(v) for v in handle.read().split()[:3]]


def summary(runs: list[dict[str, Any]], key: str) -> dict[str, float]:
    """Median, minimum and maximum of one figure over repeated runs."""
    values = [float(r[key]) for r in runs]
    return {"median": float(np.median(values)), "min": min(values), "max": max(values)}


def ratios(slow: list[dict[str, Any]], fast: list[dict[str, Any]]) -> dict[str, float]:
    """Median, minimum and maximum of the time ratios of runs taken in turn."""
    values = [a["seconds"] / b["seconds"] for a, b in zip(slow, fast, strict=True)]
    return {"median": float(np.median(values)), "min": min(values), "max": max(values)}


def spread(stats: dict[str, float], unit: str = "s", digits: int = 2) -> str:
    return (
        f"{stats['median']:.{digits}f} {unit} ({stats['min']:.{digits}f}-{stats['max']:.{digits}f})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--messages", type=int, default=300_000, help="JointState messages")
    parser.add_argument("--rate", type=float, default=1000.0, help="message rate [Hz]")
    parser.add_argument(
        "--formats", default=",".join(FORMATS),
        help="mcap,sqlite3,ros1 (default), sqlite3-message, sqlite3-file",
    )  # fmt: skip
    parser.add_argument("--repeat", type=int, default=5, help="runs of each kind (median)")
    parser.add_argument("--no-baseline", action="store_true", help="skip the rosbags script")
    parser.add_argument("--raw", action="store_true", help="also time raw .mcap reading")
    parser.add_argument("--write", action="store_true", help="write benchmarks/results/")
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    parser.add_argument(
        "--dir", type=Path, help="write the bags here, or reuse those already there (kept)"
    )
    parser.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    compile_bytecode()  # timed processes start as after pip install
    if args.worker:
        which, path, params_path, out = args.worker
        worker(which, Path(path), Path(params_path), Path(out))
        return
    target = args.json
    if target is None and args.write:
        name = "readers.json" if args.messages == 1_000_000 else f"readers_{args.messages}.json"
        target = Path(__file__).parent / "results" / name
    formats = tuple(f for f in args.formats.split(",") if f)
    kinds = ["cat", "odocov"] + ([] if args.no_baseline else ["baseline"])
    print(f"odocov reader benchmark: {args.messages} JointState messages at {args.rate:g} Hz,"
          f" median of {args.repeat} runs (min-max)", flush=True)  # fmt: skip
    import rosbags

    report: dict[str, Any] = {
        "messages": args.messages,
        "rate_hz": args.rate,
        "repeat": args.repeat,
        "python": platform.python_version(),
        "rosbags": getattr(rosbags, "__version__", "?"),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "loadavg_before": loadavg(),
        "results": {},
    }
    with tempfile.TemporaryDirectory(prefix="odocov-bench-") as tmp:
        root = Path(tmp)
        params_path = ROBOT_TOML
        paths = bags(args.dir or root, args.messages, args.rate, formats)
        report["loadavg_after_writing"] = loadavg()
        for fmt, path in paths.items():
            runs: dict[str, list[dict[str, Any]]] = {k: [] for k in kinds}
            for _ in range(args.repeat):
                for kind in kinds:  # take turns
                    runs[kind].append(measure(kind, path, params_path, root / f"{kind}.json"))
            ours = runs["odocov"][0]["result"]
            for base in runs.get("baseline", []):
                if not np.allclose(base["result"], ours, rtol=1e-9, atol=1e-9):
                    raise SystemExit(f"{fmt}: endpoints differ: {base['result']} {ours}")
            entry: dict[str, Any] = {
                "bytes": sum(
                    p.stat().st_size for p in ([path] if path.is_file() else path.iterdir())
                ),
                "runs": runs,
            }
            for kind in kinds:
                entry[kind] = {
                    "seconds": summary(runs[kind], "seconds"),
                    "peak_rss_mb": summary(runs[kind], "peak_rss_mb"),
                    "rss_before_mb": summary(runs[kind], "rss_before_mb"),
                    "load1": summary(runs[kind], "load1_before"),
                }
            line = f"  {fmt:8s} cat {spread(entry['cat']['seconds'], digits=3)}"
            line += f"   odocov {spread(entry['odocov']['seconds'])}"
            line += f" peak {entry['odocov']['peak_rss_mb']['median']:.0f} MB"
            entry["odocov_over_cat"] = ratios(runs["odocov"], runs["cat"])
            line += f" ({entry['odocov_over_cat']['median']:.1f}x cat)"
            if "baseline" in runs:
                entry["speedup"] = ratios(runs["baseline"], runs["odocov"])
                line += f"   baseline {spread(entry['baseline']['seconds'])}"
                line += f" peak {entry['baseline']['peak_rss_mb']['median']:.0f} MB"
                line += f"   speed-up {spread(entry['speedup'], unit='x', digits=1)}"
            load = entry["odocov"]["load1"]
            line += f"   load {load['min']:.1f}-{load['max']:.1f}"
            report["results"][fmt] = entry
            print(line, flush=True)
        if args.raw and "mcap" in paths:
            raw = measure("raw", paths["mcap"], params_path, root / "r.json")["result"]
            report["raw_mcap_read_s"] = raw
            print("  raw .mcap read (bytes of every JointState, no decoding): "
                  + ", ".join(f"{k} {v:.2f} s" for k, v in raw.items()))  # fmt: skip
    report["loadavg_after"] = loadavg()
    print(f"  load average before {report['loadavg_before']}, after {report['loadavg_after']}")
    write_results(target, report, indent="  ")


if __name__ == "__main__":
    main()
