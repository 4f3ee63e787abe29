"""Shared fixtures: the real data in ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# AGPIPE_SHARED_DATA: the folder elsewhere (a worktree whose parent has no shared/ beside it)
SHARED_DATA = Path(os.environ.get("AGPIPE_SHARED_DATA") or REPO.parent / "shared" / "data")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Folder of the real DEMs and logs (see ../shared/data/MANIFEST.md)."""
    if not (SHARED_DATA / "MANIFEST.md").exists():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent")
    return SHARED_DATA
