"""Writing one long plan's viewer files: the MCAP (each chunk compression) and the ``.rrd``.

    .venv/bin/python benchmarks/bench_viewer_files.py [--minutes 60] [--rate 10] [--repeats 7]
        [--dem PATH] [--out FILE.md]

A plan of ``--minutes`` (default one hour) on bigtujunga_30m.tif: a waypoint every 30 s on a
winding line across the DEM's middle at the terrain's height, the middle sixth flown 40 m up.
Its timeline at ``--rate`` Hz is what ``plan-batch`` writes: 36,001 samples for an hour at
10 Hz, seven per-sample topics in the MCAP. The terrain messages are built once beforehand, as
a batch worker builds them once per DEM (``TerrainScene``, ``TerrainMeshes``), and the drawn
path both files share (``plan_view``) is timed on its own.

Reported per step: wall time (median and best of ``--repeats``), CPU time of the process (all
threads; median) and the file size, with the load average before and after. The must-show of
issue 21 is the MCAP row with the default compression: at most 0.2 s.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np

from agpipe.outputs import foxglove as fx
from agpipe.outputs import rerun as rrw
from agpipe.outputs._mcap import ChunkCompression
from agpipe.outputs._scene import MapFrame, plan_view
from agpipe.planning.graph import PlanningGrid
from agpipe.scenario import TerrainCache
from agpipe.terrain.grid import xy
from agpipe.types import Plan, PlanStatus, Waypoints

REPO = Path(__file__).resolve().parents[1]
DEFAULT_DEM = REPO.parent / "shared" / "data" / "dem" / "bigtujunga_30m.tif"


def long_plan(dem: Path, minutes: float) -> tuple[Plan, PlanningGrid]:
    """A ``minutes``-long plan across ``dem`` and the planning grid it lies on."""
    grid = TerrainCache().grid(dem, None, None)
    rows, cols = grid.terrain.grid.shape
    n = max(2, round(minutes * 2) + 1)
    col = np.linspace(0.1 * cols, 0.9 * cols, n)
    row = rows / 2 + 0.2 * rows * np.sin(np.linspace(0.0, 6.0, n))
    x, y = xy(grid.terrain.grid, np.round(row).astype(int), np.round(col).astype(int))
    ground = grid.terrain.elevation_m[np.round(row).astype(int), np.round(col).astype(int)]
    ground = np.nan_to_num(ground, nan=float(np.nanmedian(grid.terrain.elevation_m)))
    fly = np.zeros(n, dtype=bool)
    fly[5 * n // 12 : 7 * n // 12] = True
    t = np.arange(n, dtype=np.float64) * 30.0
    e = np.arange(n) * 1000.0 * np.where(fly, 4.0, 1.0).cumsum() / np.arange(1, n + 1)
    wp = Waypoints(
        x=np.asarray(x, np.float64), y=np.asarray(y, np.float64), z=ground + 40.0 * fly,
        fly=fly, t_s=t, energy_j=e, soc=1.0 - e / 1e8,
        row=np.round(row).astype(np.int64), col=np.round(col).astype(np.int64),
        level=np.where(fly, 1, -1),
    )  # fmt: skip
    plan = Plan(PlanStatus.OK, "hybrid", waypoints=wp, energy_j=float(e[-1]), duration_s=t[-1])
    return plan, grid


def timed(step: Callable[[], object], repeats: int) -> tuple[list[float], list[float]]:
    walls, cpus = [], []
    step()  # warm: first calls import and initialise the SDKs
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        step()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return walls, cpus


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--dem", type=Path, default=DEFAULT_DEM)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if not args.dem.is_file():
        print(f"skipped: {args.dem} is absent", file=sys.stderr)
        return 0
    plan, grid = long_plan(args.dem, args.minutes)
    terrain, layers = grid.terrain, grid.layers
    scene = fx.build_terrain_scene(terrain, layers)
    meshes = rrw.build_terrain_meshes(terrain, frame=MapFrame.of_grid(terrain.grid), layers=layers)
    view = plan_view(plan, terrain.grid, args.rate)
    assert view is not None
    samples = len(view.drawn.path)
    load_before = os.getloadavg()
    rows: list[tuple[str, list[float], list[float], float]] = []
    with tempfile.TemporaryDirectory(prefix="bench_viewer_files_") as tmp:
        out = Path(tmp)
        mcap_writer = partial(
            fx.write_plan_mcap, scenario_id="long", plan=plan, terrain=terrain, layers=layers
        )
        rrd_writer = partial(
            rrw.write_plan_rrd, scenario_id="long", plan=plan, terrain=terrain, layers=layers
        )
        walls, cpus = timed(lambda: plan_view(plan, terrain.grid, args.rate), args.repeats)
        rows.append(("drawn path both files share (plan_view)", walls, cpus, float("nan")))
        for label, compression in (
            ("MCAP, compression by size (default)", None),
            ("MCAP, zstd", ChunkCompression.ZSTD),
            ("MCAP, lz4", ChunkCompression.LZ4),
            ("MCAP, none", ChunkCompression.NONE),
        ):
            path = out / f"{label.split(',')[1].strip()}.mcap"

            def write_mcap(
                path: Path = path, compression: ChunkCompression | None = compression
            ) -> None:
                mcap_writer(
                    path, scene=scene, rate_hz=args.rate, compression=compression,
                    view=view,
                )  # fmt: skip

            walls, cpus = timed(write_mcap, args.repeats)
            rows.append((label, walls, cpus, path.stat().st_size / 1e6))
        rrd = out / "long.rrd"
        walls, cpus = timed(
            lambda: rrd_writer(rrd, rate_hz=args.rate, view=view, meshes=meshes),
            args.repeats,
        )
        rows.append((".rrd", walls, cpus, rrd.stat().st_size / 1e6))
    load_after = os.getloadavg()
    lines = [
        f"One {args.minutes:g}-minute plan on {args.dem.name} at {args.rate:g} Hz: {samples} "
        f"samples; {args.repeats} repeats after a warm-up; load average "
        f"{load_before[0]:.1f} before, {load_after[0]:.1f} after",
        "",
        "| step | wall s median (best) | CPU s median | file MB |",
        "|---|---|---|---|",
    ]
    for label, walls, cpus, mb in rows:
        size = "" if mb != mb else f"{mb:.2f}"
        lines.append(
            f"| {label} | {statistics.median(walls):.3f} ({min(walls):.3f}) | "
            f"{statistics.median(cpus):.3f} | {size} |"
        )
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
