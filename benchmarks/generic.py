"""Generic problems for the kernels: other libraries' cost semantics on the planners' loops.

Benchmark and test helpers (no planner uses them), kept out of ``agpipe/planning/search/``:

* :func:`generic_edge_table`: a drive-edge table (the layout of
  :mod:`agpipe.planning.search.edges`) from per-cell costs, with scikit-image
  ``MCP_Geometric``'s edge cost (the mean of the two cells' costs x the step length) or
  pyastar2d's (the entered cell's cost); one numba pass, as the planners' own table is built;
* :func:`generic_ground_params` and :func:`generic_flight_params`: the loops' parameter vectors
  for those problems (no robot: no take-off counter, no turn limit, no energy terms).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from agpipe.planning.search import params
from agpipe.planning.search.neighbours import DC8, DR8
from agpipe.types import FloatArray

__all__ = ["generic_edge_table", "generic_flight_params", "generic_ground_params"]

_LENGTH8 = np.hypot(DR8, DC8).astype(np.float64)


@njit(cache=True)
def _table(valid: np.ndarray, cost: np.ndarray, mean: bool, cell: float) -> np.ndarray:
    rows, cols = valid.shape
    table = np.full(rows * cols * 8, np.nan)
    for r in range(rows):
        for c in range(cols):
            if not valid[r, c]:
                continue
            u8 = (r * cols + c) * 8
            for k in range(8):
                vr = r + DR8[k]
                vc = c + DC8[k]
                if vr < 0 or vr >= rows or vc < 0 or vc >= cols or not valid[vr, vc]:
                    continue
                if mean:
                    table[u8 + k] = 0.5 * (cost[r, c] + cost[vr, vc]) * cell * _LENGTH8[k]
                else:
                    table[u8 + k] = cost[vr, vc]
    return table


def generic_edge_table(
    valid: np.ndarray,
    node_cost: FloatArray | None = None,
    *,
    mean_cost_times_length: bool = True,
    cell_size: float = 1.0,
) -> FloatArray:
    """The flat ``(rows*cols*8,)`` table of a grid's per-cell costs (``None``: all 1).

    ``mean_cost_times_length``: ``0.5*(c[u] + c[v]) * length`` (scikit-image MCP_Geometric);
    otherwise ``c[v]`` (the entered cell's cost, pyastar2d). ``valid`` False cells have no edge
    (NaN, as off the grid).
    """
    cost = np.ones(valid.shape) if node_cost is None else node_cost
    return _table(  # type: ignore[no-any-return]
        np.ascontiguousarray(valid, dtype=np.bool_),
        np.ascontiguousarray(cost, dtype=np.float64),
        mean_cost_times_length,
        float(cell_size),
    )


def generic_ground_params(hkind: int, h_scale: float, cell: float = 1.0) -> FloatArray:
    """Parameter vector of :func:`agpipe.planning.search.ground.ground_search_ws` for a generic
    cost table, with heuristic ``hkind`` of ``h_scale`` per unit of grid distance."""
    gp = np.zeros(params.G_SIZE, dtype=np.float64)
    gp[params.G_COS_TURN] = -1.0
    gp[params.G_H_SCALE] = h_scale
    gp[params.G_HKIND] = hkind
    gp[params.G_CELL] = cell
    return gp


def generic_flight_params(h_scale: float) -> FloatArray:
    """Parameter vector of :func:`agpipe.planning.search.layered.layered_search_ws` for generic
    voxel costs (levels 1 m apart, edge cost the mean of the two voxels' ``flight_node_cost``
    times the 3D length, no energy terms, no SOC rule), with an admissible heuristic of
    ``h_scale`` per metre."""
    fp = np.zeros(params.F_SIZE, dtype=np.float64)
    fp[params.F_DZ] = 1.0
    fp[params.F_NODE_W] = 1.0
    fp[params.F_H_SCALE] = h_scale
    fp[params.F_HMODE] = params.HMODE_ADMISSIBLE
    fp[params.F_SOC_REF_J] = np.inf
    fp[params.F_H2D_TAKEOFF] = np.inf
    return fp
