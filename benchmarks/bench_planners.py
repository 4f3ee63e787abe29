"""Planner benchmark on every shared DEM: the default ``hybrid-energy`` against the exact optimum.

    .venv/bin/python benchmarks/bench_planners.py [--pairs 50] [--study-pairs 12] [--out FILE.md]

1. Planners: on each DEM of ``../shared/data/dem`` (bigtujunga, south_glacier, oetztal in
   degrees, reprojected by the loader, whitebox without a CRS at 90 m), ``--pairs`` seeded random
   landable start/goal pairs 1-5 km apart. Each pair is planned by ``optimal`` (exact, the
   yardstick), ``hybrid-energy`` (the default planner, with its fallback counted) and the
   paper's ``hybrid``, in one run, one after another: feasibility, energy / optimal (median,
   worst) and planning time (median, 95th percentile) side by side. ``hybrid-energy + bas`` is
   the whole default of ``agpipe plan`` (the switching-point optimiser after the planner).
2. Resolution study: on a central window of each DEM, ``--study-pairs`` pairs fixed in map
   coordinates, the exact optimum at the native cell size, 2x finer and 2x coarser: the spread
   ``max/min - 1`` of its energy per pair where all three are feasible, for all pairs and for
   the pairs whose optimum switches the same number of times at all three cell sizes, with the
   paper's per-move standby and with an equivalent per-second standby.

The machine is shared and loaded: read time ratios (same run, same pairs), not absolute values.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from agpipe.config import RobotParams
from agpipe.planning.graph import PlanningGrid, prepare
from agpipe.planning.names import PlannerName
from agpipe.planning.planners import plan_path
from agpipe.planning.switching import optimise_switch_points
from agpipe.terrain.dem import load_dem
from agpipe.terrain.grid import bounds, cell_of, xy
from agpipe.types import Plan

REPO = Path(__file__).resolve().parents[1]
DEM_DIR = REPO.parent / "shared" / "data" / "dem"
# name -> cell size for a DEM without a CRS (None: georeferenced)
DEMS: dict[str, float | None] = {
    "bigtujunga_30m.tif": None,
    "south_glacier_20m.tif": None,
    "oetztal_srtm_3arcsec.tif": None,
    "whitebox_localcs_DEM.tif": 90.0,
}
Cell = tuple[int, int]


def random_pairs(
    grid: PlanningGrid, robot: RobotParams, count: int, seed: int, lo_m: float, hi_m: float
) -> list[tuple[Cell, Cell]]:
    """``count`` seeded landable start/goal cell pairs ``lo_m``-``hi_m`` apart."""
    landable = np.flatnonzero(grid.landable(robot))
    rng = np.random.default_rng(seed)
    out: list[tuple[Cell, Cell]] = []
    for _ in range(200 * count):
        if len(out) == count:
            break
        a, b = (int(v) for v in rng.choice(landable, 2))
        s, g = divmod(a, grid.cols), divmod(b, grid.cols)
        dist = float(np.hypot(s[0] - g[0], s[1] - g[1])) * grid.cell_size_m
        if lo_m <= dist <= hi_m:
            out.append((s, g))
    return out


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def bench_dem(name: str, cell: float | None, pairs: int, seed: int) -> dict[str, Any]:
    robot = RobotParams()
    grid = prepare(load_dem(DEM_DIR / name, cell_size_m=cell))
    cases = random_pairs(grid, robot, pairs, seed, 1000.0, 5000.0)
    plan_path(grid, *cases[0], robot, PlannerName.OPTIMAL)  # numba compiled before timing
    rows: list[dict[str, Any]] = []
    for s, g in cases:
        o = plan_path(grid, s, g, robot, PlannerName.OPTIMAL)
        e = plan_path(grid, s, g, robot, PlannerName.HYBRID_ENERGY)
        h = plan_path(grid, s, g, robot, PlannerName.HYBRID)
        eb: Plan = e
        if e.ok and e.planner == PlannerName.HYBRID_ENERGY and e.switch_points:
            eb = optimise_switch_points(grid, robot, e, s, g, optimizer="bas", seed=0)
        rows.append(
            {
                "optimal": (o.status.value, o.energy_j, o.plan_time_s),
                "energy": (e.status.value, e.energy_j, e.plan_time_s),
                "energy_bas": (eb.status.value, eb.energy_j),
                "fallback": str(e.metadata.get("fallback", "")),
                "hybrid": (h.status.value, h.energy_j, h.plan_time_s),
                "switches": (o.n_switches, e.n_switches),
            }
        )
    both = [r for r in rows if r["optimal"][0] == "ok" and r["energy"][0] == "ok"]
    ratio = [r["energy"][1] / r["optimal"][1] for r in both]
    ratio_bas = [r["energy_bas"][1] / r["optimal"][1] for r in both if r["energy_bas"][0] == "ok"]
    paper = [r for r in rows if r["optimal"][0] == "ok" and r["hybrid"][0] == "ok"]
    paper_ratio = [r["hybrid"][1] / r["optimal"][1] for r in paper]
    return {
        "dem": name,
        "cells": f"{grid.rows}x{grid.cols} @ {grid.cell_size_m:.1f} m",
        "pairs": len(rows),
        "optimal_ok": sum(r["optimal"][0] == "ok" for r in rows),
        "energy_ok": sum(r["energy"][0] == "ok" for r in rows),
        "energy_missed": sum(r["optimal"][0] == "ok" and r["energy"][0] != "ok" for r in rows),
        "fallbacks": sum(bool(r["fallback"]) for r in rows),
        "flying_pairs": sum(r["switches"][0] > 0 for r in rows),
        "ratio_median": _pct(ratio, 50),
        "ratio_worst": max(ratio) if ratio else float("nan"),
        "ratio_bas_median": _pct(ratio_bas, 50),
        "ratio_bas_worst": max(ratio_bas) if ratio_bas else float("nan"),
        "t_optimal_median_s": _pct([r["optimal"][2] for r in rows], 50),
        "t_optimal_p95_s": _pct([r["optimal"][2] for r in rows], 95),
        "t_energy_median_s": _pct([r["energy"][2] for r in rows], 50),
        "t_energy_p95_s": _pct([r["energy"][2] for r in rows], 95),
        "hybrid_ok": sum(r["hybrid"][0] == "ok" for r in rows),
        "hybrid_ratio_median": _pct(paper_ratio, 50),
        "t_hybrid_median_s": _pct([r["hybrid"][2] for r in rows], 50),
    }


def _spread(rows: list[dict[str, Any]], key: str) -> list[float]:
    """``max/min - 1`` of the energies of ``key`` over the three cell sizes, per pair."""
    return [max(r[k][key][1] for k in r) / min(r[k][key][1] for k in r) - 1 for r in rows]


def resolution_study(name: str, cell: float | None, pairs: int, seed: int) -> dict[str, Any]:
    """Exact optimum of the same map-coordinate pairs at native, 2x finer and 2x coarser cells,
    on a central window of at most 8 km (so the finer grid stays small).

    Two robots: the paper's (standby charged per grid move, so that term scales with 1/cell),
    and the same robot with a per-second standby equal to the paper's per-move charge at the
    native cell size (a resolution-independent standby), which shows what is left of the
    spread when that one term is taken out. "Same modes" are the pairs whose optimum has the
    same number of switches at all three cell sizes (the terrain the three DEMs show agrees
    on whether a flight is needed)."""
    paper = RobotParams()
    full = load_dem(DEM_DIR / name, cell_size_m=cell)
    x0, y0, x1, y1 = bounds(full.grid)
    cx, cy, half = (x0 + x1) / 2, (y0 + y1) / 2, min(4000.0, (x1 - x0) / 2, (y1 - y0) / 2)
    box = (cx - half, cy - half, cx + half, cy + half)
    native = full.grid.cell_size_m
    watts = paper.energy.standby_energy_j * paper.energy.v_drive_mps / native
    robots = {
        "per_step": paper,
        "per_second": paper.with_overrides(
            "energy", standby_mode="per_second", standby_energy_j=watts
        ),
    }
    grids = {
        label: prepare(load_dem(DEM_DIR / name, cell_size_m=cell, bounds=box, resolution_m=res))
        for label, res in (("native", None), ("finer", native / 2), ("coarser", native * 2))
    }
    base = grids["native"]
    cases = random_pairs(base, paper, pairs, seed, 1000.0, 4000.0)
    out: list[dict[str, Any]] = []
    for s, g in cases:
        sx, sy = (float(v) for v in xy(base.terrain.grid, s[0], s[1]))
        gx, gy = (float(v) for v in xy(base.terrain.grid, g[0], g[1]))
        row: dict[str, Any] = {}
        for label, grid in grids.items():
            spec = grid.terrain.grid
            a, b = cell_of(spec, sx, sy), cell_of(spec, gx, gy)
            row[label] = {}
            for rname, robot in robots.items():
                p = plan_path(grid, a, b, robot, PlannerName.OPTIMAL)
                row[label][rname] = (p.status.value, p.energy_j, p.n_switches)
        out.append(row)
    feasible = [r for r in out if all(v[k][0] == "ok" for v in r.values() for k in robots)]
    same = [r for r in feasible if len({v["per_step"][2] for v in r.values()}) == 1]
    spread = _spread(feasible, "per_step")
    same_spread = _spread(same, "per_step")
    same_ps = _spread(same, "per_second")
    return {
        "dem": name,
        "cells_m": {k: round(v.cell_size_m, 1) for k, v in grids.items()},
        "pairs": len(out),
        "all_feasible": len(feasible),
        "spread_median": _pct(spread, 50),
        "spread_worst": max(spread) if spread else float("nan"),
        "within_25pct": sum(v <= 0.25 for v in spread),
        "same_modes": len(same),
        "same_spread_median": _pct(same_spread, 50),
        "same_spread_worst": max(same_spread) if same_spread else float("nan"),
        "same_within_25pct": sum(v <= 0.25 for v in same_spread),
        "same_per_second_median": _pct(same_ps, 50),
        "same_per_second_worst": max(same_ps) if same_ps else float("nan"),
        "ratio_to_native_median": {
            k: _pct([r[k]["per_step"][1] / r["native"]["per_step"][1] for r in feasible], 50)
            for k in ("finer", "coarser")
        },
        "rows": out,
    }


def table(results: list[dict[str, Any]], study: list[dict[str, Any]]) -> str:
    lines = [
        "| DEM | cells | pairs | optimal ok | hybrid-energy ok (fallbacks) | pairs that fly "
        "| energy / optimal median, worst | with BAS median, worst "
        "| time median / p95 hybrid-energy | optimal | paper hybrid ok, median ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['dem']} | {r['cells']} | {r['pairs']} | {r['optimal_ok']} "
            f"| {r['energy_ok']} ({r['fallbacks']}) | {r['flying_pairs']} "
            f"| {r['ratio_median']:.4f}, {r['ratio_worst']:.4f} "
            f"| {r['ratio_bas_median']:.4f}, {r['ratio_bas_worst']:.4f} "
            f"| {r['t_energy_median_s']:.3f} / {r['t_energy_p95_s']:.3f} s "
            f"| {r['t_optimal_median_s']:.3f} / {r['t_optimal_p95_s']:.3f} s "
            f"| {r['hybrid_ok']}, {r['hybrid_ratio_median']:.2f} |"
        )
    lines += [
        "",
        "| DEM | cells (native, finer, coarser) | pairs | feasible at all three "
        "| spread median, worst (within 25 %) | same modes at all three "
        "| their spread median, worst (within 25 %) | same, per-second standby "
        "| finer / native, coarser / native (median) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in study:
        c = s["cells_m"]
        rat = s["ratio_to_native_median"]
        lines.append(
            f"| {s['dem']} | {c['native']}, {c['finer']}, {c['coarser']} m | {s['pairs']} "
            f"| {s['all_feasible']} | {s['spread_median']:.3f}, {s['spread_worst']:.3f} "
            f"({s['within_25pct']}) | {s['same_modes']} "
            f"| {s['same_spread_median']:.3f}, {s['same_spread_worst']:.3f} "
            f"({s['same_within_25pct']}) "
            f"| {s['same_per_second_median']:.3f}, {s['same_per_second_worst']:.3f} "
            f"| {rat['finer']:.3f}, {rat['coarser']:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=50)
    ap.add_argument("--study-pairs", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="", help="comma-separated DEM file names")
    ap.add_argument("--study-only", action="store_true", help="only the resolution study")
    ap.add_argument("--out", type=Path, default=None, help="write the tables (markdown) here")
    ap.add_argument("--json", type=Path, default=None, help="write every number here")
    args = ap.parse_args()
    if not DEM_DIR.is_dir():
        print(f"skipped: {DEM_DIR} absent")
        return 0
    names = [n for n in DEMS if not args.only or n in args.only.split(",")]
    results, study = [], []
    for name in [] if args.study_only else names:
        results.append(bench_dem(name, DEMS[name], args.pairs, args.seed))
        print(json.dumps(results[-1]), flush=True)
    for name in names if args.study_pairs > 0 else []:
        study.append(resolution_study(name, DEMS[name], args.study_pairs, args.seed))
        print(json.dumps({k: v for k, v in study[-1].items() if k != "rows"}), flush=True)
    text = table(results, study)
    print(text)
    if args.out:
        args.out.write_text(text)
    if args.json:
        args.json.write_text(json.dumps({"planners": results, "resolution": study}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
