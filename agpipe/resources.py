"""What the machine has to give (memory), asked once before a large allocation.

A request that cannot fit is refused up front with the numbers (cells, bytes per cell, what is
available) instead of failing inside numpy with a multi-terabyte allocation error or swapping.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["available_memory_bytes", "format_bytes", "memory_shortfall"]

_MEMINFO = Path("/proc/meminfo")


def available_memory_bytes() -> int:
    """Memory this process could still allocate without swapping (bytes): Linux's
    ``MemAvailable``, else the free physical pages, else total physical memory."""
    try:
        for line in _MEMINFO.read_text(encoding="ascii").splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        pages = os.sysconf("SC_AVPHYS_PAGES")
        if pages <= 0:
            pages = os.sysconf("SC_PHYS_PAGES")
        return int(pages) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError):
        return 1 << 62  # no way to tell: do not refuse


def format_bytes(n: float) -> str:
    """``n`` bytes with a binary unit (``2.6 TiB``)."""
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(value) < 1024.0 or unit == "PiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{int(value)} B"
        value /= 1024.0
    return f"{value:.1f} PiB"


def memory_shortfall(need_bytes: float, available: int | None = None) -> str | None:
    """``None`` when ``need_bytes`` fits in the available memory, else the sentence that says
    how much is needed and how much is available."""
    have = available_memory_bytes() if available is None else available
    if need_bytes <= have:
        return None
    return f"needs {format_bytes(need_bytes)} of memory but {format_bytes(have)} is available"
