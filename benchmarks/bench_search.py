"""Search-kernel benchmarks against named peers, on the same costs, in one run.

    .venv/bin/python benchmarks/bench_search.py [--quick] [--pairs 50] [--out FILE.md]

1. 2D: agpipe's ground A* (and its Dijkstra mode) against scikit-image's ``MCP_Geometric`` and
   scipy's ``csgraph.dijkstra`` on a 1000x1000 grid with MCP semantics (edge cost = mean of the
   two cell costs x step length), corner to corner.
2. 2D unit cost: against pyastar2d's C++ A* on its own problem (cost of entering a cell = its
   weight, 8-connected, Chebyshev heuristic), 1000x1000 with 20% random obstacles.
3. 3D: agpipe's 26-connected grid search against scikit-image's 3D ``MCP_Geometric`` on a 5 M
   voxel grid (the planners' layered kernel beside it).
4. Real DEM: ``hybrid`` and ``optimal`` on bigtujunga_30m.tif over random start/goal pairs:
   planning time and the energy ratio hybrid/optimal.
5. CLI: wall time of a warm ``agpipe plan`` minus its in-process planning time.

Timings are the best of ``--repeat`` runs after one warm-up (numba compiled). Kernel ratios
are of CPU time (``time.process_time``: every kernel and peer here is single-threaded code in
this process), so time spent waiting for a core on a shared machine does not count; wall times
are reported beside them. Read the ratios, not the absolute numbers.

``ours`` in sections 1-3 is :func:`agpipe.planning.cost_search.cost_search` (per-cell costs,
edges on the fly, a bucket queue; 8-connected in 2D, 26-connected in 3D), timed with its scan of
the costs; the kernels the energy planners run are timed beside it: the drive-edge-table kernel
(:func:`agpipe.planning.kernels.ground_search_ws`, ``*_table`` keys) in 2D and the layered
ground + flight-levels kernel (``t_layered_s``) in 3D.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyastar2d
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from agpipe.config import RobotParams
from agpipe.planning import kernels as K
from agpipe.planning.cost_search import COST_ENTER, COST_MEAN_LENGTH, cost_search
from agpipe.planning.edges import generic_edge_table
from agpipe.planning.graph import (
    Workspace,
    generic_flight_params,
    generic_ground_params,
    prepare,
)
from agpipe.planning.planners import plan_path
from agpipe.planning.reference import table_to_csr
from agpipe.terrain.dem import load_dem

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"


WALL: dict[str, float] = {}  # best wall time of the last best_of call per label


def best_of(fn: Callable[[], Any], repeat: int, label: str = "") -> tuple[float, Any]:
    """Best CPU time of ``repeat`` runs after a warm-up (and the best wall time in WALL)."""
    fn()
    best = float("inf")
    wall = float("inf")
    out: Any = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        c0 = time.process_time()
        out = fn()
        best = min(best, time.process_time() - c0)
        wall = min(wall, time.perf_counter() - t0)
    WALL[label] = wall
    return best, out


def _table_kernel(
    table: np.ndarray, n: int, gp: np.ndarray, ws: Workspace, goal: int
) -> Callable[[], Any]:
    landable = np.zeros(n * n, dtype=np.uint8)

    def run() -> Any:
        out = K.ground_search_ws(
            table, landable, n, n, 0, goal, gp, -1, 0.0, 10**12,
            ws.buffers, ws.next_gen(),
        )  # fmt: skip
        return float(ws.g[goal]), out[3]

    return run


def _cost_kernel(
    cost: np.ndarray, goal: tuple[int, ...], mode: int, heuristic: bool, ws: Workspace
) -> Callable[[], Any]:
    """agpipe's per-cell-cost search from the first cell to ``goal`` (its bounds scan included)."""
    start = (0,) * cost.ndim
    flat_goal = int(np.ravel_multi_index(goal, cost.shape))

    def run() -> Any:
        found, exp = cost_search(
            cost, start, goal, mode, ws.g, ws.parent, ws.stamp, ws.next_gen(), heuristic=heuristic
        )
        return float(ws.g[flat_goal]) if found else float("inf"), exp

    return run


