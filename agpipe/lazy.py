"""Lazy re-exports for a package's ``__init__`` (PEP 562 module ``__getattr__``).

A package that lists its public names with the module each one lives in (its one home) gets a
``__getattr__`` that imports the home on the first use of a name and caches the value in the
package, so importing the package loads none of the heavy modules it re-exports. Standard
library only: ``import agpipe`` must stay cheap.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from importlib import import_module
from typing import Any

__all__ = ["lazy_getattr"]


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
