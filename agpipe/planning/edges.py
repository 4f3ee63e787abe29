"""The drive-edge table: every 8-connected ground edge's energy and M-index verdict, in numpy.

``table[u*8 + k]`` is the cost of the edge from ground node ``u`` in direction ``k`` (the order of
:data:`DR8`/:data:`DC8`): the energy in joules (>= 0) when the M-index allows it, ``-1.0`` when
the M-index rejects it (pitch, roll or step over its limit) and NaN when there is no edge (off
the grid, or either cell is nodata). The search kernels read costs from this table, so the cost
model is stated once, vectorised, and each search touches one contiguous row per node.

M-index of a drive edge ``u -> v`` with horizontal length ``L`` and rise ``dh``
(:func:`mindex_ok`, the one statement of it): pitch ``atan(|dh|/L)`` (the slope along the move),
roll ``atan(|g x d|)`` with ``g`` the mean terrain gradient of the two cells and ``d`` the unit
direction of the move (the slope across it), both in degrees of terrain slope whatever the cell
size; the step ``|dh|`` only on moves with ``L <= step_span_m``: a step is a rise over a short
distance, which a move longer than that cannot resolve (its rise is a slope, which the pitch
limit already judges), so a coarse DEM neither sees nor fakes steps.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from agpipe.energy.model import EdgeCoefficients, edge_energy
from agpipe.planning.neighbours import DC8, DR8
from agpipe.types import FloatArray

__all__ = ["DC8", "DR8", "EdgeParams", "drive_edge_table", "generic_edge_table", "mindex_ok"]


class EdgeParams:
    """The energy coefficients and M-index limits a drive-edge table is built from."""

    def __init__(
        self,
        *,
        step_j: float,
        per_m_j: float,
        up_per_m_j: float,
        down_per_m_j: float,
        tan_pitch: float,
        tan_roll: float,
        max_step_m: float,
        step_span_m: float = 1.0,
        distance_weight_j_per_m: float = 0.0,
    ) -> None:
        self.step_j = step_j
        self.per_m_j = per_m_j
        self.up_per_m_j = up_per_m_j
        self.down_per_m_j = down_per_m_j
        self.tan_pitch = tan_pitch
        self.tan_roll = tan_roll
        self.max_step_m = max_step_m
        self.step_span_m = step_span_m
        self.distance_weight_j_per_m = distance_weight_j_per_m


def mindex_ok(
    lxy_m: FloatArray | float,
    dh_m: FloatArray | float,
    cross_tan: FloatArray | float,
    *,
    tan_pitch: float,
    tan_roll: float,
    max_step_m: float,
    step_span_m: float,
) -> npt.NDArray[np.bool_]:
    """Whether drive moves of horizontal length ``lxy_m`` rising ``dh_m`` with cross slope
    ``cross_tan`` (m/m) pass the M-index: pitch, roll, and the step where ``lxy_m`` resolves it
    (``<= step_span_m``). False where any input is NaN."""
    lxy = np.asarray(lxy_m, dtype=np.float64)
    adh = np.abs(np.asarray(dh_m, dtype=np.float64))
    step_ok = (adh <= max_step_m) | (lxy > step_span_m)
    ok = step_ok & (adh <= tan_pitch * lxy) & (np.asarray(cross_tan) <= tan_roll)
    return np.asarray(ok, dtype=np.bool_)


def _shifted(a: FloatArray, dr: int, dc: int, fill: float) -> FloatArray:
    """``out[r, c] = a[r + dr, c + dc]`` with ``fill`` off the grid."""
    out = np.full_like(a, fill)
    rows, cols = a.shape
    r0, r1 = max(0, -dr), min(rows, rows - dr)
    c0, c1 = max(0, -dc), min(cols, cols - dc)
    out[r0:r1, c0:c1] = a[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
    return out


def drive_edge_table(
    elev: FloatArray, gx: FloatArray, gy: FloatArray, cell_size_m: float, p: EdgeParams
) -> FloatArray:
    """The flat ``(rows*cols*8,)`` drive-edge table of a ``[row, col]`` elevation grid."""
    rows, cols = elev.shape
    table = np.empty((rows, cols, 8), dtype=np.float64)
    coeffs = EdgeCoefficients(p.step_j, p.per_m_j, p.up_per_m_j, p.down_per_m_j)
    for k in range(8):
        dr, dc = int(DR8[k]), int(DC8[k])
        zv = _shifted(elev, dr, dc, np.nan)
        gxv = _shifted(gx, dr, dc, 0.0)
        gyv = _shifted(gy, dr, dc, 0.0)
        norm = float(np.hypot(dr, dc))
        lxy = cell_size_m * norm
        dh = zv - elev
        cross = np.abs(0.5 * (gx + gxv) * (-dr / norm) - 0.5 * (gy + gyv) * (dc / norm))
        ok = mindex_ok(
            lxy,
            dh,
            cross,
            tan_pitch=p.tan_pitch,
            tan_roll=p.tan_roll,
            max_step_m=p.max_step_m,
            step_span_m=p.step_span_m,
        )
        e = edge_energy(coeffs, np.sqrt(lxy * lxy + dh * dh), dh)
        e = e + p.distance_weight_j_per_m * lxy
        e = np.where(ok, e, -1.0)
        table[:, :, k] = np.where(np.isnan(dh), np.nan, e)
    return table.reshape(-1)


def generic_edge_table(
    valid: np.ndarray,
    node_cost: FloatArray | None = None,
    *,
    mean_cost_times_length: bool = True,
    cell_size: float = 1.0,
) -> FloatArray:
    """A table for cost fields of other libraries' semantics (benchmarks and tests).

    ``mean_cost_times_length``: ``0.5*(c[u] + c[v]) * length`` (scikit-image MCP_Geometric);
    otherwise ``c[v]`` (the entered cell's cost, pyastar2d). ``valid`` False cells have no edge.
    """
    rows, cols = valid.shape
    cost = np.ones(valid.shape) if node_cost is None else node_cost
    cost = np.where(valid, cost, np.nan)
    table = np.empty((rows, cols, 8), dtype=np.float64)
    for k in range(8):
        dr, dc = int(DR8[k]), int(DC8[k])
        cv = _shifted(cost, dr, dc, np.nan)
        if mean_cost_times_length:
            table[:, :, k] = 0.5 * (cost + cv) * cell_size * float(np.hypot(dr, dc))
        else:
            table[:, :, k] = cv + 0.0 * cost
    return table.reshape(-1)
