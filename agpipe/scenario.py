"""A planning scenario and the one function that plans it: used by ``agpipe plan`` and batches.

:class:`TerrainCache` loads each DEM (and derives its layers) once per process and hands the same
:class:`PlanningGrid` to every scenario on it; :func:`plan_scenario` converts the scenario's
coordinates to cells, runs the planner (then the switching-point optimiser for ``hybrid-energy``
and ``hybrid`` plans, then Bezier smoothing when asked), and returns a :class:`ScenarioResult`
with everything the writers need.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from agpipe import __version__
from agpipe.config import RobotParams, load_robot
from agpipe.energy.band import (
    BREACH_REASON,
    at_model_energy,
    check_risk,
    priced_robot,
    with_band,
)
from agpipe.errors import AgpipeError, ConfigError, DemError, PlanningError
from agpipe.lazy import lazy_module
from agpipe.planning.graph import PlanningGrid, flight_levels, prepare
from agpipe.planning.memory import check_plan_fits
from agpipe.planning.names import DEFAULT_PLANNER, OptimizerName, PlannerName
from agpipe.planning.optimise import OPTIMIZER_CHOICES
from agpipe.planning.paths import reserve_status
from agpipe.planning.planners import PLANNERS, plan_path
from agpipe.terrain.crs import points_to_grid_crs
from agpipe.terrain.dem import load_dem
from agpipe.terrain.grid import cell_of
from agpipe.types import Plan, PlanStatus, Terrain

if TYPE_CHECKING:
    from agpipe.planning import smoothing, switching, window
else:  # imported when a plan needs them (window.py defines a numba kernel; agpipe.lazy)
    smoothing = lazy_module("agpipe.planning.smoothing")
    switching = lazy_module("agpipe.planning.switching")
    window = lazy_module("agpipe.planning.window")

__all__ = [
    "NAME_CHOICES",
    "Scenario",
    "ScenarioResult",
    "TerrainCache",
    "apply_overrides",
    "file_digest",
    "name_problems",
    "plan_scenario",
]


@dataclass(frozen=True)
class Scenario:
    """One start/goal request. Coordinates are in ``crs`` (default: the DEM's CRS).

    ``optimizer`` (``bas`` by default) moves the switching points of the paper-shaped planners'
    plans (``hybrid-energy``, ``hybrid``) with
    ``evaluations`` fitness evaluations per point and ``seed``; other planners ignore it.
    ``smooth`` Bezier-smooths the plan's mode segments (off by default: the smoothed waypoints
    leave the grid nodes). ``risk``: the largest accepted probability of falling below the
    battery reserve (None: not judged); the planner then prices every edge at its mode's
    ``1 - risk`` energy quantile (the robot file needs ``[uncertainty]``).
    """

    scenario_id: str
    dem: Path
    start_x: float
    start_y: float
    goal_x: float
    goal_y: float
    crs: str | None = None
    planner: str = DEFAULT_PLANNER
    optimizer: str = OptimizerName.BAS
    evaluations: int = 200
    seed: int = 0
    robot: Path | None = None
    soc0: float | None = None
    soc_ref: float | None = None
    cell_size: float | None = None
    resolution: float | None = None
    smooth: bool = False
    risk: float | None = None

    def __post_init__(self) -> None:
        try:
            check_risk(self.risk, "risk")
        except ValueError as err:
            raise PlanningError(f"scenario {self.scenario_id!r}: {err}") from None

    def input_hash(self, digest: Callable[[Path], str] | None = None) -> str:
        """Hash of the scenario fields and the contents of the DEM and robot files.

        ``digest`` gives a file's SHA-256 hex digest (default :func:`file_digest`, which reads
        the file; a batch passes :class:`~agpipe.batch.results.InputHasher`'s, which reads each
        file once)."""
        file_hash = file_digest if digest is None else digest
        h = hashlib.sha256()
        fields = dataclasses.asdict(self)
        fields["dem"] = str(self.dem)
        fields["robot"] = str(self.robot) if self.robot else ""
        h.update(json.dumps(fields, sort_keys=True, default=str).encode())
        for path in (self.dem, self.robot):
            if path is not None and Path(path).is_file():
                h.update(file_hash(Path(path)).encode())
        h.update(__version__.encode())
        return h.hexdigest()[:20]


def file_digest(path: Path) -> str:
    """SHA-256 hex digest of the file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class TerrainCache:
    """DEMs loaded and prepared once per ``(path, cell_size, resolution)`` (one per worker).

    Safe to share between threads (the threads of one Dask worker): each call holds the
    cache's lock, so a DEM is loaded once however many threads ask for it."""

    grids: dict[tuple[str, float | None, float | None], PlanningGrid] = field(default_factory=dict)
    terrains: dict[tuple[str, float | None, float | None], Terrain] = field(default_factory=dict)
    robots: dict[str, RobotParams] = field(default_factory=dict)
    # Re-entrant: grid() asks terrain() while holding it.
    lock: threading.RLock = field(default_factory=threading.RLock, repr=False, compare=False)

    def grid(
        self,
        dem: Path,
        cell_size: float | None,
        resolution: float | None,
        *,
        levels: int | None = None,
    ) -> PlanningGrid:
        """The prepared grid of ``dem``; refuses (PlanningError naming the memory needed) a
        grid whose plan with ``levels`` flight levels (default robot's when None) would not fit
        in memory."""
        key = self.key(dem, cell_size, resolution)
        with self.lock:
            if key not in self.grids:
                terrain = self.terrain(dem, cell_size, resolution)
                rows, cols = terrain.grid.shape
                levels = flight_levels(RobotParams()) if levels is None else levels
                check_plan_fits(rows, cols, levels, str(dem))
                self.grids[key] = prepare(terrain)
                self.terrains.pop(key, None)  # the grid holds it
            return self.grids[key]

    @staticmethod
    def key(
        dem: Path, cell_size: float | None, resolution: float | None
    ) -> tuple[str, float | None, float | None]:
        return (_real_path(dem, DemError, "DEM"), cell_size, resolution)

    def terrain(self, dem: Path, cell_size: float | None, resolution: float | None) -> Terrain:
        """The loaded DEM (without derived layers)."""
        key = self.key(dem, cell_size, resolution)
        with self.lock:
            if key in self.grids:
                return self.grids[key].terrain
            if key not in self.terrains:
                self.terrains[key] = load_dem(dem, cell_size_m=cell_size, resolution_m=resolution)
            return self.terrains[key]

    def robot(self, path: Path | None) -> RobotParams:
        key = _real_path(path, ConfigError, "robot file") if path else ""
        with self.lock:
            if key not in self.robots:
                self.robots[key] = load_robot(path)
            return self.robots[key]


