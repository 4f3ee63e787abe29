"""A plain-numpy statement of the drive graph, independent of the numba kernels.

It builds every drive edge of the 8-connected grid with its M-index verdict and energy, so tests
can check the kernels against a second implementation (and scipy's Dijkstra), and benchmarks can
hand the very same costs to other libraries.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import sparse

from agpipe.planning import kernels as K
from agpipe.planning.graph import PlanningGrid
from agpipe.types import FloatArray

__all__ = ["DriveEdges", "drive_edges", "drive_matrix", "edge_pitch_roll_deg"]

IntArray = npt.NDArray[np.int64]


class DriveEdges(NamedTuple):
    """All directed drive edges ``src -> dst`` with their energy (J) and M-index verdict."""

    src: IntArray
    dst: IntArray
    energy_j: FloatArray
    feasible: npt.NDArray[np.bool_]
    pitch_deg: FloatArray
    roll_deg: FloatArray
    step_m: FloatArray


def edge_pitch_roll_deg(
    z_u: FloatArray,
    z_v: FloatArray,
    gx_mean: FloatArray,
    gy_mean: FloatArray,
    dr: FloatArray,
    dc: FloatArray,
    cell: float,
) -> tuple[FloatArray, FloatArray]:
    """Pitch (along the move) and roll (across it) of drive edges, degrees."""
    norm = np.hypot(dr, dc)
    lxy = cell * norm
    pitch = np.degrees(np.arctan(np.abs(z_v - z_u) / lxy))
    ux, uy = dc / norm, -dr / norm
    roll = np.degrees(np.arctan(np.abs(gx_mean * uy - gy_mean * ux)))
    return pitch, roll


def drive_edges(
    grid: PlanningGrid, gp: FloatArray, node_cost: FloatArray | None = None
) -> DriveEdges:
    """Every drive edge between valid cells, costed with the parameter vector ``gp``."""
    rows, cols = grid.rows, grid.cols
    r, c = np.divmod(np.arange(grid.n, dtype=np.int64), cols)
    srcs, dsts, es, fs, ps, rs, ss = [], [], [], [], [], [], []
    cell = gp[K.G_CELL]
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            vr, vc = r + dr, c + dc
            inside = (vr >= 0) & (vr < rows) & (vc >= 0) & (vc < cols)
            u = np.flatnonzero(inside)
            v = vr[inside] * cols + vc[inside]
            ok = np.isfinite(grid.elev[u]) & np.isfinite(grid.elev[v])
            u, v = u[ok], v[ok]
            zu, zv = grid.elev[u], grid.elev[v]
            dh = zv - zu
            norm = np.sqrt(float(dr * dr + dc * dc))
            lxy = cell * norm
            gxm = 0.5 * (grid.gx[u] + grid.gx[v])
            gym = 0.5 * (grid.gy[u] + grid.gy[v])
            cross = np.abs(gxm * (-dr / norm) - gym * (dc / norm))
            feasible = (
                (np.abs(dh) <= gp[K.G_MAX_STEP])
                & (np.abs(dh) <= gp[K.G_TAN_PITCH] * lxy)
                & (cross <= gp[K.G_TAN_ROLL])
            )
            e = gp[K.G_STEP] + gp[K.G_PER_M] * np.sqrt(lxy * lxy + dh * dh)
            e = e + gp[K.G_UP] * np.maximum(dh, 0.0) - gp[K.G_DOWN] * np.minimum(dh, 0.0)
            e = np.maximum(e, 0.0) + gp[K.G_DIST_W] * lxy
            if node_cost is not None:
                e = e + gp[K.G_NODE_W] * 0.5 * (node_cost[u] + node_cost[v]) * lxy
                e = e + gp[K.G_ENTER_W] * node_cost[v]
            pitch, roll = edge_pitch_roll_deg(
                zu, zv, gxm, gym, np.full(u.shape, float(dr)), np.full(u.shape, float(dc)), cell
            )
            srcs.append(u)
            dsts.append(v)
            es.append(e)
            fs.append(feasible)
            ps.append(pitch)
            rs.append(roll)
            ss.append(np.abs(dh))
    return DriveEdges(*(np.concatenate(a) for a in (srcs, dsts, es, fs, ps, rs, ss)))


def drive_matrix(
    grid: PlanningGrid, gp: FloatArray, node_cost: FloatArray | None = None
) -> sparse.csr_matrix:
    """The feasible drive edges as a CSR matrix for :func:`scipy.sparse.csgraph.dijkstra`.

    Zero-energy edges are stored as a tiny positive value, since csgraph drops explicit zeros.
    """
    edges = drive_edges(grid, gp, node_cost)
    f = edges.feasible
    w = np.where(edges.energy_j[f] > 0.0, edges.energy_j[f], 1e-12)
    return sparse.csr_matrix((w, (edges.src[f], edges.dst[f])), shape=(grid.n, grid.n))
