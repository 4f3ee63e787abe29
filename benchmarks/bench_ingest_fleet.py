"""Ingest of a fleet of real logs on 1 and 2 local workers and a local Dask cluster, against
rosbags' own read-and-deserialise loop, in one run (issue 12 item 5).

    .venv/bin/python benchmarks/bench_ingest_fleet.py [--copies 15] [--rounds 1] [--out FILE.json]

The fleet is ``--copies`` copies of every log in ``../shared/data/logs`` (the Husky ROS1 bag and
six PX4 ULogs: 7 x 15 = 105 logs), made in a temporary folder and deleted afterwards (copies
share content hashes; each still gets its own run id). The peer is rosbags' ``AnyReader``
deserialising every message of the topics the ``ros`` profile reads, over the fleet's copies of
the Husky bag; "per core at least rosbags' own loop" compares it with agpipe's ingest of the
same bags in the same process, alternating bag by bag, by CPU time (``time.process_time``, which
another process taking the core does not inflate as it does wall time); ingest also hashes each
file and writes its Parquet tables.

The fleet is then ingested in a fresh Python process per configuration (as ``agpipe ingest``
runs: its own fork server or Dask cluster, nothing loaded by an earlier run): in that process,
on 1 and 2 local workers and on a local Dask cluster of 2 single-threaded workers, in
``--rounds`` alternating rounds. Beside each run: the load average, and the machine's own
2-process scaling measured just before (the same pure-Python loop in one process, then in two
at once: 2.0 on two idle cores; no pool of two can beat it).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from machine import machine_scaling  # benchmarks/machine.py (the script's folder)
from rosbags.highlevel import AnyReader

from agpipe.logs import discover_logs, ingest_paths
from agpipe.logs.parallel import ingest_pool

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
    """CPU seconds and messages for rosbags deserialising the profile's topics of every bag."""
    t0 = time.process_time()
    count = 0
    for bag in bags:
        with AnyReader([bag]) as reader:
            conns = [c for c in reader.connections if c.topic in HUSKY_TOPICS]
            for conn, _, raw in reader.messages(connections=conns):
                reader.deserialize(raw, conn.msgtype)
                count += 1
    return time.process_time() - t0, count


def ingest_cpu(bag: Path, out: Path) -> float:
    """CPU seconds of ``agpipe ingest`` of one bag in this process (hash, read, Parquet)."""
    t0 = time.process_time()
    result = ingest_paths([bag], out)
    assert len(result.runs) == 1, result.failures
    return time.process_time() - t0


def run_child(config: str, fleet: Path, out: Path, result: Path) -> None:
    """Ingest ``fleet`` into ``out`` on ``config`` (in this fresh process); JSON to ``result``."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    if config == "dask":
        from distributed import Client, LocalCluster

        with (
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True) as cluster,
            Client(cluster),
        ):
            done = ingest_paths([fleet], out, pool=ingest_pool(scheduler=cluster.scheduler_address))
    else:
        pool = None if config == "in_process" else ingest_pool(int(config))
        done = ingest_paths([fleet], out, pool=pool)
    row = {
        "config": config,
        "wall_s": time.perf_counter() - t0,
        "runs": len(done.runs),
        "failed": len(done.failures),
        "load_before": load,
        "load_after": os.getloadavg()[0],
    }
    result.write_text(json.dumps(row))


def fresh(config: str, fleet: Path, out: Path, tmp: Path) -> dict[str, Any]:
    result = tmp / f"result_{config}.json"
    cmd = [sys.executable, __file__, "--child", config, "--fleet", str(fleet)]
    subprocess.run([*cmd, "--outdir", str(out), "--result", str(result)], check=True)
    row: dict[str, Any] = json.loads(result.read_text())
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--copies", type=int, default=15)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--fleet", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--outdir", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--result", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        run_child(args.child, args.fleet, args.outdir, args.result)
        return
    with tempfile.TemporaryDirectory(prefix="agpipe-fleet-") as tmp:
        work = Path(tmp)
        logs = make_fleet(work / "fleet", args.copies)
        bags = [p for p in logs if p.suffix == ".bag"]
        n_logs = len(discover_logs([work / "fleet"]).logs)
        size_mb = sum(p.stat().st_size for p in logs) / 1e6
        print(f"fleet: {n_logs} logs ({len(bags)} ROS1 bags), {size_mb:.0f} MB", flush=True)
        results: dict[str, Any] = {"logs": n_logs, "bags": len(bags), "megabytes": size_mb}
        # Per core, side by side: bag by bag, rosbags' loop then agpipe's ingest.
        load = os.getloadavg()[0]
        rosbags_loop(bags[:1])  # both warm: imports, typestore code generation
        ingest_cpu(bags[0], work / "warm")
        peer_s = ours_s = 0.0
        messages = 0
        for i, bag in enumerate(bags):
            s, n = rosbags_loop([bag])
            peer_s += s
            messages += n
            ours_s += ingest_cpu(bag, work / f"bag_{i}")
        results.update(
            rosbags_loop_cpu_s=peer_s,
            ingest_cpu_s=ours_s,
            messages=messages,
            per_core_ratio=peer_s / ours_s,
            per_core_load=(load, os.getloadavg()[0]),
        )
        print(
            f"{len(bags)} bags, {messages} messages, CPU time in this process: rosbags' loop "
            f"{peer_s:.1f} s, agpipe ingest {ours_s:.1f} s: {peer_s / ours_s:.2f}x rosbags' "
            f"speed per core (load {load:.1f}-{os.getloadavg()[0]:.1f})",
            flush=True,
        )
        runs: list[dict[str, Any]] = []
        for rnd in range(args.rounds):
            ceiling = machine_scaling()
            for config in ("1", "2", "dask", "in_process"):
                row = fresh(config, work / "fleet", work / f"out_{rnd}_{config}", work)
                row.update(round=rnd, machine_scaling=ceiling)
                runs.append(row)
                print(
                    f"round {rnd} fleet on {config}: {row['wall_s']:.1f} s, {row['runs']} runs, "
                    f"{row['failed']} failed (load {row['load_before']:.1f}-"
                    f"{row['load_after']:.1f}, machine 2-process scaling {ceiling:.2f}x)",
                    flush=True,
                )
        results["fleet_runs"] = runs

        def median_wall(config: str) -> float:
            return statistics.median(r["wall_s"] for r in runs if r["config"] == config)

        one = median_wall("1")
        for config in ("in_process", "1", "2", "dask"):
            results[f"fleet_{config}_s"] = median_wall(config)
        results["speedup_2_workers"] = statistics.median(
            next(o["wall_s"] for o in runs if o["round"] == r["round"] and o["config"] == "1")
            / r["wall_s"]
            for r in runs
            if r["config"] == "2"
        )
        results["speedup_dask"] = one / median_wall("dask")
        results["machine_scaling"] = statistics.median(r["machine_scaling"] for r in runs)
        print(
            f"2 workers: {results['speedup_2_workers']:.2f}x one worker; "
            f"Dask: {results['speedup_dask']:.2f}x; machine 2-process scaling "
            f"{results['machine_scaling']:.2f}x"
        )
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
