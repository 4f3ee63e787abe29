"""The memory bound of a plan and the refusal when a plan would not fit."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.errors import PlanningError
from agpipe.planning.memory import MEMORY_ENV, check_plan_fits, plan_memory_bytes
from tests.cli.test_plan_cli import X0, Y0, write_plateau_tif


def test_bound_grows_with_cells_and_levels() -> None:
    assert plan_memory_bytes(100, 100, 10) == 10_000 * (177 + 20 * 11)
    assert plan_memory_bytes(100, 100, 0) < plan_memory_bytes(100, 100, 5)


def test_refusal_names_the_memory_needed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(MEMORY_ENV, "1")
    check_plan_fits(1000, 1000, 10, "small.tif")  # 0.45 GB fits in 1 GB
    with pytest.raises(PlanningError, match=r"big.tif: .* needs about 4.0 GB .* 1.0 GB"):
        check_plan_fits(10_000, 1000, 10, "big.tif")


def test_plan_that_does_not_fit_exits_2_with_one_error_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    dem = write_plateau_tif(tmp_path / "dem.tif")
    monkeypatch.setenv(MEMORY_ENV, "0.0001")
    result = CliRunner().invoke(
        app,
        [
            "plan", "--dem", str(dem), "--out", str(tmp_path / "out"), "--planner", "optimal",
            "--start", f"{X0 + 55},{Y0 - 55}", "--goal", f"{X0 + 500},{Y0 - 500}",
        ],
    )  # fmt: skip
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "needs about" in lines[0]
    assert not (tmp_path / "out" / "summary.parquet").exists()
