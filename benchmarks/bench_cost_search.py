"""The earlier benchmark rows: ``benchmarks/cost_search.py`` (a per-cell-cost grid search on a
bucket queue, edges computed on the fly; no planner runs it) against scikit-image, scipy and
pyastar2d.

    .venv/bin/python benchmarks/bench_cost_search.py [--quick] [--out FILE.json]

These are the rows README and docs/performance.md labelled "cost_search" before issue 22. They
time code ``agpipe plan`` does not run, and section ``2d`` times A* against Dijkstra peers (at
cost 1..1.25 A* expands a third of the cells), so they say little about the planners; the
kernels the planners run are benchmarked like against like by ``benchmarks/bench_search.py``.
Costs are asserted equal inside each row (A* and Dijkstra to the far corner against MCP's and
scipy's cost there; pyastar2d's path cost).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyastar2d
from bench_search import WALL, best_of  # benchmarks/ (the script's folder)
from cost_search import COST_ENTER, COST_MEAN_LENGTH, cost_search
from generic import generic_edge_table
from scipy import ndimage
from scipy.sparse.csgraph import dijkstra
from skimage.graph import MCP_Geometric

from agpipe.planning.graph import Workspace
from agpipe.planning.reference import table_to_csr


def _run(cost: np.ndarray, goal: tuple[int, ...], mode: int, heuristic: bool) -> Any:
    ws = Workspace(cost.size)
    start = (0,) * cost.ndim
    flat_goal = int(np.ravel_multi_index(goal, cost.shape))

    def run() -> tuple[float, int]:
        found, exp = cost_search(
            cost, start, goal, mode, ws.g, ws.parent, ws.stamp, ws.next_gen(), heuristic=heuristic
        )
        return (float(ws.g[flat_goal]) if found else float("inf")), int(exp)

    return run


def _same(a: float, b: float, what: str) -> None:
    if not np.isclose(a, b, rtol=1e-9, atol=0.0):
        raise AssertionError(f"{what}: {a!r} != {b!r}")


def bench_2d(n: int, repeat: int, contrast: float) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    field = ndimage.gaussian_filter(rng.random((n, n)), 8)
    cost = 1.0 + (field - field.min()) / (field.max() - field.min()) * contrast
    corner = (n - 1, n - 1)
    t_astar, (c_astar, e_astar) = best_of(_run(cost, corner, COST_MEAN_LENGTH, True), repeat)
    t_dij, (c_dij, _) = best_of(_run(cost, corner, COST_MEAN_LENGTH, False), repeat)

    def mcp() -> float:
        costs, _ = MCP_Geometric(cost, fully_connected=True).find_costs([(0, 0)], [corner])
        return float(costs[corner])

    t_mcp, c_mcp = best_of(mcp, repeat, "mcp")
    matrix = table_to_csr(generic_edge_table(np.ones((n, n), bool), cost), n * n, n)
    t_sp, c_sp = best_of(lambda: float(dijkstra(matrix, indices=0)[-1]), max(1, repeat // 2))
    for other, what in ((c_dij, "Dijkstra"), (c_mcp, "MCP"), (c_sp, "scipy")):
        _same(c_astar, other, f"cost_search A* vs {what}")
    return {
        "grid": f"{n}x{n}, cell cost 1..{1 + contrast:g}, corner to corner",
        "costs_equal": True,
        "t_cost_search_astar_s": t_astar,
        "t_cost_search_dijkstra_s": t_dij,
        "t_mcp_s": t_mcp,
        "t_scipy_search_s": t_sp,
        "expansions_astar": e_astar,
        "mcp_over_cost_search_astar": t_mcp / t_astar,
        "mcp_over_cost_search_dijkstra": t_mcp / t_dij,
        "scipy_search_over_cost_search_astar": t_sp / t_astar,
    }


def bench_unit(n: int, repeat: int) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    blocked = rng.random((n, n)) < 0.2
    blocked[0, 0] = blocked[n - 1, n - 1] = False
    weights = np.where(blocked, np.inf, 1.0).astype(np.float32)
    t_ours, (c_ours, e_ours) = best_of(_run(weights, (n - 1, n - 1), COST_ENTER, True), repeat)
    t_py, path = best_of(
        lambda: pyastar2d.astar_path(weights, (0, 0), (n - 1, n - 1), allow_diagonal=True),
        repeat,
        "pyastar2d",
    )
    _same(c_ours, float(len(path) - 1), "cost_search vs pyastar2d")
    return {
        "grid": f"{n}x{n}, unit cost, 20% obstacles",
        "costs_equal": True,
        "t_cost_search_s": t_ours,
        "t_pyastar2d_s": t_py,
        "expansions": e_ours,
        "pyastar2d_over_cost_search": t_py / t_ours,
    }


def bench_3d(shape: tuple[int, int, int], repeat: int) -> dict[str, Any]:
    rng = np.random.default_rng(2)
    field = ndimage.gaussian_filter(rng.random(shape), 3)
    cost = 1.0 + (field - field.min()) / (field.max() - field.min()) * 4.0
    corner = tuple(s - 1 for s in shape)
    t_ours, (c_ours, e_ours) = best_of(_run(cost, corner, COST_MEAN_LENGTH, True), repeat)

    def mcp() -> float:
        costs, _ = MCP_Geometric(cost, fully_connected=True).find_costs([(0, 0, 0)], [corner])
        return float(costs[corner])

    t_mcp, c_mcp = best_of(mcp, repeat, "mcp3d")
    _same(c_ours, c_mcp, "cost_search 3D vs MCP")
    return {
        "grid": f"{'x'.join(map(str, shape))} voxels, corner to corner",
        "costs_equal": True,
        "t_cost_search_astar_s": t_ours,
        "t_mcp_s": t_mcp,
        "wall_mcp_s": WALL["mcp3d"],
        "expansions": e_ours,
        "mcp_over_cost_search_astar": t_mcp / t_ours,
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="small grids (smoke run)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None, help="also write the JSON results here")
    args = ap.parse_args()
    n = 200 if args.quick else 1000
    shape = (60, 60, 20) if args.quick else (250, 250, 80)
    results: dict[str, Any] = {"load_avg_start": list(os.getloadavg())}
    for contrast in (9.0, 1.0, 0.25):
        results[f"cost_search_2d_contrast_{contrast:g}"] = bench_2d(n, args.repeat, contrast)
    results["cost_search_unit"] = bench_unit(n, args.repeat)
    results["cost_search_3d"] = bench_3d(shape, max(1, args.repeat - 1))
    results["load_avg_end"] = list(os.getloadavg())
    print(json.dumps(results, indent=1))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
