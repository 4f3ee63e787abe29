"""Second statements of the drive graph, for tests and for benchmarks against other libraries.

:func:`edge_list` unpacks a drive-edge table into explicit ``src -> dst`` edges with the
geometry (pitch, roll, step) recomputed independently from cell coordinates, and
:func:`table_to_csr` turns a table into a CSR matrix for :func:`scipy.sparse.csgraph.dijkstra`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy import sparse

from agpipe.planning.graph import PlanningGrid
from agpipe.planning.search.neighbours import DC8, DR8
from agpipe.types import FloatArray

__all__ = ["EdgeList", "edge_list", "table_to_csr"]

IntArray = npt.NDArray[np.int64]


class EdgeList(NamedTuple):
    """Directed drive edges that exist (both cells valid), with the table's cost."""

    src: IntArray
    dst: IntArray
    cost: FloatArray  # table entry: energy (J) or -1.0 when the M-index rejects the edge
    length_m: FloatArray  # 3D length
    dh_m: FloatArray
    pitch_deg: FloatArray
    roll_deg: FloatArray


def edge_list(grid: PlanningGrid, table: FloatArray) -> EdgeList:
    rows, cols = grid.rows, grid.cols
    u = np.repeat(np.arange(grid.n, dtype=np.int64), 8)
    k = np.tile(np.arange(8), grid.n)
    keep = ~np.isnan(table)
    u, k = u[keep], k[keep]
    ur, uc = np.divmod(u, cols)
    vr, vc = ur + DR8[k], uc + DC8[k]
    assert np.all((vr >= 0) & (vr < rows) & (vc >= 0) & (vc < cols))
    v = vr * cols + vc
    cell = grid.cell_size_m
    # World coordinates: x grows with col, y shrinks with row.
    dx = (vc - uc) * cell
    dy = -(vr - ur) * cell
    lxy = np.hypot(dx, dy)
    dh = grid.elev[v] - grid.elev[u]
    gx = 0.5 * (grid.gx[u] + grid.gx[v])
    gy = 0.5 * (grid.gy[u] + grid.gy[v])
    # Cross slope: the gradient component perpendicular to the move.
    cross = np.abs(gx * (-dy / lxy) + gy * (dx / lxy))
    return EdgeList(
        src=u,
        dst=v,
        cost=table[keep],
        length_m=np.hypot(lxy, dh),
        dh_m=dh,
        pitch_deg=np.degrees(np.arctan(np.abs(dh) / lxy)),
        roll_deg=np.degrees(np.arctan(cross)),
    )


def table_to_csr(table: FloatArray, n: int, cols: int) -> sparse.csr_matrix:
    """The allowed edges of a drive-edge table as a CSR matrix (zero costs stored as 1e-12,
    since csgraph drops explicit zeros)."""
    u = np.repeat(np.arange(n, dtype=np.int64), 8)
    k = np.tile(np.arange(8), n)
    ok = table >= 0.0
    u, k = u[ok], k[ok]
    v = u + DR8[k] * cols + DC8[k]
    w = np.where(table[ok] > 0.0, table[ok], 1e-12)
    return sparse.csr_matrix((w, (u, v)), shape=(n, n))