def bench_2d(n: int, repeat: int, contrast: float) -> dict[str, Any]:
    """Cell costs in [1, 1 + contrast] from smoothed noise; corner to corner."""
    rng = np.random.default_rng(0)
    field = ndimage.gaussian_filter(rng.random((n, n)), 8)
    cost = 1.0 + (field - field.min()) / (field.max() - field.min()) * contrast
    start, goal = 0, n * n - 1
    t_table, table = best_of(lambda: generic_edge_table(np.ones((n, n), bool), cost), 1)
    ws = Workspace(n * n)
    hmin = float(cost.min())
    corner = (n - 1, n - 1)
    t_astar, (cost_astar, exp_astar) = best_of(
        _cost_kernel(cost, corner, COST_MEAN_LENGTH, True, ws), repeat, "astar"
    )
    t_dij, (cost_dij, exp_dij) = best_of(
        _cost_kernel(cost, corner, COST_MEAN_LENGTH, False, ws), repeat, "dijkstra"
    )
    t_tab, (cost_tab, _) = best_of(
        _table_kernel(table, n, generic_ground_params(K.H_OCTILE, hmin), ws, goal), repeat, "table"
    )

    def mcp() -> float:
        m = MCP_Geometric(cost, fully_connected=True)
        costs, _ = m.find_costs([(0, 0)], [(n - 1, n - 1)])
        return float(costs[n - 1, n - 1])

    t_mcp, c_mcp = best_of(mcp, repeat, "mcp")
    matrix = table_to_csr(table, n * n, n)
    t_sp, c_sp = best_of(
        lambda: float(dijkstra(matrix, indices=start)[goal]), max(1, repeat // 2), "scipy"
    )
    return {
        "grid": f"{n}x{n}, cell cost 1..{1 + contrast:g}",
        "cost_astar": cost_astar,
        "cost_dijkstra": cost_dij,
        "cost_astar_table": cost_tab,
        "cost_mcp": c_mcp,
        "cost_scipy": c_sp,
        "t_edge_table_s": t_table,
        "t_astar_s": t_astar,
        "t_dijkstra_s": t_dij,
        "t_astar_table_s": t_tab,
        "t_mcp_s": t_mcp,
        "t_scipy_s": t_sp,
        "wall_astar_s": WALL["astar"],
        "wall_mcp_s": WALL["mcp"],
        "wall_scipy_s": WALL["scipy"],
        "expansions_astar": int(exp_astar),
        "expansions_dijkstra": int(exp_dij),
        "mcp_over_astar": t_mcp / t_astar,
        "mcp_over_dijkstra": t_mcp / t_dij,
        "mcp_over_astar_table": t_mcp / t_tab,
        "scipy_over_astar": t_sp / t_astar,
        "scipy_over_astar_table": t_sp / t_tab,
    }


def bench_unit(n: int, repeat: int) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    blocked = rng.random((n, n)) < 0.2
    blocked[0, 0] = blocked[n - 1, n - 1] = False
    weights = np.where(blocked, np.inf, 1.0).astype(np.float32)
    table = generic_edge_table(~blocked, None, mean_cost_times_length=False)
    goal = n * n - 1
    ws = Workspace(n * n)
    t_ours, (cost_ours, exp_ours) = best_of(
        _cost_kernel(weights, (n - 1, n - 1), COST_ENTER, True, ws), repeat, "ours"
    )
    t_tab, (cost_tab, _) = best_of(
        _table_kernel(table, n, generic_ground_params(K.H_CHEBYSHEV, 1.0), ws, goal),
        repeat,
        "table",
    )
    t_py, path = best_of(
        lambda: pyastar2d.astar_path(weights, (0, 0), (n - 1, n - 1), allow_diagonal=True),
        repeat,
        "pyastar2d",
    )
    return {
        "grid": f"{n}x{n}, 20% obstacles",
        "cost_ours": cost_ours,
        "cost_ours_table": cost_tab,
        "cost_pyastar2d": float(len(path) - 1),
        "expansions_ours": int(exp_ours),
        "t_ours_s": t_ours,
        "t_ours_table_s": t_tab,
        "t_pyastar2d_s": t_py,
        "wall_ours_s": WALL["ours"],
        "wall_pyastar2d_s": WALL["pyastar2d"],
        "ours_over_pyastar2d": t_ours / t_py,
        "ours_table_over_pyastar2d": t_tab / t_py,
    }


def bench_3d(shape: tuple[int, int, int], repeat: int) -> dict[str, Any]:
    rows, cols, levels = shape
    rng = np.random.default_rng(2)
    field = ndimage.gaussian_filter(rng.random(shape), 3)
    cost = 1.0 + (field - field.min()) / (field.max() - field.min()) * 4.0
    n = rows * cols
    gp = generic_ground_params(K.H_OCTILE, 0.0)
    fp = generic_flight_params(float(cost.min()))
    zeros = np.zeros(n, dtype=np.uint8)
    no_drive = np.full(n * 8, np.nan)
    flat_cost = cost.ravel()
    start = n + 0 * levels + 0
    goal_cell = (rows - 1, cols - 1, levels - 1)
    goal = n + ((rows - 1) * cols + cols - 1) * levels + levels - 1

    ws = Workspace(n * (levels + 1))
    t_ours, (cost_ours, exp_ours) = best_of(
        _cost_kernel(cost, goal_cell, COST_MEAN_LENGTH, True, ws), repeat, "ours3d"
    )

    def layered() -> Any:
        out = K.layered_search_ws(
            no_drive,
            np.zeros(n),
            np.zeros(n),
            zeros,
            zeros,
            flat_cost,
            rows,
            cols,
            levels,
            start,
            goal,
            gp,
            fp,
            10**12,
            ws.buffers,
            ws.next_gen(),
        )
        return float(ws.g[goal]), out[2]

    # The planners' layered kernel (ground + flight levels, energy terms) on the same voxels,
    # once: it is the flight search of the energy planners, not a generic 3D grid search.
    t_layered, (cost_layered, _) = best_of(layered, 1, "layered3d")

    def mcp() -> float:
        m = MCP_Geometric(cost, fully_connected=True)
        costs, _ = m.find_costs([(0, 0, 0)], [goal_cell])
        return float(costs[goal_cell])

    t_mcp, c_mcp = best_of(mcp, repeat, "mcp3d")
    return {
        "grid": f"{rows}x{cols}x{levels} = {rows * cols * levels / 1e6:.1f} M voxels",
        "cost_ours": cost_ours,
        "cost_layered": cost_layered,
        "cost_mcp": c_mcp,
        "expansions_ours": int(exp_ours),
        "t_ours_s": t_ours,
        "t_layered_s": t_layered,
        "t_mcp_s": t_mcp,
        "wall_ours_s": WALL["ours3d"],
        "wall_mcp_s": WALL["mcp3d"],
        "mcp_over_ours": t_mcp / t_ours,
        "mcp_over_layered": t_mcp / t_layered,
    }


def bench_dem(pairs: int, seed: int = 0) -> dict[str, Any]:
    dem = SHARED / "dem" / "bigtujunga_30m.tif"
    if not dem.exists():
        return {"skipped": f"{dem} absent"}
    robot = RobotParams()
    # The paper's counter fires on rugged ground long before it is impassable; a larger
    # threshold shows how much of hybrid's gap to optimal is that one parameter.
    tuned = robot.with_overrides("planner", takeoff_threshold=64)
    grid = prepare(load_dem(dem))
    landable = np.flatnonzero(grid.landable(robot))
    rng = np.random.default_rng(seed)
    rows: list[dict[str, Any]] = []
    plan_path(grid, divmod(int(landable[0]), grid.cols), divmod(int(landable[1]), grid.cols), robot)
    while len(rows) < pairs:
        a, b = (int(v) for v in rng.choice(landable, 2))
        s, g = divmod(a, grid.cols), divmod(b, grid.cols)
        dist = float(np.hypot(s[0] - g[0], s[1] - g[1]) * grid.cell_size_m)
        if not 1000.0 <= dist <= 5000.0:
            continue
        h = plan_path(grid, s, g, robot, "hybrid")
        o = plan_path(grid, s, g, robot, "optimal")
        ht = plan_path(grid, s, g, tuned, "hybrid")
        rows.append(
            {
                "distance_m": dist,
                "hybrid_status": h.status.value,
                "hybrid_reason": h.reason,
                "optimal_status": o.status.value,
                "hybrid_s": h.plan_time_s,
                "optimal_s": o.plan_time_s,
                "hybrid_kj": h.energy_j / 1e3,
                "optimal_kj": o.energy_j / 1e3,
                "hybrid_switches": h.n_switches,
                "optimal_switches": o.n_switches,
                "tuned_status": ht.status.value,
                "tuned_kj": ht.energy_j / 1e3,
            }
        )
    both = [r for r in rows if r["hybrid_status"] == "ok" and r["optimal_status"] == "ok"]
    ratios = np.array([r["hybrid_kj"] / r["optimal_kj"] for r in both])
    tuned_both = [r for r in rows if r["tuned_status"] == "ok" and r["optimal_status"] == "ok"]
    tuned_ratios = np.array([r["tuned_kj"] / r["optimal_kj"] for r in tuned_both])
    return {
        "pairs": len(rows),
        "hybrid_ok": sum(r["hybrid_status"] == "ok" for r in rows),
        "optimal_ok": sum(r["optimal_status"] == "ok" for r in rows),
        "hybrid_infeasible_soc": sum("SOC" in r["hybrid_reason"] for r in rows),
        "hybrid_infeasible_switch_cap": sum("switch cap" in r["hybrid_reason"] for r in rows),
        "hybrid_time_median_s": float(np.median([r["hybrid_s"] for r in rows])),
        "optimal_time_median_s": float(np.median([r["optimal_s"] for r in rows])),
        "optimal_time_max_s": float(np.max([r["optimal_s"] for r in rows])),
        "ratio_median": float(np.median(ratios)) if len(ratios) else float("nan"),
        "ratio_worst": float(np.max(ratios)) if len(ratios) else float("nan"),
        "ratio_p90": float(np.percentile(ratios, 90)) if len(ratios) else float("nan"),
        "ratio_equal_share": float(np.mean(ratios < 1 + 1e-9)) if len(ratios) else float("nan"),
        "threshold64_ok": len(tuned_both),
        "threshold64_ratio_median": float(np.median(tuned_ratios))
        if len(tuned_ratios)
        else float("nan"),
        "threshold64_ratio_worst": float(np.max(tuned_ratios))
        if len(tuned_ratios)
        else float("nan"),
        "rows": rows,
    }


def bench_cli() -> dict[str, Any]:
    dem = SHARED / "dem" / "south_glacier_20m.tif"
    if not dem.exists():
        return {"skipped": f"{dem} absent"}
    exe = str(Path(sys.executable).with_name("agpipe"))
    with tempfile.TemporaryDirectory() as tmp:
        args = [exe, "plan", "--dem", str(dem), "--planner", "ground", "--out", tmp]
        import rasterio

        with rasterio.open(dem) as ds:
            cx = (ds.bounds.left + ds.bounds.right) / 2
            cy = (ds.bounds.bottom + ds.bounds.top) / 2
        args += ["--start", f"{cx - 300},{cy}", "--goal", f"{cx - 200},{cy + 100}"]
        walls = []
        cpus = []
        for _ in range(4):
            t0 = time.perf_counter()
            child = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            _, _, usage = os.wait4(child.pid, 0)
            walls.append(time.perf_counter() - t0)
            cpus.append(usage.ru_utime + usage.ru_stime)
        import pyarrow.parquet as pq

        plan_s = float(pq.read_table(Path(tmp) / "timings.parquet")["plan_time_s"][0].as_py())
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    bare = time.perf_counter() - t0
    warm = min(walls[1:])
    warm_cpu = min(cpus[1:])
    return {
        "first_run_s": walls[0],
        "warm_run_s": warm,
        "warm_run_cpu_s": warm_cpu,
        "plan_time_s": plan_s,
        "warm_overhead_s": warm - plan_s,
        # CPU time of the process beyond planning: what the overhead is on an idle machine.
        "warm_overhead_cpu_s": warm_cpu - plan_s,
        "bare_python_s": bare,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="small grids, few pairs (smoke run)")
    ap.add_argument("--pairs", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", default="2d,unit,3d,dem,cli")
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON results here")
    args = ap.parse_args()
    only = set(args.only.split(","))
    n = 200 if args.quick else 1000
    shape = (60, 60, 20) if args.quick else (250, 250, 80)
    results: dict[str, Any] = {}
    if "2d" in only:
        for contrast in (9.0, 1.0, 0.25):
            key = f"2d_contrast_{contrast:g}"
            results[key] = bench_2d(n, args.repeat, contrast)
            print(key, json.dumps(results[key], indent=1), flush=True)
    if "unit" in only:
        results["unit"] = bench_unit(n, args.repeat)
        print("unit", json.dumps(results["unit"], indent=1), flush=True)
    if "3d" in only:
        results["3d"] = bench_3d(shape, max(1, args.repeat - 1))
        print("3d", json.dumps(results["3d"], indent=1), flush=True)
    if "dem" in only:
        results["dem"] = bench_dem(5 if args.quick else args.pairs)
        summary = {k: v for k, v in results["dem"].items() if k != "rows"}
        print("dem", json.dumps(summary, indent=1), flush=True)
    if "cli" in only:
        results["cli"] = bench_cli()
        print("cli", json.dumps(results["cli"], indent=1), flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
