"""What the fork server of a planning pool imports once, so that every worker forks ready to plan.

:class:`~agpipe.batch.executor.ProcessPool` names this module in the fork server's ``preload``.
Workers are forked from that server, so what it has loaded they have without paying for it:
the planning stack, numba with its compiler context (about 0.8 s of CPU per process: importing
numba, then its implementations when the first cached kernel loads), the planning kernels'
modules and the MCAP writer. Without it each worker pays those on its first task, all of them at
the same moment, which is start-up a batch on two cores cannot run in parallel.
"""

from __future__ import annotations

import agpipe.batch.tasks  # noqa: F401
from agpipe.outputs import foxglove  # noqa: F401  (MCAP files are on by default)
from agpipe.planning import window  # noqa: F401
from agpipe.planning.search import fields, layered  # noqa: F401  (numba and the kernels)
from agpipe.terrain import surface  # noqa: F401  (the derived layers' kernel)

__all__: list[str] = []


def _load_numba_target() -> None:
    """Load numba's CPU target (its lowering implementations and runtime), which numba
    otherwise does when a process loads its first cached kernel."""
    try:
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()
    except Exception:  # an optimisation only: a numba without this leaves it to each worker
        return


_load_numba_target()
