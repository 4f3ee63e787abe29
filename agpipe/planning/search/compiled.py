"""The numba modules of the search package, imported when a search first uses them.

``edges``, ``ground``, ``layered`` and ``neighbours`` here are handles on
:mod:`agpipe.planning.search.edges`, :mod:`~agpipe.planning.search.ground`,
:mod:`~agpipe.planning.search.layered` and :mod:`~agpipe.planning.search.neighbours`: importing
those loads numba and the cached kernels, about a second of start-up, so the planning modules
take them from here and a process that never searches (the CLI's start-up, a batch's parent)
never pays for it (:mod:`agpipe.lazy`; tested in ``tests/cli/test_startup_imports.py``). The
kernels' constants are in :mod:`agpipe.planning.search.params`, which loads nothing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from agpipe.lazy import lazy_module

if TYPE_CHECKING:
    from agpipe.planning.search import edges, ground, layered, neighbours
else:
    edges = lazy_module("agpipe.planning.search.edges")
    ground = lazy_module("agpipe.planning.search.ground")
    layered = lazy_module("agpipe.planning.search.layered")
    neighbours = lazy_module("agpipe.planning.search.neighbours")

__all__ = ["edges", "ground", "layered", "neighbours"]
