"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# The benchmark helpers (benchmarks/cost_search.py, generic.py) are imported as the scripts
# import them, from the benchmarks/ folder: numba's cache of a module's kernels is keyed by its
# file and does not load under another module name.
if str(REPO / "benchmarks") not in sys.path:
    sys.path.insert(0, str(REPO / "benchmarks"))
# AGPIPE_SHARED_DATA: the folder elsewhere (a worktree whose parent has no shared/ beside it)
SHARED_DATA = Path(os.environ.get("AGPIPE_SHARED_DATA") or REPO.parent / "shared" / "data")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Folder of the real DEMs and logs (see ../shared/data/MANIFEST.md)."""
    if not (SHARED_DATA / "MANIFEST.md").exists():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent")
    return SHARED_DATA
