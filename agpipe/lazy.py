"""Imports on first use, so that start-up pays only for what a command runs. Standard library
only: ``import agpipe`` must stay cheap.

* :func:`lazy_getattr`: lazy re-exports for a package's ``__init__`` (PEP 562 module
  ``__getattr__``). A package that lists its public names with the module each one lives in (its
  one home) gets a ``__getattr__`` that imports the home on the first use of a name and caches
  the value in the package, so importing the package loads none of the heavy modules it
  re-exports.
* :func:`lazy_module`: a stand-in for a module, imported on the first attribute read. The
  planning kernels are numba functions, so every module that defines one imports numba (about
  0.4 s of CPU, more than the rest of ``agpipe plan``'s imports together); the modules that
  merely *call* kernels import them through it, and numba is imported when the first search
  runs, not when the command starts (``--help``, bad input, the commands that never plan and a
  batch's own process do not import it at all)::

      if TYPE_CHECKING:  # mypy sees the real module
          from agpipe.planning.search import layered
      else:
          layered = lazy_module("agpipe.planning.search.layered")

  Each attribute read is looked up on the real module (imported through the import system's
  per-module lock on the first read, so it is thread-safe), so a name patched on the real
  module, as tests do, is seen through the stand-in too. A read costs about a microsecond more
  than a module attribute: use it for calls per search, not per cell.
"""

from __future__ import annotations

import sys
import types
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ["lazy_getattr", "lazy_module"]


def lazy_getattr(package: str, homes: Mapping[str, str]) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package`` (its ``__name__``), whose public names live in
    the modules ``homes`` maps them to; other names raise :class:`AttributeError`."""

    def __getattr__(name: str) -> Any:  # noqa: N807 (the module hook's own name)
        home = homes.get(name)
        if home is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(home), name)
        setattr(sys.modules[package], name, value)  # the next use is a plain attribute
        return value

    return __getattr__


class _LazyModule(types.ModuleType):
    """Stands for module ``__name__`` until an attribute is read, then imports it."""

    def __getattr__(self, attr: str) -> Any:
        # Called for every name a ModuleType does not have itself (all the module's names).
        if attr.startswith("__"):
            raise AttributeError(attr)
        # import_module waits for a module another thread is still importing.
        return getattr(import_module(self.__name__), attr)

    def __repr__(self) -> str:
        return f"<lazy module {self.__name__!r}>"


def lazy_module(name: str) -> types.ModuleType:
    """A stand-in for module ``name`` that imports it on the first attribute read (already
    imported modules are returned as they are)."""
    loaded = sys.modules.get(name)
    return loaded if loaded is not None else _LazyModule(name)
