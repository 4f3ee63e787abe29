"""Ingest throughput and memory, against rosbags' own read-and-deserialise loop.

Run ``.venv/bin/python -m tests.logs.bench_ingest`` (not a pytest module: a benchmark is reported,
not asserted). It measures, in the same process and interleaved, best of ``--repeat``:

- rosbags: ``AnyReader`` over the profile's topics, ``deserialize_*`` of every message;
- agpipe read: :class:`~agpipe.logs.rosbag.BagSource` reading the same topics into columns;
- agpipe ingest: the whole :func:`~agpipe.logs.ingest.ingest_log` (hash, tables, Parquet);

on the shared Husky bag (ROS1, and converted to ROS2 sqlite3 and mcap) and on a generated ROS1
bag of 200k profile messages; and the peak RSS of ingesting that bag with and without 20k large
messages of a topic the profile does not read.
"""

from __future__ import annotations

import argparse
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rosbags.convert import convert
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer

from agpipe.logs import LogPath, builtin_profile, detect_format, ingest_log
from agpipe.logs.profiles import select_topics
from agpipe.logs.sources import open_log
from tests.logs.synthetic import T0_NS, ground_truth, make_msg, ros1_store, ros_messages

HUSKY = Path(__file__).resolve().parents[3] / "shared" / "data" / "logs" / "husky_outdoor_drive.bag"


def profile_topics(path: Path) -> list[str]:
    log = LogPath(path, detect_format(path))
    source = open_log(log)
    try:
        chosen = select_topics(builtin_profile("ros"), source.topics()).chosen
    finally:
        source.close()
    return [t.topic for t in chosen.values()]


def rosbags_loop(path: Path, topics: list[str]) -> int:
    with AnyReader([path]) as reader:
        store = reader.typestore
        deserialize = store.deserialize_ros1 if not reader.is2 else store.deserialize_cdr
        conns = [c for c in reader.connections if c.topic in topics]
        n = 0
        for conn, _, raw in reader.messages(connections=conns):
            deserialize(raw, conn.msgtype)
            n += 1
    return n


def agpipe_read(path: Path) -> int:
    log = LogPath(path, detect_format(path))
    profile = builtin_profile("ros")
    source = open_log(log)
    try:
        chosen = select_topics(profile, source.topics()).chosen
        requests = [profile.slot(s).request(t) for s, t in chosen.items()]  # type: ignore[union-attr]
        result = source.read(requests)
    finally:
        source.close()
    return sum(len(t) for t in result.topics.values())


def best(func: Callable[[], int], repeat: int) -> tuple[int, float]:
    times = []
    n = 0
    for _ in range(repeat):
        start = time.perf_counter()
        n = func()
        times.append(time.perf_counter() - start)
    return n, min(times)


def generated_bag(path: Path, n_messages: int, scans: int) -> Path:
    """ROS1 bag: the generated run's topics repeated to ``n_messages`` (header stamps patched
    into pre-serialised templates), plus ``scans`` LaserScans of 1080 ranges on /scan."""
    store = ros1_store()
    truth = ground_truth(seconds=1.0)
    templates: dict[str, tuple[str, bytes]] = {}
    for topic, msgtype, _, msg in ros_messages(truth, store):
        templates.setdefault(topic, (msgtype, bytes(store.serialize_ros1(msg, msgtype))))
    rates = {"/battery": 10, "/odom": 50, "/imu/data": 100, "/fix": 5, "/mode": 1}
    per_second = sum(rates.values())
    seconds = n_messages // per_second
    scan = make_msg(store, "sensor_msgs/msg/LaserScan", ranges=np.ones(1080, np.float32), header={})
    scan_raw = bytes(store.serialize_ros1(scan, "sensor_msgs/msg/LaserScan"))
    events: list[tuple[int, str]] = []
    for topic, rate in rates.items():
        events += [(T0_NS + int(i * 1e9 / rate), topic) for i in range(seconds * rate)]
    events += [(T0_NS + int(i * seconds * 1e9 / max(scans, 1)), "/scan") for i in range(scans)]
    events.sort()
    with Ros1Writer(path) as writer:
        conns = {t: writer.add_connection(t, m, typestore=store) for t, (m, _) in templates.items()}
        conns["/scan"] = writer.add_connection(
            "/scan", "sensor_msgs/msg/LaserScan", typestore=store
        )
        for t, topic in events:
            raw = bytearray(scan_raw if topic == "/scan" else templates[topic][1])
            if topic != "/mode":  # header: seq, stamp.sec, stamp.nsec
                struct.pack_into("<II", raw, 4, t // 1_000_000_000, t % 1_000_000_000)
            writer.write(conns[topic], t, bytes(raw))
    return path


def peak_rss_mb(path: Path, out: Path) -> float:
    """Peak resident memory (VmHWM, MB) of a fresh process ingesting ``path``."""
    code = (
        "import sys; from pathlib import Path;"
        "from agpipe.logs import LogPath, detect_format, ingest_log;"
        "p = Path(sys.argv[1]); ingest_log(LogPath(p, detect_format(p)), Path(sys.argv[2]));"
        "print(next(x for x in open('/proc/self/status') if x.startswith('VmHWM')))"
    )
    command = [sys.executable, "-c", code, str(path), str(out)]
    done = subprocess.run(command, check=True, capture_output=True, text=True)
    return int(done.stdout.split()[-2]) / 1024


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--messages", type=int, default=200_000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="agpipe-bench-") as tmp:
        folder = Path(tmp)
        bags: dict[str, Path] = {}
        if HUSKY.exists():
            bags["husky ros1"] = HUSKY
            for storage in ("sqlite3", "mcap"):
                dst = folder / f"husky_{storage}"
                convert([HUSKY], dst, storage, 9, None, "file", None, None, [], [], [], [])
                bags[f"husky ros2-{storage}"] = dst
        start = time.perf_counter()
        bags["generated ros1"] = generated_bag(folder / "gen.bag", args.messages, 0)
        print(f"generated {args.messages} messages in {time.perf_counter() - start:.1f} s")
        for name, path in bags.items():
            topics = profile_topics(path)
            rb = ag = ing = float("inf")
            n = 0
            for i in range(args.repeat):  # interleaved, so that CPU contention hits all alike
                n, t = best(lambda p=path, tp=topics: rosbags_loop(p, tp), 1)
                rb = min(rb, t)
                ag = min(ag, best(lambda p=path: agpipe_read(p), 1)[1])
                out = folder / f"out_{i}"
                start = time.perf_counter()
                ingest_log(LogPath(path, detect_format(path)), out)
                ing = min(ing, time.perf_counter() - start)
            print(
                f"{name}: {n} messages; rosbags {n / rb:,.0f} msg/s; agpipe read {n / ag:,.0f} "
                f"msg/s ({rb / ag:.2f}x); full ingest {n / ing:,.0f} msg/s ({rb / ing:.2f}x)"
            )
        small = generated_bag(folder / "plain.bag", 20_000, 0)
        noisy = generated_bag(folder / "noisy.bag", 20_000, 20_000)
        print(
            f"peak RSS ingesting 20k messages: {peak_rss_mb(small, folder / 'm1'):.0f} MB alone, "
            f"{peak_rss_mb(noisy, folder / 'm2'):.0f} MB with 20k LaserScans "
            f"({noisy.stat().st_size / 2**20:.0f} MB file) on a topic not read"
        )


if __name__ == "__main__":
    main()
