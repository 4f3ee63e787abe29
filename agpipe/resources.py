"""What the machine has to give (memory), asked once before a large allocation.

A request that cannot fit is refused up front with the numbers (cells, bytes per cell, what is
available) instead of failing inside numpy with a multi-terabyte allocation error or swapping.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["available_memory_bytes", "ensure_numba_cache", "format_bytes", "memory_shortfall"]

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


def _writable(folder: Path) -> bool:
    """True when a file can be created in ``folder`` or its nearest existing parent (tried,
    since permission bits do not tell for root or a read-only mount)."""
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not os.access(probe, os.W_OK | os.X_OK):
        return False
    try:
        fd, name = tempfile.mkstemp(dir=probe, prefix=".agpipe-probe-")
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


def ensure_numba_cache(package_dir: Path) -> None:
    """Give numba a cache folder it can write when neither of its own can be written.

    numba caches compiled kernels beside their source (``__pycache__`` in ``package_dir``),
    else in the user's cache folder; with a read-only install and no writable home it refuses
    to compile a ``cache=True`` function at all. Then this points ``NUMBA_CACHE_DIR`` at a
    folder in the temporary folder (set before numba is imported; an explicit setting wins).
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    if _writable(package_dir / "__pycache__"):
        return
    home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    if _writable(Path(home)):
        return
    uid = os.getuid() if hasattr(os, "getuid") else 0
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(tempfile.gettempdir(), f"agpipe-numba-{uid}")
