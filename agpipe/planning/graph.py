"""The planning graph of one terrain: flat arrays, masks and the kernels' parameter vectors.

:class:`PlanningGrid` is computed once per DEM (derived layers, flat views, the flight base) and
reused for every scenario on it; parameter vectors depend on the robot and are cheap to build.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from agpipe.config import RobotParams
from agpipe.energy.model import drive_coefficients, fly_coefficients
from agpipe.planning.search import params
from agpipe.planning.search.compiled import edges
from agpipe.terrain.layers import TerrainLayers, derive_layers, landable_mask
from agpipe.types import FloatArray, Terrain

if TYPE_CHECKING:
    from agpipe.planning.search.edges import EdgeParams

__all__ = [
    "PlanningGrid",
    "Workspace",
    "drive_edge_params",
    "drive_heuristic_scale",
    "flight_levels",
    "flight_params",
    "ground_params",
    "prepare",
]


class Workspace:
    """Scratch arrays of the search kernels, reused across searches on one grid.

    The kernels mark what they touched with a generation stamp, so nothing is cleared between
    searches and a search that expands a few nodes costs nothing for the grid's size.
    """

    def __init__(self, size: int) -> None:
        # 32-bit indices and stamps: half the memory traffic of a search (nodes < 2**31).
        if size >= 2**31:
            raise ValueError(f"a search workspace of {size} nodes exceeds 2**31")
        self.g = np.empty(size, dtype=np.float64)
        self.parent = np.empty(size, dtype=np.int32)
        self.stamp = np.zeros(size, dtype=np.int32)
        self.pos = np.empty(size, dtype=np.int32)
        self.gen = 0

    @property
    def buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(g, parent, stamp, pos)``: the workspace argument of the search kernels."""
        return self.g, self.parent, self.stamp, self.pos

    @property
    def size(self) -> int:
        return int(self.g.shape[0])

    def next_gen(self) -> int:
        self.gen += 1
        return self.gen

    def cost_field(self, n: int) -> FloatArray:
        """Copy of the costs to come of the last search's first ``n`` nodes (inf: unreached)."""
        reached = self.stamp[:n] >= 2 * self.gen
        return np.where(reached, self.g[:n], np.inf)


@dataclass(frozen=True, eq=False)
class PlanningGrid:
    """Flat (row-major) arrays of a terrain for the kernels. ``N = rows*cols`` ground nodes."""

    terrain: Terrain
    layers: TerrainLayers
    elev: FloatArray
    gx: FloatArray
    gy: FloatArray
    base: FloatArray
    rows: int
    cols: int
    _tables: dict[str, npt.NDArray[Any]] = field(default_factory=dict, repr=False)
    _local: threading.local = field(default_factory=threading.local, repr=False)

    def __getstate__(self) -> dict[str, Any]:
        # Caches (edge tables, workspaces) are rebuilt where the grid lands, never shipped.
        state = dict(self.__dict__)
        state["_tables"] = {}
        state.pop("_local", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "_local", threading.local())

    def workspace(self, size: int) -> Workspace:
        """This thread's search workspace with at least ``size`` entries."""
        ws: Workspace | None = getattr(self._local, "workspace", None)
        if ws is None or ws.size < size:
            ws = Workspace(size)
            self._local.workspace = ws
        return ws

    def drive_table(self, robot: RobotParams) -> FloatArray:
        """The drive-edge table of ``robot`` on this terrain (built once per robot)."""
        edge_params = drive_edge_params(robot)
        key = repr(sorted(vars(edge_params).items()))
        table = self._tables.get(key)
        if table is None:
            table = edges.drive_edge_table(
                self.terrain.elevation_m,
                self.gx.reshape(self.rows, self.cols),
                self.gy.reshape(self.rows, self.cols),
                self.cell_size_m,
                edge_params,
            )
            table.flags.writeable = False
            self._tables[key] = table
        return table

    def least_drive_edge(self, robot: RobotParams) -> float:
        """The least energy of any drive edge of ``robot``'s table (0 when one costs nothing):
        > 0 lets the exact searches on it run on the bucket queue (cached like the table)."""
        key = "least:" + repr(sorted(vars(drive_edge_params(robot)).items()))
        least = self._tables.get(key)
        if least is None:
            least = np.array(edges.least_edge(self.drive_table(robot)))
            self._tables[key] = least
        return float(least)

    def drivable_exit(self, robot: RobotParams) -> npt.NDArray[np.bool_]:
        """Flat mask of cells with at least one drive edge out that the M-index allows (cached
        per robot like the table)."""
        key = "exit:" + repr(sorted(vars(drive_edge_params(robot)).items()))
        mask = self._tables.get(key)
        if mask is None:
            mask = np.asarray((self.drive_table(robot).reshape(-1, 8) >= 0.0).any(axis=1))
            mask.flags.writeable = False
            self._tables[key] = mask
        return np.asarray(mask, dtype=np.bool_)

    @property
    def n(self) -> int:
        return self.rows * self.cols

    @property
    def cell_size_m(self) -> float:
        return self.terrain.grid.cell_size_m

    def landable(self, robot: RobotParams) -> npt.NDArray[np.uint8]:
        """Flat uint8 mask of cells where take-off and landing are allowed for ``robot``."""
        return landable_mask(self.layers, robot.limits).ravel().astype(np.uint8)

    def node(self, row: int, col: int) -> int:
        return row * self.cols + col


