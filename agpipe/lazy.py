"""Modules imported on first use, so that start-up pays only for what a command runs.

``agpipe plan`` spends most of its start-up importing libraries (numba alone is about 0.4 s
of CPU, more than the rest of the command's imports together). The planning kernels are numba
functions, so every module that defines one imports numba; the modules that merely *call*
kernels import them through :func:`lazy_module` instead, and numba is imported when the first
search runs, not when the command starts (a plan refused before any search, ``--help`` and the
commands that never plan do not import it at all)::

    if TYPE_CHECKING:  # mypy sees the real module
        from agpipe.planning import kernels as K
    else:
        K = lazy_module("agpipe.planning.kernels")

Each attribute read is looked up on the real module (imported through the import system's
per-module lock on the first read, so it is thread-safe), so a name patched on the real module,
as tests do, is seen through the stand-in too. A read costs about a microsecond more than a
module attribute: use it for calls per search, not per cell.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

__all__ = ["lazy_module"]


class _LazyModule(types.ModuleType):
    """Stands for module ``__name__`` until an attribute is read, then imports it."""

    def __getattr__(self, attr: str) -> Any:
        # Called for every name a ModuleType does not have itself (all the module's names).
        if attr.startswith("__"):
            raise AttributeError(attr)
        # import_module waits for a module another thread is still importing.
        return getattr(importlib.import_module(self.__name__), attr)

    def __repr__(self) -> str:
        return f"<lazy module {self.__name__!r}>"


def lazy_module(name: str) -> types.ModuleType:
    """A stand-in for module ``name`` that imports it on the first attribute read (already
    imported modules are returned as they are)."""
    loaded = sys.modules.get(name)
    return loaded if loaded is not None else _LazyModule(name)
