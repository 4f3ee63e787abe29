"""``agpipe plan-batch`` throughput and per-worker DEM reuse on a real DEM.

    .venv/bin/python benchmarks/bench_batch.py [--scenarios 50] [--workers 1 2] [--rounds 2]
        [--viewers both|on|off] [--no-mcap] [--distance-km 1 5] [--rate 10] [--resolution M]
        [--dem PATH] [--out FILE.md] [--json FILE]

``--viewers both`` (the default) runs every pool size twice per round: with the viewer files on
(the MCAP and the ``.rrd`` of every scenario, at ``--rate`` Hz) and off (``--no-mcap``: no
viewer file), so the viewer files' cost is read against planning alone in the same minute:
their share of a task, measured inside each task ((MCAP + .rrd) / task time) and against the
run without them (1 - later-task time off / on). ``--viewers on`` / ``off`` (or ``--no-mcap``)
runs one of the two.

Each pool size runs in a fresh Python process, as ``agpipe plan-batch`` does (its own fork
server, nothing imported or loaded by an earlier run), in ``--rounds`` rounds that alternate the
sizes (1, 2, 1, 2, ...), so a change in the machine's load hits both; speed-ups are per round
against the first size of the same round, and the table gives their median with the load
average (``os.getloadavg``) beside each run. The machine's own ceiling is measured in the same
run: the same pure-Python loop in one process, then in two at once (``machine 2-process
scaling``): on an idle 2-core machine about 2x; when other processes hold the cores, less,
and no pool of two workers can beat it.

Generates ``--scenarios`` start/goal pairs (seeded) on gentle cells of bigtujunga_30m.tif,
``--distance-km`` apart (default 1 to 5 km), and plans them with ``run_batch`` on a local
process pool of each ``--workers`` size into a fresh folder. Reported per pool size:

* wall time and throughput in plans per hour (pool start-up included), the steady-state plans
  per hour once every worker has finished its first task (what a long batch runs at), the
  speed-ups of both over the first pool size, the start-up (from the call to the first task
  starting on a worker: reading the CSV, hashing the inputs, starting the fork server and the
  workers) and the warm-up (to the end of the last worker's first task);
* per worker: the time of its first task (reads the DEM, derives its layers, loads the numba
  kernels from their cache) against the median of its later tasks (DEM reused);
* overhead per scenario beyond its planning: worker time outside ``plan_scenario`` (waypoints,
  MCAP), and the batch's own share after start-up ((wall - start-up) x workers - summed task
  time) / scenarios: idle workers, result records, summary rebuilds;
* mean planning, MCAP and .rrd time per scenario, the viewer files' share of the summed task
  time, the mean number of timeline samples per plan (at ``--rate``),
  and resident memory per worker after its first, middle and last task (flat when nothing
  accumulates across scenarios) and its peak.

On a shared machine the wall-clock numbers are noisy: a worker whose core is taken by another
process runs its tasks slower, which shows as later-task wall time growing while the task CPU
time stays put.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from functools import partial
from pathlib import Path

import numpy as np
from machine import machine_scaling  # benchmarks/machine.py (the script's folder)

from agpipe.batch import BatchOptions, BatchReport, ProcessPool, TaskTiming, run_batch
from agpipe.scenario import TerrainCache
from agpipe.terrain.grid import xy

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DEM = REPO.parent / "shared" / "data" / "dem" / "bigtujunga_30m.tif"


def write_scenarios(
    csv_path: Path,
    dem: Path,
    n: int,
    resolution: float | None,
    *,
    seed: int = 0,
    max_slope_deg: float = 8.0,
    distance_m: tuple[float, float] = (500.0, 2500.0),
) -> None:
    """``n`` start/goal pairs on cells with slope under ``max_slope_deg``, ``distance_m``
    apart."""
    grid = TerrainCache().grid(dem, None, resolution)
    gentle = np.argwhere(np.nan_to_num(grid.layers.slope_deg, nan=90.0) < max_slope_deg)
    rng = np.random.default_rng(seed)
    cell = grid.cell_size_m
    rows: list[dict[str, object]] = []
    while len(rows) < n:
        a, b = gentle[rng.integers(len(gentle), size=2)]
        if not distance_m[0] <= float(np.hypot(*(a - b))) * cell <= distance_m[1]:
            continue
        xs, ys = xy(grid.terrain.grid, [a[0], b[0]], [a[1], b[1]])
        rows.append(
            {
                "scenario_id": f"b{len(rows):03d}",
                "dem": str(dem),
                "start_x": xs[0],
                "start_y": ys[0],
                "goal_x": xs[1],
                "goal_y": ys[1],
                "resolution": "" if resolution is None else resolution,
            }
        )
    with csv_path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def describe(
    report: BatchReport, workers: int, wall_s: float, t0_unix: float
) -> dict[str, float | str]:
    timings = [r.timing for r in report.rows if r.timing is not None]
    by_worker: dict[str, list[TaskTiming]] = defaultdict(list)
    for t in timings:
        by_worker[t.worker].append(t)
    firsts: list[float] = []
    laters: list[float] = []
    rss_first: list[float] = []
    rss_half: list[float] = []
    rss_last: list[float] = []
    for tasks in by_worker.values():
        tasks.sort(key=lambda t: t.task_index)
        firsts.append(tasks[0].task_s)
        laters.extend(t.task_s for t in tasks[1:])
        rss_first.append(tasks[0].rss_mb)
        rss_half.append(tasks[len(tasks) // 2].rss_mb)
        rss_last.append(tasks[-1].rss_mb)
    task_sum = sum(t.task_s for t in timings)
    beyond_plan = sum(t.task_s - t.plan_s for t in timings) / len(timings)
    startup_s = min(t.started_at_s for t in timings) - t0_unix
    # Steady state: from the end of the last worker's first task to the last task's end.
    warm_at = max(tasks[0].started_at_s + tasks[0].task_s for tasks in by_worker.values())
    end_at = max(t.started_at_s + t.task_s for t in timings)
    steady = [t for t in timings if t.started_at_s >= warm_at]
    steady_s = end_at - warm_at
    batch_share = max(0.0, (wall_s - startup_s) * workers - task_sum) / len(timings)
    return {
        "workers": workers,
        "scenarios": len(timings),
        "statuses": " ".join(f"{k} {v}" for k, v in report.counts().items()),
        "wall_s": wall_s,
        "startup_s": startup_s,
        "scenarios_per_s": len(timings) / wall_s,
        "plans_per_hour": 3600.0 * len(timings) / wall_s,
        # Steady state: plans per hour once the pool is up (the start-up paid once per batch).
        "plans_per_hour_after_startup": 3600.0 * len(timings) / max(wall_s - startup_s, 1e-9),
        "warmup_s": warm_at - t0_unix,
        "steady_plans": len(steady),
        "steady_plans_per_hour": 3600.0 * len(steady) / steady_s if steady_s > 0 else float("nan"),
        "first_task_s": statistics.median(firsts),
        "later_task_ms": 1000.0 * statistics.median(laters) if laters else float("nan"),
        "later_task_mean_ms": 1000.0 * statistics.fmean(laters) if laters else float("nan"),
        "plan_mean_ms": 1000.0 * statistics.fmean(t.plan_s for t in timings),
        "mcap_mean_ms": 1000.0 * statistics.fmean(t.mcap_s for t in timings),
        "rrd_mean_ms": 1000.0 * statistics.fmean(t.rrd_s for t in timings),
        "viewer_share": sum(t.mcap_s + t.rrd_s for t in timings) / task_sum,
        "worker_overhead_ms": 1000.0 * beyond_plan,
        "batch_overhead_ms": 1000.0 * batch_share,
        "cpu_mean_ms": 1000.0 * statistics.fmean(t.cpu_s for t in timings),
        "rss_first_mb": max(rss_first),
        "rss_half_mb": max(rss_half),
        "rss_last_mb": max(rss_last),
        "peak_rss_mb": max(t.peak_rss_mb for t in timings),
        "dem_loads": sum(t.loaded_terrain for t in timings),
        "worker_processes": len(by_worker),
        "task_cpu_sum_s": sum(t.cpu_s for t in timings),
    }


def run_child(args: argparse.Namespace) -> int:
    """One batch on a pool of ``--child`` workers (in this fresh process); JSON to ``--json``."""
    options = BatchOptions(
        write_mcap=not args.no_mcap, write_rrd=not args.no_mcap, rate_hz=args.rate
    )
    load = os.getloadavg()[0]
    t0_unix = time.time()
    t0 = time.perf_counter()
    report = run_batch(args.csv, args.outdir, partial(ProcessPool, args.child), options)
    row = describe(report, args.child, time.perf_counter() - t0, t0_unix)
    row["load_before"] = load
    row["load_after"] = os.getloadavg()[0]
    row["viewers"] = "off" if args.no_mcap else "on"
    row["samples_mean"] = _mean_samples(args.outdir, args.rate)
    args.json.write_text(json.dumps(row))
    return 0


def _mean_samples(out_dir: Path, rate_hz: float) -> float:
    """Mean timeline samples per planned scenario at ``rate_hz`` (from the summary's
    durations)."""
    import pyarrow.parquet as pq

    durations = [
        float(d)
        for d in pq.read_table(out_dir / "summary.parquet", columns=["duration_s"])
        .column("duration_s")
        .to_pylist()
        if d is not None and math.isfinite(float(d))
    ]
    return statistics.fmean(d * rate_hz + 1 for d in durations) if durations else float("nan")


def run_fresh(
    workers: int, csv_path: Path, out_dir: Path, no_mcap: bool, tmp: Path, rate_hz: float
) -> dict[str, float | str]:
    """:func:`run_child` in a fresh Python process."""
    result = tmp / f"result_{workers}.json"
    cmd = [sys.executable, __file__, "--child", str(workers), "--csv", str(csv_path)]
    cmd += ["--outdir", str(out_dir), "--json", str(result), "--rate", repr(rate_hz)]
    cmd += ["--no-mcap"] if no_mcap else []
    subprocess.run(cmd, check=True)
    row: dict[str, float | str] = json.loads(result.read_text())
    return row


def _table(runs: list[dict[str, float | str]]) -> list[str]:
    lines = [
        "| workers | viewer files | statuses | load avg | wall s | start-up s | warm-up s "
        "| plans/h | speed-up | steady plans/h | steady speed-up | first task s "
        "| later task ms median / mean | plan ms mean | MCAP ms mean | .rrd ms mean "
        "| viewer share | samples/plan | worker ovh ms | batch ovh ms | task CPU ms mean "
        "| RSS MiB after first / middle / last task, peak | DEM loads |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---"
        "|---|---|",
    ]
    for r in sorted(runs, key=lambda r: (r["workers"], r["viewers"], r["round"])):
        lines.append(
            f"| {r['workers']} | {r['viewers']} | {r['statuses']} | "
            f"{r['load_before']:.1f}-{r['load_after']:.1f} | {r['wall_s']:.2f} | "
            f"{r['startup_s']:.2f} | {r['warmup_s']:.2f} | {r['plans_per_hour']:.0f} | "
            f"{r['speedup']:.2f}x | {r['steady_plans_per_hour']:.0f} | "
            f"{r['steady_speedup']:.2f}x | "
            f"{r['first_task_s']:.3f} | {r['later_task_ms']:.0f} / {r['later_task_mean_ms']:.0f} | "
            f"{r['plan_mean_ms']:.1f} | {r['mcap_mean_ms']:.1f} | {r['rrd_mean_ms']:.1f} | "
            f"{100 * float(r['viewer_share']):.1f}% | {r['samples_mean']:.0f} | "
            f"{r['worker_overhead_ms']:.1f} | {r['batch_overhead_ms']:.1f} | "
            f"{r['cpu_mean_ms']:.0f} | "
            f"{r['rss_first_mb']:.0f} / {r['rss_half_mb']:.0f} / {r['rss_last_mb']:.0f}, "
            f"{r['peak_rss_mb']:.0f} | "
            f"{r['dem_loads']} in {r['worker_processes']} workers |"
        )
    return lines


def _viewer_lines(runs: list[dict[str, float | str]], workers: list[int]) -> list[str]:
    """Per pool size and round with both modes: the viewer files' share of a task inside the
    run with them, and against the run without them (later-task means)."""
    lines = []
    for w in workers:
        for rnd in sorted({int(r["round"]) for r in runs}):
            on = [
                r for r in runs if r["workers"] == w and r["round"] == rnd and r["viewers"] == "on"
            ]
            off = [
                r for r in runs if r["workers"] == w and r["round"] == rnd and r["viewers"] == "off"
            ]
            if not (on and off):
                continue
            a, b = on[0], off[0]
            against = 1.0 - float(b["later_task_mean_ms"]) / float(a["later_task_mean_ms"])
            lines.append(
                f"{w} worker(s), round {rnd}: viewer files (MCAP + .rrd) "
                f"{100 * float(a['viewer_share']):.1f}% of a task measured inside it, "
                f"{100 * against:.1f}% against the run without them "
                f"(later task {float(a['later_task_mean_ms']):.0f} vs "
                f"{float(b['later_task_mean_ms']):.0f} ms mean); steady "
                f"{float(a['steady_plans_per_hour']):.0f} vs "
                f"{float(b['steady_plans_per_hour']):.0f} plans/h"
            )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", type=int, default=50)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--rounds", type=int, default=2, help="alternating runs of each size")
    parser.add_argument("--dem", type=Path, default=DEFAULT_DEM)
    parser.add_argument("--resolution", type=float, default=None, help="resample to M metres")
    parser.add_argument(
        "--distance-km", type=float, nargs=2, default=[1.0, 5.0], help="start-goal distances"
    )
    parser.add_argument("--rate", type=float, default=10.0, help="viewer playback rate (Hz)")
    parser.add_argument("--viewers", choices=["both", "on", "off"], default="both")
    parser.add_argument("--no-mcap", action="store_true", help="same as --viewers off")
    parser.add_argument("--out", type=Path, default=None, help="also write the table here")
    parser.add_argument("--json", type=Path, default=None, help="also write every run here")
    parser.add_argument("--child", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--csv", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--outdir", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return run_child(args)
    if not args.dem.is_file():
        print(f"skipped: {args.dem} is absent", file=sys.stderr)
        return 0
    modes = {"both": ["on", "off"], "on": ["on"], "off": ["off"]}[
        "off" if args.no_mcap else args.viewers
    ]
    runs: list[dict[str, float | str]] = []
    ceilings: list[float] = []
    distance_m = (1000.0 * args.distance_km[0], 1000.0 * args.distance_km[1])
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        csv_path = Path(tmp) / "scenarios.csv"
        write_scenarios(csv_path, args.dem, args.scenarios, args.resolution, distance_m=distance_m)
        for rnd in range(args.rounds):
            ceilings.append(machine_scaling())
            for mode in modes:
                for workers in args.workers:
                    out_dir = Path(tmp) / f"out_{rnd}_{mode}_{workers}"
                    row = run_fresh(workers, csv_path, out_dir, mode == "off", Path(tmp), args.rate)
                    row["round"] = rnd
                    runs.append(row)
    base_workers = args.workers[0]
    for r in runs:
        base = next(
            b
            for b in runs
            if b["round"] == r["round"] and b["viewers"] == r["viewers"]
            and b["workers"] == base_workers
        )  # fmt: skip
        r["speedup"] = float(r["plans_per_hour"]) / float(base["plans_per_hour"])
        r["steady_speedup"] = float(r["steady_plans_per_hour"]) / float(
            base["steady_plans_per_hour"]
        )
    ceiling = statistics.median(ceilings)
    lo, hi = args.distance_km
    lines = [
        f"plan-batch on {args.dem.name}"
        + (f" resampled to {args.resolution} m" if args.resolution else "")
        + f", {args.scenarios} scenarios {lo:g}-{hi:g} km apart, viewer files (MCAP and .rrd "
        f"at {args.rate:g} Hz) {' and '.join(modes)}, "
        f"{args.rounds} alternating rounds, each run in a fresh process; machine 2-process "
        f"scaling in the same run {ceiling:.2f}x (" + ", ".join(f"{c:.2f}" for c in ceilings) + ")",
        "",
        *_table(runs),
        "",
        *_viewer_lines(runs, args.workers),
    ]
    for mode in modes:
        for workers in args.workers[1:]:
            mine = [r for r in runs if r["workers"] == workers and r["viewers"] == mode]
            lines.append(
                f"\n{workers} workers over {base_workers}, viewer files {mode}, median of "
                f"{len(mine)} rounds: "
                f"{statistics.median(float(r['speedup']) for r in mine):.2f}x plans/h, "
                f"{statistics.median(float(r['steady_speedup']) for r in mine):.2f}x steady "
                f"(machine 2-process scaling {ceiling:.2f}x"
                + ("" if ceiling >= 1.8 else ": below 1.8x, the machine was busy")
                + ")"
            )
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    if args.json is not None:
        args.json.write_text(json.dumps({"runs": runs, "machine_scaling": ceilings}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
