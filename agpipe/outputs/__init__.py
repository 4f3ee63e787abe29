"""agpipe.outputs: the plan folder layout (written, and read back by :func:`read_plan`) and the
viewer files. ``read_plan`` is imported on first use, so that importing a viewer writer does not
load pyarrow."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from agpipe.outputs.parquet import read_plan

__all__ = ["read_plan"]


def __getattr__(name: str) -> Any:
    if name == "read_plan":
        from agpipe.outputs.parquet import read_plan

        return read_plan
    raise AttributeError(f"module 'agpipe.outputs' has no attribute {name!r}")
