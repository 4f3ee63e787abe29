"""The drive-edge table: every 8-connected ground edge's energy and M-index verdict.

``table[u*8 + k]`` is the cost of the edge from ground node ``u`` in direction ``k`` (the order of
:data:`DR8`/:data:`DC8`): the energy in joules (>= 0) when the M-index allows it, ``-1.0`` when
the M-index rejects it (pitch, roll or step over its limit) and NaN when there is no edge (off
the grid, or either cell is nodata). The search kernels read costs from this table, so the cost
model is evaluated once per edge, and each search touches one contiguous row per node. The table
is built by one numba pass that calls the same two functions numpy code calls
(:func:`agpipe.energy.model.affine_edge_energy`, :func:`mindex_pass`).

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
from numba import njit

from agpipe.planning.search.energy import edge_energy_nb
from agpipe.planning.search.neighbours import DC8, DR8
from agpipe.types import FloatArray

__all__ = [
    "DC8",
    "DR8",
    "EdgeParams",
    "drive_edge_table",
    "least_edge",
    "mindex_ok",
    "mindex_pass",
]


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


def mindex_pass(
    lxy_m: FloatArray | float,
    adh_m: FloatArray | float,
    cross_tan: FloatArray | float,
    tan_pitch: float,
    tan_roll: float,
    max_step_m: float,
    step_span_m: float,
) -> npt.NDArray[np.bool_] | bool:
    """The M-index test itself, on arrays or scalars (numba compiles it for the table kernel):
    pitch, roll, and the step where ``lxy_m`` resolves it, for a rise of ``adh_m = |dh|``.
    False where any input is NaN (every comparison with NaN is False)."""
    step_ok = (adh_m <= max_step_m) | (lxy_m > step_span_m)
    return step_ok & (adh_m <= tan_pitch * lxy_m) & (cross_tan <= tan_roll)  # type: ignore[no-any-return]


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
    ``cross_tan`` (m/m) pass the M-index (:func:`mindex_pass`)."""
    lxy = np.asarray(lxy_m, dtype=np.float64)
    adh = np.abs(np.asarray(dh_m, dtype=np.float64))
    ok = mindex_pass(lxy, adh, np.asarray(cross_tan), tan_pitch, tan_roll, max_step_m, step_span_m)
    return np.asarray(ok, dtype=np.bool_)


_NORM8 = np.hypot(DR8, DC8).astype(np.float64)
# The cross slope of a move is |g . n| with n the unit normal (-dr, -dc)/|d| in (x east, y north)
# terms: x = col, y = -row; so (-dr / |d|) * gx_mean - (dc / |d|) * gy_mean.
_ROLL_X = (-DR8 / _NORM8).astype(np.float64)
_ROLL_Y = (DC8 / _NORM8).astype(np.float64)
_mindex_nb = njit(cache=True, inline="always")(mindex_pass)


@njit(cache=True)
def _table_kernel(
    elev: np.ndarray, gx: np.ndarray, gy: np.ndarray, cell: float, q: np.ndarray
) -> np.ndarray:
    """Each edge's energy or verdict in one pass over the grid and no temporaries. Each ground
    edge is judged once for both ways (length, rise and cross slope are the same; the energy
    differs by the sign of the rise): ``u -> v`` in direction ``k`` and ``v -> u`` in ``7 - k``."""
    rows, cols = elev.shape
    table = np.full(rows * cols * 8, np.nan)
    for r in range(rows):
        for c in range(cols):
            zu = elev[r, c]
            if np.isnan(zu):
                continue
            u8 = (r * cols + c) * 8
            for k in range(4, 8):  # the directions towards later cells; 7 - k comes back
                vr = r + DR8[k]
                vc = c + DC8[k]
                if vr >= rows or vc < 0 or vc >= cols:
                    continue
                dh = elev[vr, vc] - zu
                if np.isnan(dh):
                    continue
                lxy = cell * _NORM8[k]
                mx = 0.5 * (gx[r, c] + gx[vr, vc])
                my = 0.5 * (gy[r, c] + gy[vr, vc])
                cross = abs(mx * _ROLL_X[k] - my * _ROLL_Y[k])
                v8 = (vr * cols + vc) * 8 + 7 - k
                if _mindex_nb(lxy, abs(dh), cross, q[4], q[5], q[6], q[7]):
                    length = np.sqrt(lxy * lxy + dh * dh)
                    extra = q[8] * lxy
                    table[u8 + k] = edge_energy_nb(q[0], q[1], q[2], q[3], length, dh, 1.0) + extra
                    table[v8] = edge_energy_nb(q[0], q[1], q[2], q[3], length, -dh, 1.0) + extra
                else:
                    table[u8 + k] = -1.0
                    table[v8] = -1.0
    return table


def drive_edge_table(
    elev: FloatArray, gx: FloatArray, gy: FloatArray, cell_size_m: float, p: EdgeParams
) -> FloatArray:
    """The flat ``(rows*cols*8,)`` drive-edge table of a ``[row, col]`` elevation grid: 8
    float64 per cell and nothing else (a numba pass over the grid, about 10x the numpy version's
    speed and none of its 80 bytes per cell of temporaries)."""
    q = np.array(
        [
            p.step_j, p.per_m_j, p.up_per_m_j, p.down_per_m_j, p.tan_pitch, p.tan_roll,
            p.max_step_m, p.step_span_m, p.distance_weight_j_per_m,
        ],
        dtype=np.float64,
    )  # fmt: skip
    f64 = np.ascontiguousarray
    return _table_kernel(  # type: ignore[no-any-return]
        f64(elev, dtype=np.float64), f64(gx, dtype=np.float64), f64(gy, dtype=np.float64),
        float(cell_size_m), q,
    )  # fmt: skip


@njit(cache=True)
def least_edge(table: np.ndarray) -> float:
    """The least cost of any edge of a drive-edge table (entries >= 0), or 0 when an edge
    costs nothing or there is none: what the searches need to run on the bucket queue
    (:mod:`agpipe.planning.search.buckets`; 0 keeps them on the heap)."""
    least = np.inf
    for e in table:
        if e >= 0.0 and e < least:
            least = e
    return least if np.isfinite(least) else 0.0
