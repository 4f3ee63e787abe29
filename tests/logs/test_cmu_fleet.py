"""The real CMU DJI Matrice 100 fleet (../shared/data/fleets/cmu_m100: 48 flights as CSV plus
parameters.csv) through the shipped table profile, and calibrated with each flight's payload."""

from __future__ import annotations

import csv
import datetime as dt
import json
import zoneinfo
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.logs import read_run, read_runs
from tests.conftest import REPO

PROFILE = REPO / "examples" / "profiles" / "cmu_m100.toml"
PRIOR = REPO / "sample_data" / "robots" / "dji_m100_prior.toml"
runner = CliRunner()


@pytest.fixture(scope="module")
def fleet(shared_data: Path) -> Path:
    folder = shared_data / "fleets" / "cmu_m100"
    if not (folder / "parameters.csv").exists():
        pytest.skip(f"{folder} is absent")
    return folder


def _parameters(fleet: Path) -> dict[str, dict[str, str]]:
    with (fleet / "parameters.csv").open(newline="", encoding="utf-8") as fh:
        return {row["flight"]: row for row in csv.DictReader(fh)}


@pytest.fixture(scope="module")
def ingested(fleet: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("cmu") / "ingested"
    args = ["ingest", str(fleet / "flights"), "--profile", str(PROFILE), "--out", str(out)]
    result = runner.invoke(app, [*args, "--workers", "1"])
    assert result.exit_code == 0, result.output
    return out, result.output


def test_48_flights_with_utc_times_metric_positions_and_wind(
    fleet: Path, ingested: tuple[Path, str]
) -> None:
    out, output = ingested
    assert "48 runs in" in output and "warning" not in output
    runs = read_runs(out).set_index("run_id")
    params = _parameters(fleet)
    assert sorted(runs.index) == sorted(params) and len(runs) == 48
    assert runs["time_is_utc"].all() and (runs["n_wind"] > 0).all()
    new_york = zoneinfo.ZoneInfo("America/New_York")
    for flight, row in params.items():
        hh, mm = row["local_time"].split(":")
        local = dt.datetime.fromisoformat(row["date"]).replace(
            hour=int(hh), minute=int(mm), tzinfo=new_york
        )
        assert int(runs.loc[flight, "start_ns"]) == int(local.timestamp()) * 10**9, flight
        notes = json.loads(runs.loc[flight, "notes"])
        assert any("converted to UTM metres, EPSG:32617" in n for n in notes)
    line = next(x for x in output.splitlines() if x.startswith("1: csv (cmu-m100)"))
    assert "positions were lon/lat degrees" in line and "EPSG:32617" in line
    tables = read_run(out, "1")
    assert set(tables) == {"battery", "pose", "imu", "gnss", "wind", "mode"}
    pose = tables["pose"]
    assert (pose["frame"] == "EPSG:32617").all()
    # metric: the UTM zone 17 N coordinates of Pittsburgh, and the speed the flight flew at
    assert 580_000 < pose["x_m"].min() < 620_000 and 4_470_000 < pose["y_m"].min() < 4_490_000
    t = pose["t_ns"].to_numpy() / 1e9
    speed = np.hypot(np.gradient(pose["x_m"], t), np.gradient(pose["y_m"], t))
    assert 3.5 < np.percentile(speed, 75) < 4.5  # flight 1 cruised at 4 m/s
    # the velocities (body frame, rotated by the orientation) agree with the positions' speed
    v = np.hypot(pose["vx_mps"], pose["vy_mps"])
    assert abs(np.percentile(v, 75) - np.percentile(speed, 75)) < 0.3
    wind = tables["wind"]
    assert wind["speed_mps"].between(0, 30).all() and wind["direction_deg"].between(0, 360).all()
    assert tables["battery"]["current_a"].median() > 5  # discharging, positive
    assert tables["mode"]["mode"].tolist()[:2] == ["drive", "fly"]


def test_calibrate_uses_each_flights_payload(fleet: Path, tmp_path: Path) -> None:
    # one flight per payload (0, 250, 500, 750 g) and a second one of two of them
    flights = ["1", "14", "76", "91", "5", "18"]
    report = tmp_path / "report"
    args = [
        "calibrate",
        *(str(fleet / "flights" / f"{f}.csv") for f in flights),
        "--profile",
        str(PROFILE),
        "--prior",
        str(PRIOR),
        "--runs",
        str(fleet / "parameters.csv"),
        "--out",
        str(tmp_path / "m100.toml"),
        "--report",
        str(report),
        "--workers",
        "1",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    data = json.loads((report / "calibration.json").read_text())
    masses = {r["run_id"]: r["mass_kg"] for r in data["runs"]}
    params = _parameters(fleet)
    base = 2.7  # the prior's mass
    for flight in flights:
        assert masses[flight] == pytest.approx(base + float(params[flight]["payload"]) / 1000)
    assert len({round(m, 6) for m in masses.values()}) == 4
    assert all(r["used_for_energy"] for r in data["runs"])
