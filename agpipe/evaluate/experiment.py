"""The paper's switching-point experiment (section "Simulation Results"), reproduced.

Three regions of one DEM resampled to 12 m (low altitude, high altitude, composite), a fixed set
of start/goal pairs in each, the hybrid plan of every pair, then every optimiser over several
seeds at an equal number of fitness evaluations per switching point.

How regions and pairs are chosen (deterministic for a DEM and an :class:`ExperimentSpec`):

* windows of ``region_size_m`` on a half-window lattice over the DEM (plus the far edges),
  fully valid;
* low altitude: windows by increasing mean elevation; high altitude: by decreasing mean
  elevation; composite: by decreasing elevation range (95th - 5th percentile); a window that
  overlaps a region already chosen is skipped;
* in a window, pairs are drawn with a generator seeded by ``selection_seed``: start and goal on
  landable cells, ``pair_distance_m`` apart; a pair is kept when the hybrid plan is ``ok`` and
  flies (between ``min_switches`` and ``max_switches`` switches: a pair that only drives has
  nothing to optimise). The first window (in the order above) that yields ``pairs_per_region``
  pairs within ``max_attempts`` draws is the region. The attempts and their outcomes are kept
  for the report: on rough terrain the default robot's take-off counter fires often. Each kept
  pair also gets its ``optimal`` plan, the yardstick of how far the hybrid method is from the
  least energy on the same graph.

Pure computation: no files are read or written here except the DEM through
:func:`agpipe.terrain.dem.load_dem`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from agpipe.config import RobotParams
from agpipe.errors import DemError
from agpipe.planning.graph import PlanningGrid, prepare
from agpipe.planning.names import OptimizerName, PlannerName
from agpipe.planning.planners import plan_path
from agpipe.planning.switching import optimise_switch_points
from agpipe.terrain.dem import load_dem
from agpipe.terrain.grid import window_bounds, xy
from agpipe.terrain.layers import derive_layers
from agpipe.types import FloatArray, Plan, Terrain

__all__ = [
    "REGION_KINDS",
    "ExperimentResult",
    "ExperimentSpec",
    "Pair",
    "Region",
    "RunRecord",
    "run_experiment",
    "select_regions",
    "total_runs",
]

REGION_KINDS = ("low altitude", "high altitude", "composite")
Progress = Callable[[str, int], None]


@dataclass(frozen=True)
class ExperimentSpec:
    """What to run. ``evaluations`` is the budget per switching point of every optimiser."""

    dem: Path
    resolution_m: float = 12.0
    region_size_m: float = 3600.0
    pairs_per_region: int = 3
    pair_distance_m: tuple[float, float] = (1500.0, 2500.0)
    min_switches: int = 2
    max_switches: int = 6
    max_attempts: int = 40
    max_windows: int = 6
    selection_seed: int = 0
    seeds: int = 30
    evaluations: int = 200
    optimizers: tuple[str, ...] = tuple(o for o in OptimizerName if o is not OptimizerName.NONE)
    robot: RobotParams = field(default_factory=RobotParams)


@dataclass(frozen=True)
class Pair:
    start: tuple[int, int]  # (row, col) in the region's grid
    goal: tuple[int, int]
    start_xy: tuple[float, float]  # metres in the DEM's CRS
    goal_xy: tuple[float, float]
    searched: Plan  # the hybrid plan as the searches found it (optimiser "none")
    optimal: Plan  # the exact least-energy plan on the same graph (the yardstick)


@dataclass(frozen=True, eq=False)
class Region:
    kind: str
    window: tuple[int, int, int]  # (row0, col0, size) in the full resampled DEM
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax (m)
    mean_elevation_m: float
    elevation_range_m: float
    grid: PlanningGrid
    pairs: tuple[Pair, ...]
    attempts: int
    attempt_outcomes: dict[str, int]


@dataclass(frozen=True)
class RunRecord:
    """One optimised plan. ``optimizer`` ``none`` is the searched plan, ``none (re-routed)`` the
    plan re-assembled through the searches' points along least-energy segments."""

    region: str
    pair: int
    optimizer: str
    seed: int
    status: str
    energy_j: float
    energy_none_j: float
    soc_min: float
    n_switches: int
    moved: int
    mean_r: float
    mean_initial_r: float
    time_s: float
    optimiser_s: float
    overhead_s: float
    fitness_s: float
    fields_s: float
    evaluations: int

    @property
    def saved_pct(self) -> float:
        return 100.0 * (1.0 - self.energy_j / self.energy_none_j)


@dataclass(frozen=True, eq=False)
class ExperimentResult:
    spec: ExperimentSpec
    regions: tuple[Region, ...]
    records: tuple[RunRecord, ...]
    showcase: dict[tuple[str, str], Plan]  # (region, optimiser) -> pair 0, seed 0
    elapsed_s: float