def prepare(terrain: Terrain, layers: TerrainLayers | None = None) -> PlanningGrid:
    """Derive the layers (unless given) and the flat arrays of ``terrain``."""
    lay = layers if layers is not None else derive_layers(terrain)
    rows, cols = terrain.grid.shape

    def flat(a: FloatArray) -> FloatArray:
        out = np.array(a, dtype=np.float64, order="C").ravel()
        out.flags.writeable = False  # shared by every scenario on this DEM
        return out

    return PlanningGrid(
        terrain=terrain,
        layers=lay,
        elev=flat(terrain.elevation_m),
        gx=flat(np.nan_to_num(lay.gx)),
        gy=flat(np.nan_to_num(lay.gy)),
        base=flat(lay.flight_base_m),
        rows=rows,
        cols=cols,
    )


def flight_levels(robot: RobotParams) -> int:
    """Number of flight levels from clearance to ceiling, ``dz_m`` apart."""
    p = robot.planner
    return math.floor((p.ceiling_agl_m - p.clearance_m) / p.dz_m + 1e-9) + 1


def _heuristic_kind(robot: RobotParams) -> int:
    return params.H_MANHATTAN if robot.planner.heuristic == "manhattan" else params.H_OCTILE


def drive_heuristic_scale(robot: RobotParams, cell_size_m: float) -> float:
    """A lower bound of drive energy per horizontal metre (J/m), so octile distance times it is
    an admissible, consistent heuristic on the 8-connected grid."""
    c = drive_coefficients(robot.energy)
    tan_pitch = math.tan(math.radians(robot.limits.max_pitch_deg))
    bound = (
        c.step_j / (math.sqrt(2.0) * cell_size_m)
        + c.per_m_j
        + c.down_per_m_j * tan_pitch
        + robot.planner.distance_weight_j_per_m
    )
    return max(bound, 0.0)


def drive_edge_params(robot: RobotParams) -> EdgeParams:
    """Energy coefficients and M-index limits of the drive-edge table for ``robot``."""
    c = drive_coefficients(robot.energy)
    lim = robot.limits
    return edges.EdgeParams(
        step_j=c.step_j,
        per_m_j=c.per_m_j,
        up_per_m_j=c.up_per_m_j,
        down_per_m_j=c.down_per_m_j,
        tan_pitch=math.tan(math.radians(lim.max_pitch_deg)),
        tan_roll=math.tan(math.radians(lim.max_roll_deg)),
        max_step_m=lim.max_step_m,
        step_span_m=lim.step_span_m,
        distance_weight_j_per_m=robot.planner.distance_weight_j_per_m,
    )


def ground_params(
    robot: RobotParams, cell_size_m: float, *, takeoff_decision: bool, heuristic: bool = True
) -> FloatArray:
    """Parameter vector of :func:`agpipe.planning.search.ground.ground_search_ws` for ``robot``."""
    lim = robot.limits
    gp = np.zeros(params.G_SIZE, dtype=np.float64)
    gp[params.G_COS_TURN] = (
        -1.0 if lim.max_turn_deg >= 180.0 else math.cos(math.radians(lim.max_turn_deg))
    )
    gp[params.G_H_SCALE] = drive_heuristic_scale(robot, cell_size_m)
    gp[params.G_HKIND] = _heuristic_kind(robot) if heuristic else params.H_ZERO
    gp[params.G_THRESHOLD] = robot.planner.takeoff_threshold if takeoff_decision else 0
    gp[params.G_CELL] = cell_size_m
    return gp


def flight_params(
    robot: RobotParams,
    cell_size_m: float,
    *,
    trap: bool,
    allow_drive: bool,
    h2d_takeoff_m: float = math.inf,
    soc_ref_j: float = math.inf,
) -> FloatArray:
    """Parameter vector of :func:`agpipe.planning.search.layered.layered_search_ws` for ``robot``.

    The admissible heuristic scale is the smaller of the drive and flight lower bounds per metre
    when driving is allowed, the flight bound otherwise; the exact searches add the least climb
    energy to the goal's altitude and, on flight nodes, the least landing edge.
    """
    f = fly_coefficients(robot.energy)
    p = robot.planner
    fp = np.zeros(params.F_SIZE, dtype=np.float64)
    fp[params.F_STEP] = f.step_j
    fp[params.F_PER_M] = f.per_m_j
    fp[params.F_UP] = f.up_per_m_j
    fp[params.F_DOWN] = f.down_per_m_j
    fp[params.F_CLEARANCE] = p.clearance_m
    fp[params.F_DZ] = p.dz_m
    fp[params.F_TRANSFORM] = robot.energy.transform_energy_j
    scale = f.per_m_j
    if allow_drive and not trap:
        scale = min(scale, drive_heuristic_scale(robot, cell_size_m))
    fp[params.F_H_SCALE] = scale
    if not trap:
        # Tighter, still consistent: every edge pays at least min(up) per metre climbed, and a
        # flight node is still to land (transform + the descent of at least the clearance).
        ups = [f.up_per_m_j] + (
            [drive_coefficients(robot.energy).up_per_m_j] if allow_drive else []
        )
        fp[params.F_CLIMB] = max(min(ups), 0.0)
        land_min = robot.energy.transform_energy_j + f.per_m_j * p.clearance_m
        fp[params.F_LAND_MIN] = max(land_min, 0.0)
    fp[params.F_HMODE] = params.HMODE_TRAP if trap else params.HMODE_ADMISSIBLE
    fp[params.F_C_ESCAPE] = p.c_escape_m
    fp[params.F_C_LANDING] = p.c_landing_m
    fp[params.F_EPSILON] = p.epsilon_m
    fp[params.F_SOC_REF_J] = soc_ref_j
    fp[params.F_ALLOW_DRIVE] = 1.0 if allow_drive else 0.0
    fp[params.F_H2D_TAKEOFF] = h2d_takeoff_m
    return fp
