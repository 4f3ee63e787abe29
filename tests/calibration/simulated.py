"""Simulated runs for the calibration tests: a tilted-plane DEM, grid paths over it, and bags
written by agpipe's run simulator with the true robot, then ingested.

The DEM is the plane z = 1000 + GX*(x - X0) + GY*(y - Y0) on 5 m cells (EPSG:32611), so the pitch,
roll and turn of every drive edge are known exactly (:func:`drive_truth`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin

from agpipe.config import RobotParams
from agpipe.logs import ingest_paths
from agpipe.simulate import (
    NoiseParams,
    SensorRates,
    SimulationResult,
    simulate_run,
    terrain_sampler,
)
from agpipe.terrain import load_dem

X0, Y0, CELL, N = 500_000.0, 4_100_000.0, 5.0, 40
GX, GY = 0.15, 0.03
CRS_WKT = CRS.from_epsg(32611).to_wkt()

Cell = tuple[int, int]


@dataclass(frozen=True)
class Leg:
    """A drive leg over grid cells, or a flight at ``height_m`` above the last cell to ``cells``."""

    mode: str
    cells: tuple[Cell, ...]
    height_m: float = 0.0


# Training runs: axis and diagonal moves, up and down the slope, with one flight each.
PATH_A = (
    Leg(
        "drive",
        ((30, 4), (30, 5), (30, 6), (30, 7), (29, 8), (28, 9), (27, 10), (27, 11), (27, 12)),
    ),
    Leg("fly", ((27, 11), (27, 10), (27, 9), (27, 8), (27, 7), (27, 6)), 15.0),
    Leg("drive", ((28, 5), (29, 4), (30, 3), (30, 2))),
)
PATH_B = (
    Leg(
        "drive",
        (
            (10, 30),
            (10, 29),
            (10, 28),
            (11, 27),
            (12, 26),
            (12, 25),
            (12, 24),
            (13, 25),
            (14, 26),
            (15, 27),
        ),
    ),
    Leg("fly", ((15, 28), (15, 29), (15, 30), (15, 31), (15, 32)), 20.0),
    Leg("drive", ((16, 33), (16, 34), (16, 35), (17, 36))),
)
# Held out: a longer drive, a turn of 90 degrees, a short hop.
PATH_C = (
    Leg(
        "drive",
        (
            (20, 5),
            (20, 6),
            (20, 7),
            (20, 8),
            (20, 9),
            (19, 10),
            (18, 11),
            (17, 11),
            (16, 11),
            (15, 12),
            (15, 13),
            (15, 14),
        ),
    ),
    Leg("fly", ((15, 15), (15, 16), (15, 17), (15, 18)), 12.0),
    Leg("drive", ((16, 19), (17, 19), (18, 19), (18, 18))),
)


def ground_z(x: float, y: float) -> float:
    return 1000.0 + GX * (x - X0) + GY * (y - Y0)


def cell_xy(cell: Cell) -> tuple[float, float]:
    r, c = cell
    return X0 + (c + 0.5) * CELL, Y0 + N * CELL - (r + 0.5) * CELL


def write_dem(path: Path) -> Path:
    rows, cols = np.mgrid[0:N, 0:N]
    xs = X0 + (cols + 0.5) * CELL
    ys = Y0 + N * CELL - (rows + 0.5) * CELL
    z = 1000.0 + GX * (xs - X0) + GY * (ys - Y0)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=N,
        height=N,
        count=1,
        dtype="float64",
        crs=CRS.from_epsg(32611),
        transform=from_origin(X0, Y0 + N * CELL, CELL, CELL),
    ) as ds:
        ds.write(z, 1)
    return path


def waypoints(legs: Sequence[Leg]) -> pd.DataFrame:
    """The waypoint table of a path (mode of the edge arriving at each waypoint)."""
    rows: list[tuple[float, float, float, str]] = []
    for leg in legs:
        if leg.mode == "drive":
            for cell in leg.cells:
                x, y = cell_xy(cell)
                rows.append((x, y, ground_z(x, y), "drive"))
            continue
        x, y, z0, _ = rows[-1]
        alt = z0 + leg.height_m
        rows.append((x, y, alt, "fly"))
        for cell in leg.cells:
            x, y = cell_xy(cell)
            rows.append((x, y, alt, "fly"))
        rows.append((x, y, ground_z(x, y), "fly"))
    return pd.DataFrame(rows, columns=["x", "y", "z", "mode"])


@dataclass(frozen=True)
class DriveTruth:
    """What the simulated robot drove: largest edge pitch and roll, and turn between edges."""

    max_pitch_deg: float
    max_roll_deg: float
    max_turn_deg: float


def drive_truth(paths: Sequence[Sequence[Leg]]) -> DriveTruth:
    pitch = roll = turn = 0.0
    for legs in paths:
        for leg in legs:
            if leg.mode != "drive":
                continue
            pts = np.array([cell_xy(c) for c in leg.cells])
            d = np.diff(pts, axis=0)
            u = d / np.linalg.norm(d, axis=1)[:, None]
            along = np.abs(u[:, 0] * GX + u[:, 1] * GY)
            cross = np.abs(-u[:, 1] * GX + u[:, 0] * GY)
            pitch = max(pitch, float(np.degrees(np.arctan(along.max()))))
            roll = max(roll, float(np.degrees(np.arctan(cross.max()))))
            heading = np.degrees(np.arctan2(u[:, 1], u[:, 0]))
            dh = np.abs((np.diff(heading) + 180.0) % 360.0 - 180.0)
            if dh.size:
                turn = max(turn, float(dh.max()))
    return DriveTruth(pitch, roll, turn)


def simulate(
    legs: Sequence[Leg],
    robot: RobotParams,
    dem: Path,
    out: Path,
    seed: int,
    noise: NoiseParams | None = None,
    rates: SensorRates | None = None,
) -> SimulationResult:
    terrain = load_dem(dem)
    return simulate_run(
        waypoints(legs),
        robot,
        crs_wkt=CRS_WKT,
        fmt="ros1",
        out=out,
        seed=seed,
        noise=noise or NoiseParams(),
        terrain=terrain_sampler(terrain, terrain.grid.crs),
        rates=rates or SensorRates(),
    )


def simulate_and_ingest(
    runs: Sequence[tuple[str, Sequence[Leg], int]],
    robot: RobotParams | Sequence[RobotParams],
    dem: Path,
    root: Path,
    rates: SensorRates | None = None,
) -> tuple[Path, dict[str, SimulationResult]]:
    """Simulate each ``(name, path, seed)`` as a ROS1 bag in ``root`` and ingest them all into
    ``root/ingested``; returns that folder and the simulator's results by run name."""
    results = {}
    bags = []
    robots = [robot] * len(runs) if isinstance(robot, RobotParams) else list(robot)
    for (name, legs, seed), true in zip(runs, robots, strict=True):
        bag = root / f"{name}.bag"
        results[name] = simulate(legs, true, dem, bag, seed, rates=rates)
        bags.append(bag)
    ingested = root / "ingested"
    ingest_paths(bags, ingested).raise_for_failures()
    return ingested, results


def angle_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0) if math.isfinite(a) and math.isfinite(b) else 0.0