def _windows(z: FloatArray, size: int) -> list[tuple[int, int, float, float]]:
    """``(row0, col0, mean, p95 - p5)`` of every fully valid window on a half-size lattice."""
    rows, cols = z.shape
    step = max(size // 2, 1)

    def offsets(n: int) -> list[int]:
        # The half-size lattice plus the far edge, so the last rows and columns are covered.
        return sorted({*range(0, n - size + 1, step), n - size})

    out = []
    for r0 in offsets(rows):
        for c0 in offsets(cols):
            w = z[r0 : r0 + size, c0 : c0 + size]
            if not np.isfinite(w).all():
                continue
            p5, p95 = np.percentile(w, [5, 95])
            out.append((r0, c0, float(w.mean()), float(p95 - p5)))
    return out


def _overlaps(a: tuple[int, int], b: tuple[int, int], size: int) -> bool:
    return abs(a[0] - b[0]) < size and abs(a[1] - b[1]) < size


def _region_terrain(spec: ExperimentSpec, full: Terrain, r0: int, c0: int, size: int) -> Terrain:
    # Cell-centre corners widened by a quarter cell only: the window's cells exactly.
    bounds = window_bounds(full.grid, r0, c0, size, margin_cells=0.25)
    return load_dem(spec.dem, resolution_m=spec.resolution_m, bounds=bounds)


def _pairs(
    spec: ExperimentSpec, grid: PlanningGrid, rng: np.random.Generator
) -> tuple[list[Pair], int, dict[str, int]]:
    robot = spec.robot
    land = np.argwhere(grid.landable(robot).reshape(grid.rows, grid.cols))
    outcomes: dict[str, int] = {}
    pairs: list[Pair] = []
    if len(land) < 2:
        return pairs, 0, {"no landable cells": 1}
    lo, hi = spec.pair_distance_m
    attempts = 0
    while len(pairs) < spec.pairs_per_region and attempts < spec.max_attempts:
        attempts += 1
        s = land[rng.integers(len(land))]
        d = np.hypot(*(land - s).T) * grid.cell_size_m
        near = np.flatnonzero((d >= lo) & (d <= hi))
        if len(near) == 0:
            outcomes["no goal at that distance"] = outcomes.get("no goal at that distance", 0) + 1
            continue
        g = land[near[rng.integers(len(near))]]
        start, goal = (int(s[0]), int(s[1])), (int(g[0]), int(g[1]))
        plan = plan_path(grid, start, goal, robot, PlannerName.HYBRID)
        if not plan.ok:
            key = f"{plan.status.value}: {plan.reason.split(':')[0]}"
        elif plan.n_switches < spec.min_switches:
            key = "ok, drives only"
        elif plan.n_switches > spec.max_switches:
            key = f"ok, more than {spec.max_switches} switches"
        else:
            key = "kept"
            sx, sy = xy(grid.terrain.grid, start[0], start[1])
            gx, gy = xy(grid.terrain.grid, goal[0], goal[1])
            best = plan_path(grid, start, goal, robot, PlannerName.OPTIMAL)
            pairs.append(
                Pair(start, goal, (float(sx), float(sy)), (float(gx), float(gy)), plan, best)
            )
        outcomes[key] = outcomes.get(key, 0) + 1
    return pairs, attempts, outcomes


def _first_region(
    spec: ExperimentSpec,
    full: Terrain,
    kind: str,
    order: list[tuple[int, int, float, float]],
    size: int,
    chosen: list[Region],
    progress: Progress | None,
) -> Region | None:
    tried = 0
    for r0, c0, mean, span in order:
        if any(_overlaps((r0, c0), reg.window[:2], size) for reg in chosen):
            continue
        if tried >= spec.max_windows:
            return None
        tried += 1
        terrain = _region_terrain(spec, full, r0, c0, size)
        grid = prepare(terrain, derive_layers(terrain))
        rng = np.random.default_rng([spec.selection_seed, REGION_KINDS.index(kind)])
        pairs, attempts, outcomes = _pairs(spec, grid, rng)
        if progress is not None:
            progress(f"{kind}: window at row {r0}, col {c0}: {len(pairs)} pairs", 0)
        if len(pairs) == spec.pairs_per_region:
            return Region(
                kind,
                (r0, c0, size),
                window_bounds(full.grid, r0, c0, size),
                mean,
                span,
                grid,
                tuple(pairs),
                attempts,
                outcomes,
            )
    return None


def select_regions(spec: ExperimentSpec, progress: Progress | None = None) -> list[Region]:
    """The three regions with their pairs (see the module docstring for the rule)."""
    full = load_dem(spec.dem, resolution_m=spec.resolution_m)
    size = round(spec.region_size_m / full.grid.cell_size_m)
    if size < 8 or size > min(full.grid.shape):
        raise DemError(
            f"{spec.dem}: a region of {spec.region_size_m} m is {size} cells, but the DEM at "
            f"{spec.resolution_m} m is {full.grid.shape[0]}x{full.grid.shape[1]} cells"
        )
    windows = _windows(full.elevation_m, size)
    if not windows:
        raise DemError(f"{spec.dem}: no fully valid window of {size}x{size} cells")
    orders = {
        "low altitude": sorted(windows, key=lambda w: w[2]),
        "high altitude": sorted(windows, key=lambda w: -w[2]),
        "composite": sorted(windows, key=lambda w: -w[3]),
    }
    chosen: list[Region] = []
    for kind in REGION_KINDS:
        found = _first_region(spec, full, kind, orders[kind], size, chosen, progress)
        if found is None:
            raise DemError(
                f"{spec.dem}: no {kind} window gave {spec.pairs_per_region} start/goal pairs "
                f"where hybrid flies and plans ok (tried {spec.max_windows} windows, "
                f"{spec.max_attempts} draws each); try another region size or pair distance"
            )
        chosen.append(found)
    return chosen


def _record(
    region: str, pair: int, optimizer: str, seed: int, plan: Plan, none_j: float, time_s: float
) -> RunRecord:
    extra = dict(plan.stats.extra)
    recs = plan.metadata.get("switch_optimisation", [])
    rs = [sp.r_value for sp in plan.switch_points if math.isfinite(sp.r_value)]
    r0 = [float(r["initial_r"]) for r in recs]
    return RunRecord(
        region=region,
        pair=pair,
        optimizer=optimizer,
        seed=seed,
        status=plan.status.value,
        energy_j=plan.energy_j,
        energy_none_j=none_j,
        soc_min=plan.soc_min,
        n_switches=plan.n_switches,
        moved=sum(bool(r["moved"]) for r in recs),
        mean_r=float(np.mean(rs)) if rs else math.nan,
        mean_initial_r=float(np.mean(r0)) if r0 else math.nan,
        time_s=time_s,
        optimiser_s=extra.get("optimiser_fitness_s", 0.0) + extra.get("optimiser_overhead_s", 0.0),
        overhead_s=extra.get("optimiser_overhead_s", 0.0),
        fitness_s=extra.get("optimiser_fitness_s", 0.0),
        fields_s=extra.get("optimiser_fields_s", 0.0),
        evaluations=int(extra.get("optimiser_evaluations", 0)),
    )


def run_experiment(spec: ExperimentSpec, progress: Progress | None = None) -> ExperimentResult:
    """Select the regions and pairs, then run every optimiser on every pair and seed.

    ``progress(label, steps_done)`` is called after each optimised plan (for a progress bar).
    """
    t0 = time.perf_counter()
    regions = select_regions(spec, progress)
    records: list[RunRecord] = []
    showcase: dict[tuple[str, str], Plan] = {}
    robot = spec.robot
    for region in regions:
        grid = region.grid
        for i, pair in enumerate(region.pairs):
            searched = pair.searched
            none_j = searched.energy_j
            tr = time.perf_counter()
            rerouted = optimise_switch_points(
                grid, robot, searched, pair.start, pair.goal, optimizer=OptimizerName.NONE
            )
            again = _record(
                region.kind, i, "none (re-routed)", 0, rerouted, none_j, time.perf_counter() - tr
            )
            # R at the searched points is R at the re-routed plan's (unmoved) points.
            none = replace(_record(region.kind, i, OptimizerName.NONE, 0, searched, none_j, 0.0),
                           mean_r=again.mean_r, mean_initial_r=again.mean_r)  # fmt: skip
            records.extend(replace_seed(none, s) for s in range(spec.seeds))
            records.extend(replace_seed(again, s) for s in range(spec.seeds))
            if i == 0:
                showcase[(region.kind, OptimizerName.NONE)] = searched
            for name in spec.optimizers:
                for seed in range(spec.seeds):
                    tp = time.perf_counter()
                    plan = optimise_switch_points(
                        grid,
                        robot,
                        searched,
                        pair.start,
                        pair.goal,
                        optimizer=name,
                        evaluations=spec.evaluations,
                        seed=seed,
                    )
                    dt = time.perf_counter() - tp
                    records.append(_record(region.kind, i, name, seed, plan, none_j, dt))
                    if i == 0 and seed == 0:
                        showcase[(region.kind, name)] = plan
                    if progress is not None:
                        progress(f"{region.kind} pair {i} {name}", 1)
    return ExperimentResult(
        spec, tuple(regions), tuple(records), showcase, time.perf_counter() - t0
    )


def replace_seed(record: RunRecord, seed: int) -> RunRecord:
    """The same (seed-independent) record under another seed, for paired statistics."""
    return replace(record, seed=seed)


def total_runs(spec: ExperimentSpec) -> int:
    """Optimised plans :func:`run_experiment` makes (for a progress bar)."""
    return len(REGION_KINDS) * spec.pairs_per_region * len(spec.optimizers) * spec.seeds
