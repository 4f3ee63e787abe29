"""agpipe: energy-aware drive/fly path planning and log analysis for air-ground robots."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("agpipe")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]

# Before numba is imported anywhere: a read-only install without a writable home still plans.
from pathlib import Path as _Path

from agpipe.resources import ensure_numba_cache as _ensure_numba_cache

_ensure_numba_cache(_Path(__file__).parent / "planning")