NAME_CHOICES: Mapping[str, tuple[str, ...]] = {
    "planner": tuple(PLANNERS),
    "optimizer": OPTIMIZER_CHOICES,
}
"""The names a scenario's ``planner`` and ``optimizer`` may take (CLI options, CSV cells)."""


def _real_path(path: Path, error: type[AgpipeError], what: str) -> str:
    """``path`` resolved; a name too long or a symlink loop is ``error`` naming the file."""
    try:
        return str(Path(path).resolve())
    except (OSError, RuntimeError) as err:  # RuntimeError: a symlink loop (Python < 3.13)
        reason = err.strerror if isinstance(err, OSError) and err.strerror else "a symlink loop"
        raise error(f"{what} {path}: {reason}") from err


def name_problems(values: Mapping[str, str | None]) -> dict[str, str]:
    """For each ``planner``/``optimizer`` in ``values`` that is not one of :data:`NAME_CHOICES`
    (empty or None: the default, fine), the problem: ``unknown planner 'x' (choose from ...)``.
    The one check behind ``agpipe plan``, the scenario CSV and :func:`plan_scenario`."""
    return {
        name: f"unknown {name} {value!r} (choose from {', '.join(NAME_CHOICES[name])})"
        for name, value in values.items()
        if value and value not in NAME_CHOICES[name]
    }


def apply_overrides(robot: RobotParams, scenario: Scenario) -> RobotParams:
    """The scenario's SOC overrides applied to the robot parameters."""
    if scenario.soc0 is not None:
        robot = robot.with_overrides("battery", soc0=float(scenario.soc0))
    if scenario.soc_ref is not None:
        robot = robot.with_overrides("planner", soc_ref=float(scenario.soc_ref))
    return robot


@dataclass(frozen=True, eq=False)
class ScenarioResult:
    """A scenario's plan with the context the writers need: the grid and robot it was planned
    with (None when planning stopped before them), start and goal in the DEM's CRS (m), and
    the scenario's :meth:`Scenario.input_hash` when the caller computed it (``""`` otherwise;
    set with :func:`dataclasses.replace`, the record is frozen)."""

    scenario: Scenario
    plan: Plan
    grid: PlanningGrid | None
    robot: RobotParams | None
    start_xy: tuple[float, float] = (float("nan"), float("nan"))
    goal_xy: tuple[float, float] = (float("nan"), float("nan"))
    input_hash: str = ""


