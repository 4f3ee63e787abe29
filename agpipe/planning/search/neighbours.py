"""The one neighbour table of every edge of the search graphs.

Direction ``k`` of a ground cell ``(r, c)`` is the neighbour ``(r + DR8[k], c + DC8[k])``. The
order fixes the layout of every drive-edge table (``table[u*8 + k]`` is the edge from cell ``u``
in direction ``k``) and is used by the kernels, the edge tables, the cost fields, the planners
and the tests. It is antisymmetric: direction ``7 - k`` is the opposite of ``k``
(:data:`REVERSE8`), so the edge into ``u`` from its neighbour in direction ``k`` is that
neighbour's edge ``7 - k``.

Flight edges use the same table plus the column itself (``DR9``/``DC9``: the 8 directions, then
``(0, 0)``): a flight node joins the levels ``k - 1 .. k + 1`` of those 9 columns (26
neighbours); take-off and landing edges stay in the column.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from agpipe.planning.search.params import H_CHEBYSHEV, H_MANHATTAN, H_OCTILE

__all__ = [
    "DC8",
    "DC9",
    "DIAGONAL8",
    "DR8",
    "DR9",
    "REVERSE8",
    "h2d_cells",
    "offsets8",
]

DR8: npt.NDArray[np.int64] = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
DC8: npt.NDArray[np.int64] = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)
REVERSE8: npt.NDArray[np.int64] = 7 - np.arange(8, dtype=np.int64)
DIAGONAL8: npt.NDArray[np.bool_] = (DR8 != 0) & (DC8 != 0)
DR9: npt.NDArray[np.int64] = np.append(DR8, 0)
DC9: npt.NDArray[np.int64] = np.append(DC8, 0)

_SQRT2 = float(np.sqrt(2.0))


def offsets8(cols: int) -> npt.NDArray[np.int64]:
    """Flat index offsets ``DR8*cols + DC8`` of the 8 neighbours on a grid ``cols`` wide."""
    return DR8 * int(cols) + DC8


@njit(cache=True, inline="always")
def h2d_cells(dr: float, dc: float, kind: int) -> float:
    """Horizontal grid distance in cells between two cells ``dr`` rows and ``dc`` cols apart."""
    a = abs(dr)
    b = abs(dc)
    if kind == H_OCTILE:
        lo = min(a, b)
        return max(a, b) - lo + _SQRT2 * lo
    if kind == H_MANHATTAN:
        return a + b
    if kind == H_CHEBYSHEV:
        return max(a, b)
    return 0.0
