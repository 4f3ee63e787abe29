"""agpipe.files: atomic writes get the umask's mode (not mkstemp's 0600); a held folder lock
refuses a second holder at once."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from agpipe.errors import ScenarioError
from agpipe.files import atomic_path, exclusive_lock


def test_atomic_file_is_0644_under_the_usual_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "report.md") as tmp:
            tmp.write_text("# report\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "report.md").stat().st_mode) == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]


def test_second_holder_of_a_lock_gets_the_busy_error(tmp_path: Path) -> None:
    lock = tmp_path / "out" / ".lock"
    # flock locks belong to the open file, so a second open conflicts even in one process.
    with (
        exclusive_lock(lock, ScenarioError("first")),
        pytest.raises(ScenarioError, match="busy"),
        exclusive_lock(lock, ScenarioError("busy")),
    ):
        pass
    with exclusive_lock(lock, ScenarioError("free again")):
        assert lock.is_file()
