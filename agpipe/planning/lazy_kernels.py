"""The numba modules of the planner, imported when a search first uses them.

``E`` (:mod:`agpipe.planning.edges`) and ``K`` (:mod:`agpipe.planning.kernels`) load numba and
the cached kernels, about a second of start-up: the planning modules take them from here, so a
process that never searches (the CLI's start-up, a batch's parent) never pays for it
(:mod:`agpipe.lazy`; tested in ``tests/cli/test_startup_imports.py``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from agpipe.lazy import lazy_module

if TYPE_CHECKING:
    from agpipe.planning import edges as E
    from agpipe.planning import kernels as K
else:
    E = lazy_module("agpipe.planning.edges")
    K = lazy_module("agpipe.planning.kernels")

__all__ = ["E", "K"]
