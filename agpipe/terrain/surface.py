"""The surface layers of a DEM in one numba pass: gradients, slope, aspect, roughness.

Bit-identical to the numpy formulation it replaced (``np.gradient``, ``np.degrees(np.arctan(
np.hypot(gx, gy)))``, ``np.degrees(np.arctan2(-gx, -gy)) % 360`` and the 3x3 plane residual,
compared on every shared DEM) at 2.5-3x its speed and with none of its temporaries. Imported
by :func:`agpipe.terrain.layers.derive_layers` when layers are derived, so processes that
never derive layers do not load numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["surface_layers"]


@njit(cache=True)
def surface_layers(
    f: np.ndarray, valid: np.ndarray, cell: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``gx, gy, slope_deg, aspect_deg, roughness_m`` (the order of
    :data:`agpipe.terrain.layers.SURFACE_LAYERS`) of the filled grid ``f`` in one pass (NaN where
    not ``valid``). The gradients are ``np.gradient``'s (central differences inside, one-sided
    at the edges); the roughness is the RMS over the 3x3 neighbourhood (edge cells repeated)
    of each neighbour's height above the plane through the centre with the local gradient."""
    rows, cols = f.shape
    gx = np.empty((rows, cols))
    gy = np.empty((rows, cols))
    slope = np.empty((rows, cols))
    aspect = np.empty((rows, cols))
    rough = np.empty((rows, cols))
    to_deg = 180.0 / np.pi
    for r in range(rows):
        r0 = max(r - 1, 0)
        r1 = min(r + 1, rows - 1)
        for c in range(cols):
            c0 = max(c - 1, 0)
            c1 = min(c + 1, cols - 1)
            if 0 < c < cols - 1:
                ddc = (f[r, c + 1] - f[r, c - 1]) / (2.0 * cell)
            else:
                ddc = (f[r, c1] - f[r, c0]) / cell
            if 0 < r < rows - 1:
                ddr = (f[r + 1, c] - f[r - 1, c]) / (2.0 * cell)
            else:
                ddr = (f[r1, c] - f[r0, c]) / cell
            x = ddc
            y = -ddr
            res = 0.0
            for dr in range(-1, 2):
                rr = min(max(r + dr, 0), rows - 1)
                for dc in range(-1, 2):
                    cc = min(max(c + dc, 0), cols - 1)
                    plane = f[r, c] + x * (dc * cell) + y * (-dr * cell)
                    d = f[rr, cc] - plane
                    res += d * d
            if valid[r, c]:
                gx[r, c] = x
                gy[r, c] = y
                slope[r, c] = np.arctan(np.hypot(x, y)) * to_deg
                aspect[r, c] = (np.arctan2(-x, -y) * to_deg) % 360.0
                rough[r, c] = np.sqrt(res / 9.0)
            else:
                gx[r, c] = gy[r, c] = slope[r, c] = aspect[r, c] = rough[r, c] = np.nan
    return gx, gy, slope, aspect, rough