def plan_scenario(scenario: Scenario, cache: TerrainCache | None = None) -> ScenarioResult:
    """Plan one scenario. Domain errors (bad DEM, point outside it, bad robot file) propagate as
    :class:`AgpipeError`; an impossible plan is a result with an ``infeasible`` plan."""
    cache = cache if cache is not None else TerrainCache()
    problems = name_problems({"planner": scenario.planner, "optimizer": scenario.optimizer})
    if problems:
        raise PlanningError("; ".join(problems.values()))
    robot = apply_overrides(cache.robot(scenario.robot), scenario)
    # Under a risk the search prices edges at the energy quantile (agpipe.energy.band).
    searched = robot
    if scenario.risk is not None:
        searched = priced_robot(robot, scenario.risk, str(scenario.robot or "the default robot"))
    terrain = cache.terrain(scenario.dem, scenario.cell_size, scenario.resolution)
    spec = terrain.grid
    xs, ys = points_to_grid_crs(
        spec, [scenario.start_x, scenario.goal_x], [scenario.start_y, scenario.goal_y], scenario.crs
    )
    start_xy = (float(xs[0]), float(ys[0]))
    goal_xy = (float(xs[1]), float(ys[1]))
    try:
        start = cell_of(spec, *start_xy)
    except PlanningError as err:
        raise PlanningError(f"start: {err}") from err
    try:
        goal = cell_of(spec, *goal_xy)
    except PlanningError as err:
        raise PlanningError(f"goal: {err}") from err
    plan, grid = _search(scenario, cache, terrain, start, goal, robot, searched)
    plan = with_band(plan, robot, scenario.risk)
    if searched is not robot and _over_risk(plan):
        # Pricing minimises the quantile sum, not the breach probability itself: the model's own
        # optimum may still be under the risk (or nearer to it).
        plain, plain_grid = _search(scenario, cache, terrain, start, goal, robot, robot)
        plain = with_band(plain, robot, scenario.risk)
        if plain.ok or (
            _over_risk(plain) and plain.reserve_breach_probability < plan.reserve_breach_probability
        ):
            note = f"priced at the energy quantile: {plan.reason}; planned at the model's energy"
            plan = dataclasses.replace(plain, metadata={**plain.metadata, "risk_fallback": note})
            grid = plain_grid
    return ScenarioResult(scenario, plan, grid, robot, start_xy, goal_xy)


def _over_risk(plan: Plan) -> bool:
    """A plan with full waypoints that only its breach probability made infeasible."""
    return plan.status is PlanStatus.INFEASIBLE and plan.reason.startswith(BREACH_REASON)


def _search(
    scenario: Scenario,
    cache: TerrainCache,
    terrain: Terrain,
    start: tuple[int, int],
    goal: tuple[int, int],
    robot: RobotParams,
    searched: RobotParams,
) -> tuple[Plan, PlanningGrid]:
    """The planner, the switching-point optimiser and smoothing with ``searched`` (``robot``
    itself, or priced at the energy quantile), the plan at ``robot``'s energies."""
    windowed = None
    key = cache.key(scenario.dem, scenario.cell_size, scenario.resolution)
    cells = terrain.grid.rows * terrain.grid.cols
    # (planner first: reading window's threshold imports it, and numba with it)
    if (
        scenario.planner == PlannerName.OPTIMAL
        and key not in cache.grids
        and cells >= window.WINDOW_MIN_CELLS
    ):
        # Large DEM: the exact optimum inside a proven window (planning/window.py).
        windowed = window.plan_optimal_windowed(terrain, start, goal, searched)
    if windowed is not None:
        plan, grid, (r0, c0) = windowed
        start, goal = (start[0] - r0, start[1] - c0), (goal[0] - r0, goal[1] - c0)
    else:
        grid = cache.grid(
            scenario.dem, scenario.cell_size, scenario.resolution, levels=flight_levels(robot)
        )
        plan = plan_path(grid, start, goal, searched, scenario.planner)
    plan = _refine(grid, searched, plan, start, goal, scenario)
    if searched is not robot:
        plan = _at_model_energy(plan, robot, searched)
    return plan, grid


def _at_model_energy(plan: Plan, robot: RobotParams, searched: RobotParams) -> Plan:
    """A plan searched at the energy quantile, with the model's energies and the reserve
    checked on them (the band then judges the risk). The search's SOC is never below the
    model's (:func:`~agpipe.energy.band.priced_robot`), so a path it rejected on the battery
    fails here too, now with the model's numbers in the reason."""
    plan = at_model_energy(plan, robot, searched)
    wp = plan.waypoints
    if wp is None or len(wp) == 0:
        return plan
    status, reason = reserve_status(robot, wp.t_s, wp.x, wp.y, wp.energy_j, wp.soc)
    if status is PlanStatus.OK:
        return plan
    return dataclasses.replace(plan, status=status, reason=reason)


def _refine(
    grid: PlanningGrid,
    robot: RobotParams,
    plan: Plan,
    start: tuple[int, int],
    goal: tuple[int, int],
    scenario: Scenario,
) -> Plan:
    """Switching-point optimisation (plans of the paper-shaped planners with switches; not a
    fallback's optimal plan) and optional smoothing."""
    t0 = time.perf_counter()
    refined = plan
    if (
        PlannerName(plan.planner).optimises_switches
        and scenario.optimizer != OptimizerName.NONE
        and refined.ok
        and refined.switch_points
    ):
        refined = switching.optimise_switch_points(
            grid,
            robot,
            refined,
            start,
            goal,
            optimizer=scenario.optimizer,
            evaluations=scenario.evaluations,
            seed=scenario.seed,
        )
    if scenario.smooth and refined.ok:
        refined = smoothing.smooth_plan(grid, robot, refined)
    if refined is plan:
        return plan
    return dataclasses.replace(refined, plan_time_s=plan.plan_time_s + time.perf_counter() - t0)


def error_result(
    scenario: Scenario, err: AgpipeError | str, status: PlanStatus = PlanStatus.ERROR
) -> ScenarioResult:
    """A result row for a scenario that could not be planned at all (bad input)."""
    return ScenarioResult(
        scenario, Plan(status=status, planner=scenario.planner, reason=str(err)), None, None
    )
