"""Synthetic terrain and plan shared by the Foxglove and Rerun writer tests."""

from __future__ import annotations

import numpy as np
import rasterio.crs

from agpipe.types import GridSpec, Plan, PlanStatus, SwitchPoint, Terrain, Waypoints

UTM11 = rasterio.crs.CRS.from_epsg(32611).to_wkt()


# --- synthetic inputs -------------------------------------------------------------------------


def hill_terrain(
    rows: int = 60,
    cols: int = 80,
    cell: float = 10.0,
    crs: str | None = UTM11,
    nodata_corner: bool = True,
) -> Terrain:
    """A Gaussian hill on a north-up grid whose north-west corner is at (400000, 3780000), with
    one nodata cell in that corner unless ``nodata_corner`` is False."""
    r, c = np.mgrid[0:rows, 0:cols]
    z = 500.0 + 200.0 * np.exp(
        -(((c - cols / 2) / (cols / 5)) ** 2 + ((r - rows / 2) / (rows / 5)) ** 2)
    )
    if nodata_corner:
        z[0, 0] = np.nan
    grid = GridSpec(
        transform=(cell, 0.0, 400_000.0, 0.0, -cell, 3_780_000.0),
        shape=(rows, cols),
        crs=crs,
        cell_size_m=cell,
    )
    return Terrain(elevation_m=z, grid=grid, source="synthetic-hill")


def drive_fly_plan() -> Plan:
    """Drive 10 waypoints east, take off, fly 10, land, drive 10; irregular times."""
    n = 30
    x = 400_105.0 + 13.7 * np.arange(n, dtype=np.float64)
    y = 3_779_895.0 - 7.3 * np.arange(n, dtype=np.float64)
    fly = np.zeros(n, dtype=bool)
    fly[10:20] = True
    z = 520.0 + 40.0 * fly
    dt = np.where(fly, 0.7, 3.1) + 0.013 * np.arange(n)
    t_s = np.concatenate([[0.0], np.cumsum(dt[1:])])
    energy = np.concatenate([[0.0], np.cumsum(np.where(fly[1:], 950.3, 120.7))])
    soc = 1.0 - energy / 3.6e5
    wp = Waypoints(
        x=x, y=y, z=z, fly=fly, t_s=t_s, energy_j=energy, soc=soc,
        row=np.zeros(n, np.int64), col=np.zeros(n, np.int64), level=np.where(fly, 1, -1),
    )  # fmt: skip
    switches = (
        SwitchPoint("takeoff", x[9], y[9], 520.0, x[9] - 20.0, y[9], 521.0, 0.4, 1.5, 2.0),
        SwitchPoint("landing", x[19], y[19], 520.0, x[19], y[19], 520.0),
    )
    return Plan(
        status=PlanStatus.OK,
        planner="hybrid",
        waypoints=wp,
        switch_points=switches,
        energy_j=float(energy[-1]),
        duration_s=float(t_s[-1]),
        soc_final=float(soc[-1]),
        metadata={"robot": "demo.toml", "optimizer": "pso", "seed": 7, "w_energy": 0.5},
    )


def banded_drive_fly_plan() -> Plan:
    """:func:`drive_fly_plan` with its SOC band (``agpipe.energy.band.with_band``) for a robot
    whose battery matches the plan's SOC (100 Wh) and whose [uncertainty] is 0.2 flying, 0.1
    driving."""
    from agpipe.config import RobotParams
    from agpipe.energy.band import with_band
    from agpipe.energy.uncertainty import EnergyUncertainty

    robot = RobotParams().with_overrides("energy", battery_capacity_wh=100.0)
    unc = EnergyUncertainty(0.2, 0.1, source="test", runs=5)
    return with_band(drive_fly_plan(), robot.with_uncertainty(unc))
