"""agpipe.outputs: the plan folder layout (written, and read back by :func:`read_plan`) and the
viewer files. ``read_plan`` is imported on first use, so that importing a viewer writer does not
load pyarrow."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from agpipe.outputs.parquet import read_plan

__all__ = ["read_plan", "read_summary"]


def __getattr__(name: str) -> Any:
    if name in ("read_plan", "read_summary"):
        from agpipe.outputs import parquet

        return getattr(parquet, name)
    raise AttributeError(f"module 'agpipe.outputs' has no attribute {name!r}")
