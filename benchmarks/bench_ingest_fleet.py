"""Ingest of a fleet of real logs on 1 and 2 local workers and a local Dask cluster, against
rosbags' own read-and-deserialise loop, in one run (issue 12 item 5).

    .venv/bin/python benchmarks/bench_ingest_fleet.py [--copies 15] [--out FILE.json]

The fleet is ``--copies`` copies of every log in ``../shared/data/logs`` (the Husky ROS1 bag and
six PX4 ULogs: 7 x 15 = 105 logs), made in a temporary folder and deleted afterwards (copies
share content hashes; each still gets its own run id). The peer is rosbags' ``AnyReader``
deserialising every message of the topics the ``ros`` profile reads, over the fleet's copies of
the Husky bag; "per core at least rosbags' own loop" compares it with agpipe's ingest of the
same bags on one worker.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from rosbags.highlevel import AnyReader

from agpipe.logs import discover_logs, ingest_paths
from agpipe.logs.fleet import ingest_pool

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "logs"
HUSKY_TOPICS = ("/husky_velocity_controller/odom", "/imu/data", "/fix")


def make_fleet(folder: Path, copies: int) -> list[Path]:
    made = []
    for i in range(copies):
        sub = folder / f"robot{i:03d}"
        sub.mkdir(parents=True)
        for log in sorted(SHARED.iterdir()):
            if log.suffix in (".bag", ".ulg"):
                made.append(Path(shutil.copy2(log, sub / log.name)))
    return made


def rosbags_loop(bags: list[Path]) -> tuple[float, int]:
    """Seconds and messages for rosbags deserialising the profile's topics of every bag."""
    t0 = time.perf_counter()
    count = 0
    for bag in bags:
        with AnyReader([bag]) as reader:
            conns = [c for c in reader.connections if c.topic in HUSKY_TOPICS]
            for conn, _, raw in reader.messages(connections=conns):
                reader.deserialize(raw, conn.msgtype)
                count += 1
    return time.perf_counter() - t0, count


def timed_ingest(fleet: Path, out: Path, pool: object) -> tuple[float, int, int]:
    t0 = time.perf_counter()
    result = ingest_paths([fleet], out, pool=pool)  # type: ignore[arg-type]
    return time.perf_counter() - t0, len(result.runs), len(result.failures)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--copies", type=int, default=15)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="agpipe-fleet-") as tmp:
        work = Path(tmp)
        logs = make_fleet(work / "fleet", args.copies)
        bags = [p for p in logs if p.suffix == ".bag"]
        n_logs = len(discover_logs([work / "fleet"]).logs)
        size_mb = sum(p.stat().st_size for p in logs) / 1e6
        print(f"fleet: {n_logs} logs ({len(bags)} ROS1 bags), {size_mb:.0f} MB")
        results: dict[str, object] = {"logs": n_logs, "bags": len(bags), "megabytes": size_mb}
        peer_s, messages = rosbags_loop(bags)
        results["rosbags_loop_bags_s"] = peer_s
        print(f"rosbags loop over the {len(bags)} bags: {peer_s:.1f} s ({messages} messages)")
        bag_fleet = work / "bags_only"
        bag_fleet.mkdir()
        for b in bags:
            shutil.copy2(b, bag_fleet / f"{b.parent.name}.bag")
        s, n, _ = timed_ingest(bag_fleet, work / "bags_1", ingest_pool(1))
        results["ingest_bags_1_worker_s"] = s
        print(
            f"agpipe ingest of the same {n} bags on 1 worker: {s:.1f} s "
            f"({peer_s / s:.2f}x rosbags' loop)"
        )
        for label, pool in (
            ("in_process", None),
            ("1_worker", ingest_pool(1)),
            ("2_workers", ingest_pool(2)),
        ):
            s, n, failed = timed_ingest(work / "fleet", work / f"out_{label}", pool)
            results[f"fleet_{label}_s"] = s
            print(f"fleet on {label}: {s:.1f} s, {n} runs, {failed} failed")
        from distributed import Client, LocalCluster

        with (
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster,
            Client(cluster),
        ):
            s, n, failed = timed_ingest(
                work / "fleet", work / "out_dask", ingest_pool(scheduler=cluster.scheduler_address)
            )
        results["fleet_dask_2_workers_s"] = s
        print(f"fleet on a local Dask cluster (2 workers): {s:.1f} s, {n} runs, {failed} failed")
        one = float(results["fleet_1_worker_s"])  # type: ignore[arg-type]
        results["speedup_2_workers"] = one / float(results["fleet_2_workers_s"])  # type: ignore[arg-type]
        results["speedup_dask"] = one / s
        print(
            f"2 workers: {results['speedup_2_workers']:.2f}x one worker; "
            f"Dask: {results['speedup_dask']:.2f}x"
        )
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
