"""ROS2 ingest (sqlite3 and mcap bags converted from the real Husky bag) against rosbags' own
read-and-deserialise loop over the same topics, per core (issue 21 item 3).

    .venv/bin/python benchmarks/bench_ingest_ros2.py [--copies 4] [--rounds 3] [--out FILE.json]

The Husky ROS1 bag of ``../shared/data/logs`` is converted with rosbags to ROS2 sqlite3 and
mcap storage in a temporary folder, then copied ``--copies`` times. Per format and round, in
this process and by CPU time (``time.process_time``; another process taking the core does not
inflate it as it does wall time), alternating bag by bag:

* rosbags: ``AnyReader`` deserialising every message of the topics the ``ros`` profile reads;
* agpipe: ``ingest_paths`` of the bag (hash, read with the CDR byte reader, Parquet tables);
* agpipe without the byte reader (rosbags' deserialiser inside ingest), to show its share.

The ratio is rosbags' CPU time over agpipe's: above 1 means agpipe ingests faster than rosbags
alone deserialises. The tables of both agpipe runs are checked equal.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from bench_ingest_fleet import ingest_cpu, rosbags_loop  # the same peer loop
from rosbags.convert import convert

from agpipe.logs import byte_readers

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "logs"
HUSKY = SHARED / "husky_outdoor_drive.bag"


def tables(out: Path) -> dict[str, Any]:
    (run,) = [p for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")]
    return {p.name: pq.read_table(p) for p in sorted(run.glob("*.parquet"))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--copies", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="agpipe-ros2-") as tmp:
        work = Path(tmp)
        for storage in ("sqlite3", "mcap"):
            src = work / f"husky_{storage}"
            convert([HUSKY], src, storage, 9, None, "file", None, None, [], [], [], [])
            bags = [src] + [
                Path(shutil.copytree(src, work / f"{src.name}_{i}")) for i in range(1, args.copies)
            ]
            rosbags_loop(bags[:1])  # warm: imports, typestore code generation
            ingest_cpu(bags[0], work / "warm" / storage)
            peer, ours, plain, messages = [], [], [], 0
            load0 = os.getloadavg()[0]
            for r in range(args.rounds):
                for i, bag in enumerate(bags):
                    s, n = rosbags_loop([bag])
                    peer.append(s)
                    messages += n
                    fast_out = work / "out" / f"{storage}_{r}_{i}_fast"
                    ours.append(ingest_cpu(bag, fast_out))
                    orig = byte_readers.compile_byte_reader
                    byte_readers.compile_byte_reader = lambda *a, **k: None  # type: ignore[assignment]
                    try:
                        full_out = work / "out" / f"{storage}_{r}_{i}_full"
                        plain.append(ingest_cpu(bag, full_out))
                    finally:
                        byte_readers.compile_byte_reader = orig
                    fast, full = tables(fast_out), tables(full_out)
                    assert list(fast) == list(full)
                    assert all(fast[k].equals(full[k]) for k in fast), storage
            row = {
                "storage": storage,
                "bags": len(bags) * args.rounds,
                "messages": messages,
                "rosbags_cpu_s": sum(peer),
                "agpipe_cpu_s": sum(ours),
                "agpipe_without_byte_reader_cpu_s": sum(plain),
                "ratio_vs_rosbags": sum(peer) / sum(ours),
                "ratio_without_byte_reader": sum(peer) / sum(plain),
                "median_bag_ratio": statistics.median(
                    p / o for p, o in zip(peer, ours, strict=True)
                ),
                "load": [load0, os.getloadavg()[0]],
            }
            rows.append(row)
            print(
                f"ROS2 {storage}: {row['bags']} bags, {messages} messages; CPU s: rosbags' loop "
                f"{row['rosbags_cpu_s']:.2f}, agpipe ingest {row['agpipe_cpu_s']:.2f} "
                f"({row['ratio_vs_rosbags']:.2f}x rosbags' speed per core), without the byte "
                f"reader {row['agpipe_without_byte_reader_cpu_s']:.2f} "
                f"({row['ratio_without_byte_reader']:.2f}x); tables identical; load "
                f"{load0:.1f}-{os.getloadavg()[0]:.1f}",
                flush=True,
            )
    if args.out:
        args.out.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
