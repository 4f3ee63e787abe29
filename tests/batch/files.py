"""Inputs for the batch tests: small GeoTIFF DEMs written with rasterio, a robot file and
scenario CSVs of good and bad rows; and helpers to compare outputs."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import rasterio
from affine import Affine

from agpipe.batch import BatchReport
from agpipe.config import RobotParams, save_robot
from agpipe.types import FloatArray

CELL_M = 10.0
X0 = 400_000.0  # west edge, EPSG:32611
Y0 = 3_800_000.0  # south edge
SIZE = 60


def hill_and_plateau(rows: int = SIZE, cols: int = SIZE, hill_m: float = 30.0) -> FloatArray:
    """Ground at 100 m, a smooth hill in the north-west and a plateau 60 m up with one-cell
    cliffs in the south-east (unreachable by driving)."""
    rr, cc = np.mgrid[0:rows, 0:cols]
    z: FloatArray = 100.0 + hill_m * np.exp(-((rr - 18) ** 2 + (cc - 18) ** 2) / 60.0)
    z[(rr - 42) ** 2 + (cc - 42) ** 2 <= 64] += 60.0
    return z


def write_dem(path: Path, z: FloatArray | None = None) -> Path:
    """Write ``z`` (default :func:`hill_and_plateau`) as a float32 GeoTIFF, 10 m cells."""
    z = hill_and_plateau() if z is None else z
    rows, cols = z.shape
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=rows,
        width=cols,
        count=1,
        dtype="float32",
        crs="EPSG:32611",
        transform=Affine(CELL_M, 0.0, X0, 0.0, -CELL_M, Y0 + rows * CELL_M),
        nodata=-9999.0,
    ) as ds:
        ds.write(z.astype(np.float32), 1)
    return path


def write_csv(path: Path, rows: Sequence[Mapping[str, object]], columns: Sequence[str]) -> Path:
    """Write ``rows`` under the header ``columns`` (missing keys are empty cells, keys not in
    ``columns`` are left out)."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), restval="", extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow(row)
    return path


COLUMNS: tuple[str, ...] = ("scenario_id", "dem", "start_x", "start_y", "goal_x", "goal_y")
COLUMNS += ("planner", "seed", "robot", "soc0")

# Named places on the 600 m x 600 m DEM (cell centres).
SW = (X0 + 25.0, Y0 + 25.0)
NE = (X0 + 575.0, Y0 + 575.0)
NW = (X0 + 25.0, Y0 + 575.0)
SE = (X0 + 575.0, Y0 + 25.0)
PLATEAU_TOP = (X0 + 425.0, Y0 + 175.0)
HILL = (X0 + 185.0, Y0 + 415.0)


def row(
    sid: str, start: tuple[float, float], goal: tuple[float, float], **extra: Any
) -> dict[str, Any]:
    """A CSV row on ``dem.tif`` (beside the CSV)."""
    return {
        "scenario_id": sid,
        "dem": "dem.tif",
        "start_x": start[0],
        "start_y": start[1],
        "goal_x": goal[0],
        "goal_y": goal[1],
    } | extra


def good_rows() -> list[dict[str, Any]]:
    """Rows that plan: four ok (one with the robot file, one with an SOC override) and one
    infeasible (driving onto the cliff-ringed plateau)."""
    return [
        row("s01", SW, NE, planner="hybrid", seed=1),
        row("s02", SW, PLATEAU_TOP, planner="optimal", seed=2),
        row("s03", SW, PLATEAU_TOP, planner="ground", seed=3),
        row("s04", NW, SE, planner="air", seed=4, robot="robots/test.toml"),
        row("s05", HILL, SE, planner="hybrid", soc0=0.9),
    ]


def bad_rows() -> list[dict[str, Any]]:
    """One row per kind of bad input, with the phrase its reason must contain."""
    return [
        row("b_num", SW, NE) | {"start_x": "abc"},
        row("s01", SW, NE),
        row("../x", SW, NE),
        row("a/b", SW, NE),
        row("b_dem", SW, NE) | {"dem": "missing.tif"},
        row("b_planner", SW, NE, planner="teleport"),
        row("b_outside", (X0 - 500.0, Y0 + 25.0), NE),
    ]


BAD_REASONS = {
    "b_num": "start_x: expected a number, got 'abc'",
    "s01": "duplicate scenario_id 's01' (first on line 2)",
    "../x": "not a safe file name",
    "a/b": "not a safe file name",
    "b_dem": "dem: file not found",
    "b_planner": "unknown planner 'teleport'",
    "b_outside": "start: point",
}


def many_rows(n: int = 24) -> list[dict[str, Any]]:
    """``n`` ok scenarios from points along the west edge to the north-east corner."""
    return [
        row(f"m{i:02d}", (X0 + 25.0, Y0 + 25.0 + 20.0 * i), NE, planner="hybrid", seed=i)
        for i in range(n)
    ]


@dataclass(frozen=True)
class Inputs:
    """A folder with ``dem.tif``, ``robots/test.toml`` and the CSVs."""

    folder: Path
    dem: Path
    robot: Path
    mixed_csv: Path
    many_csv: Path


def make_inputs(folder: Path) -> Inputs:
    folder.mkdir(parents=True, exist_ok=True)
    dem = write_dem(folder / "dem.tif")
    robot = folder / "robots" / "test.toml"
    robot.parent.mkdir()
    save_robot(RobotParams(name="test-robot"), robot)
    mixed = write_csv(folder / "mixed.csv", good_rows() + bad_rows(), COLUMNS)
    many = write_csv(folder / "many.csv", [*many_rows(), row("bad", SW, NE, planner="x")], COLUMNS)
    return Inputs(folder, dem, robot, mixed, many)


def read_summary(out: Path) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = pq.read_table(out / "summary.parquet").to_pylist()
    return rows


def comparable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Summary rows with NaN made comparable."""
    return [
        {k: ("nan" if isinstance(v, float) and v != v else v) for k, v in r.items()} for r in rows
    ]


def mtimes(folder: Path) -> dict[str, int]:
    """Modification time (ns) of every file under ``folder``, by relative path."""
    return {
        str(p.relative_to(folder)): p.stat().st_mtime_ns
        for p in folder.rglob("*")
        if p.is_file() and not p.name.endswith(".tmp")
    }


@dataclass(frozen=True)
class Reference:
    """A finished, uninterrupted batch of ``many.csv``."""

    out: Path
    report: BatchReport
    summary: list[dict[str, Any]]
