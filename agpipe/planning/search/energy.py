"""The energy model's edge formula, compiled inline for the kernels.

:func:`agpipe.energy.model.affine_edge_energy` is the formula's one home; ``edge_energy_nb`` is
that same function compiled by numba and inlined where it is called, so every edge a search
prices (the drive-edge table, and the flight, take-off and landing edges of the layered loop)
runs the formula the numpy path recomputation runs.
"""

from __future__ import annotations

from numba import njit

from agpipe.energy.model import affine_edge_energy

__all__ = ["edge_energy_nb"]

edge_energy_nb = njit(cache=True, inline="always")(affine_edge_energy)
