"""The search kernels ``agpipe plan`` runs against named peers, like against like, in one run.

    .venv/bin/python benchmarks/bench_search.py [--quick] [--pairs 50] [--out FILE.json]

1. ``field``: Dijkstra against Dijkstra. The whole cost field from one corner of a 1000x1000
   grid with scikit-image's ``MCP_Geometric`` semantics (edge cost = mean of the two cell costs
   x step length, cell costs 1..10 from smoothed noise): the planners' ground loop
   (:func:`agpipe.planning.search.ground.ground_search_ws`, no heuristic, no goal) against
   ``MCP_Geometric.find_costs`` without ends and ``scipy.sparse.csgraph.dijkstra``.
2. ``astar``: A* against A*, on pyastar2d's own problem (cost of entering a cell = its weight,
   all weights 1, 20 % random obstacles, 8-connected, Chebyshev heuristic), corner to corner:
   the ground loop against pyastar2d's C++ ``astar_path``.
3. ``layered``: the planners' layered loop
   (:func:`agpipe.planning.search.layered.layered_search_ws` on the flight levels, edge cost
   the mean voxel cost x 3D length) against scikit-image's 3D ``MCP_Geometric`` on 250x250x80
   voxels: the whole cost field from one corner, Dijkstra against Dijkstra.
4. ``dem``: ``hybrid`` and ``optimal`` on bigtujunga_30m.tif over random start/goal pairs:
   planning time and the energy ratio hybrid/optimal.
5. ``cli``: wall time of a warm ``agpipe plan`` minus its in-process planning time.

Every peer is built inside its own timing: ``t_*_s`` is the CPU time of building what the
library searches (our drive-edge table from the cell costs and its least edge, the bucket
queue's bound; MCP's object; scipy's CSR matrix from the same costs) plus the search;
``t_*_search_s`` the search alone (what ``plan`` runs: its drive-edge table and least edge are
built once per DEM and robot and cached). The searches run on the bucket queue, as ``plan``'s
do where it is exact (the cost fields, the ``ground`` planner's A*); the layered row's bound
(the least voxel cost) is scanned inside its timing. Every row asserts inside the
benchmark that the peers' costs are equal (whole fields to ``rtol`` 1e-9, A* path costs
exactly), and records ``costs_equal``. Timings are the best of ``--repeat`` runs after one
warm-up (numba compiled); ratios ``peer_over_ours`` are of CPU time (``time.process_time``:
every kernel and peer here is single-threaded code in this process), so time spent waiting for
a core on a shared machine does not count; wall times and the load average are reported beside
them.

The generic per-cell-cost bucket-queue search of earlier benchmark rows (no planner runs it)
is timed by ``benchmarks/bench_cost_search.py``.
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
from generic import generic_edge_table, generic_flight_params, generic_ground_params
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from agpipe.config import RobotParams
from agpipe.planning.graph import (
    Workspace,
    prepare,
)
from agpipe.planning.planners import plan_path
from agpipe.planning.reference import table_to_csr
from agpipe.planning.search import ground, layered, params
from agpipe.planning.search.edges import least_edge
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


def _smooth(shape: tuple[int, ...], contrast: float, sigma: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    field = ndimage.gaussian_filter(rng.random(shape), sigma)
    return 1.0 + (field - field.min()) / (field.max() - field.min()) * contrast


def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _equal_fields(a: np.ndarray, b: np.ndarray, what: str) -> None:
    """Two cost fields equal: the same cells reached, the same costs to ``rtol`` 1e-9."""
    fa, fb = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(fa, fb):
        raise AssertionError(f"{what}: the reached cells differ ({fa.sum()} vs {fb.sum()})")
    np.testing.assert_allclose(a[fa], b[fb], rtol=1e-9, err_msg=what)


def bench_field(n: int, repeat: int, contrast: float = 9.0) -> dict[str, Any]:
    """Dijkstra against Dijkstra: the whole cost field from cell (0, 0)."""
    cost = _smooth((n, n), contrast, 8.0, 0)
    valid = np.ones((n, n), dtype=bool)
    landable = np.zeros(n * n, dtype=np.uint8)
    gp = generic_ground_params(params.H_ZERO, 0.0)
    ws = Workspace(n * n)

    def search(table: np.ndarray, least: float) -> np.ndarray:
        gp[params.G_LEAST_EDGE] = least  # the bucket queue's bound (plan caches it per table)
        ground.ground_search_ws(
            table, landable, n, n, 0, -1, gp, -1, 0.0, 10**12, ws.buffers, ws.next_gen()
        )
        return ws.cost_field(n * n)

    def built() -> np.ndarray:
        table = generic_edge_table(valid, cost)
        return search(table, least_edge(table))

    table = generic_edge_table(valid, cost)
    least = least_edge(table)
    t_search, ours = best_of(lambda: search(table, least), repeat, "ours")
    t_ours, _ = best_of(built, repeat, "ours_built")

    def mcp() -> np.ndarray:
        costs, _ = MCP_Geometric(cost, fully_connected=True).find_costs([(0, 0)])
        return np.asarray(costs).ravel()

    t_mcp, field_mcp = best_of(mcp, repeat, "mcp")

    def scipy_built() -> np.ndarray:
        matrix = table_to_csr(generic_edge_table(valid, cost), n * n, n)
        return np.asarray(dijkstra(matrix, indices=0))

    t_sp, field_sp = best_of(scipy_built, max(1, repeat // 2), "scipy")
    matrix = table_to_csr(table, n * n, n)
    t_sp_search, _ = best_of(lambda: dijkstra(matrix, indices=0), max(1, repeat // 2))
    _equal_fields(ours, field_mcp, "ground loop vs MCP")
    _equal_fields(ours, field_sp, "ground loop vs scipy")
    return {
        "grid": f"{n}x{n}, cell cost 1..{1 + contrast:g}, whole field from (0, 0)",
        "costs_equal": True,
        "cost_far_corner": float(ours[-1]),
        "t_ours_s": t_ours,
        "t_ours_search_s": t_search,
        "t_mcp_s": t_mcp,
        "t_scipy_s": t_sp,
        "t_scipy_search_s": t_sp_search,
        "wall_ours_search_s": WALL["ours"],
        "wall_mcp_s": WALL["mcp"],
        "wall_scipy_s": WALL["scipy"],
        "mcp_over_ours": t_mcp / t_ours,
        "mcp_over_ours_search": t_mcp / t_search,
        "scipy_over_ours": t_sp / t_ours,
        "scipy_search_over_ours_search": t_sp_search / t_search,
        "load_avg": _load(),
    }


def bench_astar(n: int, repeat: int) -> dict[str, Any]:
    """A* against A* on pyastar2d's unit-cost problem, corner to corner."""
    rng = np.random.default_rng(1)
    blocked = rng.random((n, n)) < 0.2
    blocked[0, 0] = blocked[n - 1, n - 1] = False
    weights = np.where(blocked, np.inf, 1.0).astype(np.float32)
    landable = np.zeros(n * n, dtype=np.uint8)
    gp = generic_ground_params(params.H_CHEBYSHEV, 1.0)
    goal = n * n - 1
    ws = Workspace(n * n)

    def build() -> np.ndarray:
        return generic_edge_table(~blocked, None, mean_cost_times_length=False)

    def search(table: np.ndarray, least: float) -> tuple[float, int]:
        gp[params.G_LEAST_EDGE] = least  # the bucket queue's bound (plan caches it per table)
        out = ground.ground_search_ws(
            table, landable, n, n, 0, goal, gp, -1, 0.0, 10**12, ws.buffers, ws.next_gen()
        )
        return float(ws.g[goal]), int(out[3])

    def built() -> tuple[float, int]:
        table = build()
        return search(table, least_edge(table))

    table = build()
    least = least_edge(table)
    t_search, (cost_ours, expansions) = best_of(lambda: search(table, least), repeat, "ours")
    t_ours, _ = best_of(built, repeat, "ours_built")
    t_py, path = best_of(
        lambda: pyastar2d.astar_path(weights, (0, 0), (n - 1, n - 1), allow_diagonal=True),
        repeat,
        "pyastar2d",
    )
    cost_py = float(weights[path[1:, 0], path[1:, 1]].sum())
    if cost_ours != cost_py:
        raise AssertionError(f"A* path costs differ: ours {cost_ours}, pyastar2d {cost_py}")
    return {
        "grid": f"{n}x{n}, unit cost, 20% obstacles, corner to corner",
        "costs_equal": True,
        "cost": cost_ours,
        "expansions_ours": expansions,
        "t_ours_s": t_ours,
        "t_ours_search_s": t_search,
        "t_pyastar2d_s": t_py,
        "wall_ours_search_s": WALL["ours"],
        "wall_pyastar2d_s": WALL["pyastar2d"],
        "ours_over_pyastar2d": t_ours / t_py,
        "ours_search_over_pyastar2d": t_search / t_py,
        "load_avg": _load(),
    }


