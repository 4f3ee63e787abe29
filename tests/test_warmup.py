"""The kernels are compiled before planning starts, with one line when numba compiles
(agpipe.warmup); a warm cache says nothing."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from agpipe import warmup
from agpipe.planning.names import PlannerName

REPO = Path(__file__).resolve().parents[1]


def test_the_warm_up_plan_drives_flies_and_switches() -> None:
    plan = warmup.plan_tiny(PlannerName.HYBRID_ENERGY)
    assert plan.ok
    assert plan.drive_distance_m > 0 and plan.fly_distance_m > 0  # both kernels' edges
    assert plan.n_switches >= 2


def test_one_line_when_numba_compiles_and_none_when_cached(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    @njit  # a fresh function: compiles on its first call, never again in this process
    def fresh(x: np.ndarray) -> float:
        return float(x.sum())

    said: list[str] = []
    monkeypatch.setattr(warmup, "kernel_cache_dir", lambda: tmp_path)  # a marker of its own
    monkeypatch.setattr(warmup, "plan_tiny", lambda planner: fresh(np.ones(3)))
    took = warmup.ensure_compiled(["hybrid-energy", "hybrid-energy"], said.append)
    assert took is not None and took > 0
    assert len(said) == 1 and said[0].startswith("compiling the planner's numba kernels once")
    said.clear()
    assert warmup.ensure_compiled(["hybrid-energy"], said.append) is None
    assert said == []
    assert (tmp_path / "agpipe-warm-up.json").is_file()  # the next process skips the plan


def test_a_recorded_warm_up_is_skipped_until_a_kernel_loses_its_cache(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(warmup, "kernel_cache_dir", lambda: tmp_path)
    warmup.ensure_compiled(["hybrid-energy"])
    ran: list[str] = []
    monkeypatch.setattr(warmup, "plan_tiny", ran.append)
    assert warmup.ensure_compiled(["hybrid-energy"]) is None and ran == []
    monkeypatch.setattr(warmup, "_has_entry", lambda dispatcher: False)  # source changed
    warmup.ensure_compiled(["hybrid-energy"])
    assert ran == ["hybrid-energy"]


def test_unknown_planner_names_are_left_to_the_caller(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(warmup, "kernel_cache_dir", lambda: tmp_path)
    ran: list[str] = []
    monkeypatch.setattr(warmup, "plan_tiny", ran.append)
    assert warmup.ensure_compiled(["no-such-planner", "optimal"], None) is None
    assert ran == ["optimal"]


def test_every_kernel_module_is_listed() -> None:
    """A new cache=True kernel module must be in KERNEL_MODULES, or the warm-up and
    cold_kernels would not know it."""
    listed = set(warmup.KERNEL_MODULES)
    for path in (REPO / "agpipe").rglob("*.py"):
        if re.search(r"njit\([^)]*cache=True", path.read_text(encoding="utf-8")):
            rel = path.relative_to(REPO).with_suffix("")
            assert ".".join(rel.parts) in listed, path


def test_plan_with_cached_kernels_prints_no_compile_line(tmp_path: Path) -> None:
    warmup.ensure_compiled(["hybrid-energy"])  # this process's cache is the checkout's
    agpipe = Path(sys.executable).with_name("agpipe")
    out = subprocess.run(
        [
            str(agpipe), "plan", "--dem", str(REPO / "sample_data" / "dem.tif"),
            "--start", "396032.5,3796697.5", "--goal", "396202.5,3796797.5",
            "--robot", str(REPO / "sample_data" / "robots" / "paper.toml"),
            "--out", str(tmp_path / "p"), "--optimizer", "none",
        ],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "compiling" not in out.stderr and "planned in" in out.stdout
