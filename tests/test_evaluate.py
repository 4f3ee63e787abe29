"""``agpipe evaluate`` end to end on a small generated DEM (3 seeds): report, CSV and figures."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.evaluate import ExperimentSpec, RunRecord, select_regions, wilcoxon_vs
from agpipe.planning.optimise import OPTIMIZERS

runner = CliRunner()


def write_two_level_dem(path: Path, n: int = 96) -> Path:
    """Low ground (100 m) in the west, high ground (400 m) in the east joined by a ramp, with
    cliff-ringed plateaus on both sides so that the hybrid planner takes off."""
    rr, cc = np.mgrid[0:n, 0:n]
    z = 100.0 + 300.0 / (1.0 + np.exp(-(cc - n / 2) / 4.0))
    for r, c in [(16, 16), (16, 72), (48, 20), (48, 76), (80, 16), (80, 72), (30, 44), (66, 50)]:
        z[np.hypot(rr - r, cc - c) <= 5] += 40.0
    with rasterio.open(
        path, "w", driver="GTiff", height=n, width=n, count=1, dtype="float64",
        crs="EPSG:32611", transform=from_origin(400_000.0, 3_800_000.0, 12.0, 12.0),
    ) as dst:  # fmt: skip
        dst.write(z, 1)
    return path


SMALL = [
    "--seeds",
    "3",
    "--evaluations",
    "15",
    "--region-size",
    "480",
    "--pairs",
    "1",
    "--pair-distance",
    "150,400",
]


def test_evaluate_writes_the_table_the_runs_and_the_figures(tmp_path: Path) -> None:
    dem = write_two_level_dem(tmp_path / "two_level.tif")
    out = tmp_path / "eval"
    result = runner.invoke(app, ["evaluate", "--dem", str(dem), "--out", str(out), *SMALL])
    assert result.exit_code == 0, result.output
    report = (out / "evaluation.md").read_text()
    for heading in ("### low altitude", "### high altitude", "### composite", "### all regions"):
        assert heading in report
    assert "Wilcoxon vs bas" in report and "saved vs none %" in report
    assert "optimal kJ (switches)" in report
    names = ["none", "none (re-routed)", *OPTIMIZERS]
    for name in names:
        assert f"| `{name}` |" in report
    with (out / "runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 1 * len(names) * 3
    assert {r["status"] for r in rows} == {"ok"}
    for r in rows:
        energy, none = float(r["energy_j"]), float(r["energy_none_j"])
        assert float(r["saved_pct"]) == pytest.approx(100.0 * (1.0 - energy / none))
        if r["optimizer"] == "none":
            assert energy == none
        elif r["optimizer"] in OPTIMIZERS:
            # Equal budgets: 15 evaluations per switching point for every optimiser.
            assert int(r["evaluations"]) == 15 * int(r["n_switches"])
            assert energy <= float(rows[0]["energy_none_j"]) * 10  # sane magnitude
    # Seeds pair up: the same (region, pair, seed) exists for every optimiser.
    keys = {name: {(r["region"], r["pair"], r["seed"]) for r in rows if r["optimizer"] == name}
            for name in names}  # fmt: skip
    assert all(k == keys["bas"] for k in keys.values())
    for png in ("paths.png", "soc.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) < 300_000
        image = mpimg.imread(out / png)
        assert image.shape[1] > 3 * image.shape[0] / 2  # three panels side by side
    assert "![paths.png](paths.png)" in report


def test_regions_are_chosen_where_hybrid_flies(tmp_path: Path) -> None:
    dem = write_two_level_dem(tmp_path / "two_level.tif")
    spec = ExperimentSpec(
        dem=dem, region_size_m=480.0, pairs_per_region=1, pair_distance_m=(150.0, 400.0)
    )
    regions = select_regions(spec)
    low, high, composite = regions
    assert low.mean_elevation_m < high.mean_elevation_m
    assert composite.elevation_range_m > low.elevation_range_m
    for region in regions:
        for pair in region.pairs:
            assert pair.searched.ok and spec.min_switches <= pair.searched.n_switches
            # The yardstick: the exact planner on the same graph is never worse.
            assert pair.optimal.ok and pair.optimal.energy_j <= pair.searched.energy_j
        assert sum(region.attempt_outcomes.values()) == region.attempts
    assert select_regions(spec)[0].pairs[0].start == low.pairs[0].start  # deterministic


def test_a_dem_where_nothing_flies_is_a_clear_error(tmp_path: Path) -> None:
    dem = tmp_path / "flat.tif"
    with rasterio.open(
        dem, "w", driver="GTiff", height=64, width=64, count=1, dtype="float64",
        crs="EPSG:32611", transform=from_origin(400_000.0, 3_800_000.0, 12.0, 12.0),
    ) as dst:  # fmt: skip
        dst.write(np.full((64, 64), 250.0), 1)
    result = runner.invoke(
        app, ["evaluate", "--dem", str(dem), "--out", str(tmp_path / "o"), *SMALL]
    )
    assert result.exit_code == 2
    assert "error:" in result.output and "no low altitude window" in result.output
    bad = runner.invoke(
        app, ["evaluate", "--dem", str(dem), "--out", str(tmp_path / "o"), "--optimizers", "pso"]
    )
    assert bad.exit_code != 0 and "must include bas" in bad.output


def _record(optimizer: str, seed: int, energy: float) -> RunRecord:
    return RunRecord("r", 0, optimizer, seed, "ok", energy, 100.0, 0.5, 2, 0, 0.1, 0.1, 1.0,
                     0.1, 0.01, 0.09, 0.9, 10)  # fmt: skip


def test_the_wilcoxon_column_compares_paired_runs() -> None:
    same = [_record(n, s, 50.0 + s) for n in ("bas", "pso") for s in range(10)]
    assert wilcoxon_vs(same, "pso").startswith("identical")
    assert wilcoxon_vs(same, "bas") == "reference"
    better = [_record("bas", s, 50.0 + s) for s in range(10)]
    better += [_record("pso", s, 40.0 + s) for s in range(10)]
    text = wilcoxon_vs(better, "pso")
    p = float(text.split("=")[1].split(" ")[0])
    assert p < 0.01 and "(10/0/0)" in text