def bench_layered(shape: tuple[int, int, int], repeat: int) -> dict[str, Any]:
    """Dijkstra against Dijkstra on voxel costs: the layered loop's flight levels against the
    3D MCP, the whole cost field from voxel (0, 0, 0)."""
    rows, cols, levels = shape
    cost = _smooth(shape, 4.0, 3.0, 2)
    n = rows * cols
    gp = generic_ground_params(params.H_ZERO, 0.0)
    fp = generic_flight_params(0.0)
    zeros = np.zeros(n, dtype=np.uint8)
    no_drive = np.full(1, np.nan)
    flat_cost = cost.ravel()
    no_targets = np.zeros(1, dtype=np.uint8)
    ws = Workspace(n * (levels + 1))

    def ours() -> np.ndarray:
        # Every edge costs at least the least voxel cost x the shortest edge (1): the bound of
        # the bucket queue, from a scan of the costs inside the timing.
        fp[params.F_LEAST_EDGE] = float(flat_cost.min())
        layered.layered_search_ws(
            no_drive, np.zeros(n), np.zeros(n), zeros, zeros, flat_cost, rows, cols, levels,
            n, -1, gp, fp, False, no_targets, 0, 0.0, 10**12, ws.buffers, ws.next_gen(),
        )  # fmt: skip
        return ws.cost_field(n * (levels + 1))[n:]

    t_ours, field = best_of(ours, repeat, "ours")

    def mcp() -> np.ndarray:
        costs, _ = MCP_Geometric(cost, fully_connected=True).find_costs([(0, 0, 0)])
        return np.asarray(costs).ravel()

    t_mcp, field_mcp = best_of(mcp, repeat, "mcp")
    _equal_fields(field, field_mcp, "layered loop vs 3D MCP")
    return {
        "grid": f"{rows}x{cols}x{levels} = {rows * cols * levels / 1e6:.1f} M voxels, "
        "whole field from (0, 0, 0)",
        "costs_equal": True,
        "cost_far_corner": float(field[-1]),
        "t_ours_s": t_ours,
        "t_mcp_s": t_mcp,
        "wall_ours_s": WALL["ours"],
        "wall_mcp_s": WALL["mcp"],
        "mcp_over_ours": t_mcp / t_ours,
        "load_avg": _load(),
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
    ap.add_argument("--only", default="field,astar,layered,dem,cli")
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON results here")
    args = ap.parse_args()
    only = set(args.only.split(","))
    n = 200 if args.quick else 1000
    shape = (60, 60, 20) if args.quick else (250, 250, 80)
    results: dict[str, Any] = {}
    if "field" in only:
        results["field"] = bench_field(n, args.repeat)
        print("field", json.dumps(results["field"], indent=1), flush=True)
    if "astar" in only:
        results["astar"] = bench_astar(n, args.repeat)
        print("astar", json.dumps(results["astar"], indent=1), flush=True)
    if "layered" in only:
        results["layered"] = bench_layered(shape, max(1, args.repeat - 1))
        print("layered", json.dumps(results["layered"], indent=1), flush=True)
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
