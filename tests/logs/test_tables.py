"""Tabular telemetry (CSV and Parquet) through a table profile: generated files in tmp_path,
ingested with ``agpipe ingest`` and read back; every bad row, unit or column is one line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.logs import ingest_paths, read_run, read_runs

runner = CliRunner()

START = pd.Timestamp("2024-05-01 12:00:00", tz="Europe/Berlin")
LON0, LAT0 = 8.5417, 47.3769  # Zurich: UTM zone 32 N
HEADER = "t,volts,amps,east,north,up,ve,vn,vu,yaw_deg,gust,gust_dir"

PROFILE = """
base = "table"
name = "tab"

[time]
column = "t"
unit = "{unit}"
origin = "start"

[runs]
file = "facts.csv"
run_id = "run"
start = "started"
time_zone = "Europe/Berlin"
mass_kg = "takeoff:g"

[battery]
voltage_v = "volts"
current_a = "amps"
current_sign = "discharge_positive"

[pose]
position = "{position}"
x_m = "east"
y_m = "north"
z_m = "up"
vx_mps = "ve"
vy_mps = "vn"
vz_mps = "vu"
yaw_rad = {{ path = "yaw_deg", scale = 0.017453292519943295 }}
velocity_frame = "world"

[wind]
speed_mps = "gust"
direction_deg = "gust_dir"
direction = "from_north"
"""


def _rows(
    n: int = 300, dt_s: float = 0.2, lonlat: bool = False, time_scale: float = 1.0
) -> list[list[float]]:
    """A flight east at 2 m/s, ``dt_s`` apart; positions in metres or as lon/lat; the time
    column written in seconds times ``time_scale``."""
    rows = []
    for i in range(n):
        t = i * dt_s
        east = 2.0 * t
        if lonlat:
            x = LON0 + east / (111_320.0 * math.cos(math.radians(LAT0)))
            y = LAT0
        else:
            x, y = 100.0 + east, 50.0
        up = 5.0 if 10 <= i < n - 10 else 0.0
        rows.append(
            [t * time_scale, 24.0 - 0.001 * i, 10.0, x, y, up, 2.0, 0.0, 0.0, 90.0, 3.0, 270.0]
        )
    return rows


def write_flight(
    folder: Path,
    name: str = "f1",
    *,
    lonlat: bool = False,
    dt_s: float = 0.2,
    time_scale: float = 1.0,
) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.csv"
    rows = _rows(dt_s=dt_s, lonlat=lonlat, time_scale=time_scale)
    lines = [HEADER] + [",".join(f"{v:.12g}" for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def write_facts(folder: Path, *runs: str) -> Path:
    path = folder / "facts.csv"
    body = "".join(f"{r},2024-05-01 12:00:00,{2500 + 250 * i}\n" for i, r in enumerate(runs))
    path.write_text("run,started,takeoff\n" + body, encoding="utf-8")
    return path


def write_profile(folder: Path, unit: str = "s", position: str = "auto") -> Path:
    path = folder / "tab.toml"
    path.write_text(PROFILE.format(unit=unit, position=position), encoding="utf-8")
    return path


def ingest(*args: str) -> tuple[int, str]:
    result = runner.invoke(app, ["ingest", *args])
    assert "Traceback" not in result.output, result.output
    return result.exit_code, result.output


def test_csv_folder_ingests_with_start_time_from_facts(tmp_path: Path) -> None:
    flights = tmp_path / "flights"
    write_flight(flights, "f1")
    write_flight(flights, "f2")
    write_facts(flights, "f1", "f2")
    (flights / "notes.txt").write_text("not a table")
    out = tmp_path / "out"
    code, output = ingest(
        str(flights), "--profile", str(write_profile(tmp_path)), "--out", str(out)
    )
    assert code == 0, output
    assert "error" not in output  # the facts table among the flights is not taken for one
    runs = read_runs(out)
    assert sorted(runs["run_id"]) == ["f1", "f2"]
    assert runs["time_is_utc"].all()
    assert int(runs["start_ns"].iloc[0]) == START.value
    assert (runs["format"] == "csv").all()
    tables = read_run(out, "f1")
    assert set(tables) == {"battery", "pose", "wind", "mode"}
    battery = tables["battery"]
    np.testing.assert_allclose(battery["power_w"].iloc[0], 240.0)
    pose = tables["pose"]
    np.testing.assert_allclose(pose["x_m"].iloc[:3], [100.0, 100.4, 100.8])
    np.testing.assert_allclose(pose["yaw_rad"].iloc[0], math.pi / 2)
    wind = tables["wind"]
    assert wind["speed_mps"].tolist()[:2] == [3.0, 3.0]
    notes = runs.set_index("run_id").loc["f1", "notes"]
    assert "direction convention: from_north" in notes
    assert "columns not used" not in notes


def test_parquet_table_with_epoch_times(tmp_path: Path) -> None:
    rows = np.array(_rows(), dtype=np.float64)
    t0 = START.value / 1e9
    table = pa.table(
        {
            "t": pa.array(((rows[:, 0] + t0) * 1e9).astype("int64"), pa.timestamp("ns", "UTC")),
            "volts": rows[:, 1],
            "amps": rows[:, 2],
        }
    )
    path = tmp_path / "run7.parquet"
    pq.write_table(table, path)
    profile = tmp_path / "p.toml"
    profile.write_text(
        'base = "table"\n[time]\ncolumn = "t"\norigin = "epoch"\n'
        '[battery]\nvoltage_v = "volts"\ncurrent_a = "amps"\n'
    )
    out = tmp_path / "out"
    code, output = ingest(str(path), "--profile", str(profile), "--out", str(out))
    assert code == 0, output
    runs = read_runs(out)
    assert runs["format"].tolist() == ["parquet"] and bool(runs["time_is_utc"].iloc[0])
    assert int(runs["start_ns"].iloc[0]) == START.value
    assert read_run(out, "run7")["battery"]["current_a"].iloc[0] == 10.0


def test_bad_rows_and_cells_are_warnings_naming_the_lines(tmp_path: Path) -> None:
    path = write_flight(tmp_path / "flights", "f1")
    write_facts(tmp_path / "flights", "f1")
    lines = path.read_text().splitlines()
    lines[5] = lines[5] + ",99"  # line 6: one cell too many
    cells = lines[8].split(",")
    cells[1] = "twenty"  # line 9: voltage not a number
    lines[8] = ",".join(cells)
    cells = lines[11].split(",")
    cells[0] = ""  # line 12: no time
    lines[11] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    code, output = ingest(str(path), "--profile", str(write_profile(tmp_path)), "--out", str(out))
    assert code == 0, output
    assert "warning: f1.csv: 1 rows without the header's 12 cells dropped (line 6)" in output
    assert "warning: f1.csv: 1 cells of volts are not numbers: NaN (line 9)" in output
    assert "warning: f1.csv: 1 rows whose t is not a number dropped (line 12)" in output
    battery = read_run(out, "f1")["battery"]
    assert len(battery) == 300 - 2  # the short row and the row without time
    assert battery["voltage_v"].isna().sum() == 1


def test_missing_time_column_is_one_error(tmp_path: Path) -> None:
    path = write_flight(tmp_path / "flights", "f1")
    text = path.read_text().replace("t,volts", "time_s,volts", 1)
    path.write_text(text)
    code, output = ingest(
        str(path), "--profile", str(write_profile(tmp_path)), "--out", str(tmp_path / "o")
    )
    assert code == 2
    errors = [line for line in output.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1
    assert (
        "f1.csv: no time column 't' (the profile's [time] column); the file has time_s"
        in (errors[0])
    )


def test_wrong_units_are_warnings(tmp_path: Path) -> None:
    flights = tmp_path / "flights"
    path = write_flight(flights, "f1", time_scale=1000.0)  # milliseconds, seconds declared
    write_facts(flights, "f1")
    text = path.read_text().splitlines()
    volts = [
        ",".join([c if i != 1 else str(float(c) * 1000) for i, c in enumerate(line.split(","))])
        for line in text[1:]
    ]
    path.write_text("\n".join([text[0], *volts]) + "\n")
    code, output = ingest(
        str(path), "--profile", str(write_profile(tmp_path)), "--out", str(tmp_path / "o")
    )
    assert code == 0, output
    assert "median voltage 23850.5 V is beyond any robot battery: is it in millivolts" in output
    # positions 200x as fast as the velocities say: the unit is doubted, never silently taken
    assert "check the position unit; kept as metres" in output
    code, output = ingest(
        str(path),
        "--profile",
        str(write_profile(tmp_path, unit="ms")),
        "--out",
        str(tmp_path / "o2"),
    )
    assert code == 0 and "check the position unit" not in output


def test_time_span_beyond_a_week_is_doubted(tmp_path: Path) -> None:
    flights = tmp_path / "flights"
    write_flight(flights, "f1", dt_s=3000.0)
    write_facts(flights, "f1")
    code, output = ingest(
        str(flights / "f1.csv"),
        "--profile",
        str(write_profile(tmp_path)),
        "--out",
        str(tmp_path / "o"),
    )
    assert code == 0, output
    assert "warning: f1.csv: t spans 10.4 days over 300 rows: is [time] unit = 's' right?" in output


@pytest.mark.parametrize(
    ("position", "how"),
    [
        ("auto", "detected lon/lat degrees by value range and velocity"),
        ("lonlat", "declared lon/lat degrees by the profile"),
    ],
)
def test_degrees_detected_or_declared(tmp_path: Path, position: str, how: str) -> None:
    flights = tmp_path / "flights"
    write_flight(flights, "f1", lonlat=True)
    write_facts(flights, "f1")
    out = tmp_path / "out"
    profile = write_profile(tmp_path, position=position)
    code, output = ingest(str(flights / "f1.csv"), "--profile", str(profile), "--out", str(out))
    assert code == 0, output
    line = next(line for line in output.splitlines() if line.startswith("f1: csv"))
    assert f"positions were lon/lat degrees ({how}" in line and "EPSG:32632" in line
    notes = read_runs(out)["notes"].iloc[0]
    assert "converted to UTM metres, EPSG:32632" in notes
    pose = read_run(out, "f1")["pose"]
    assert (pose["frame"] == "EPSG:32632").all()
    step = np.hypot(np.diff(pose["x_m"]), np.diff(pose["y_m"]))
    np.testing.assert_allclose(np.median(step), 0.4, rtol=2e-3)  # 2 m/s at 5 Hz, in metres
    assert 460_000 < pose["x_m"].iloc[0] < 470_000  # Zurich is west of zone 32's meridian


def test_degrees_declared_metres_is_warned(tmp_path: Path) -> None:
    flights = tmp_path / "flights"
    write_flight(flights, "f1", lonlat=True)
    write_facts(flights, "f1")
    profile = write_profile(tmp_path, position="metres")
    code, output = ingest(
        str(flights / "f1.csv"), "--profile", str(profile), "--out", str(tmp_path / "o")
    )
    assert code == 0, output
    assert "warning: pose: position = metres, but the positions moved" in output
    assert "degrees?" in output


def test_run_without_facts_row_is_not_utc(tmp_path: Path) -> None:
    flights = tmp_path / "flights"
    write_flight(flights, "f9")
    write_facts(flights, "f1")
    out = tmp_path / "out"
    code, output = ingest(
        str(flights / "f9.csv"), "--profile", str(write_profile(tmp_path)), "--out", str(out)
    )
    assert code == 0, output
    assert "run 'f9' is not in" in output and "(nominal, not UTC)" in output
    assert not read_runs(out)["time_is_utc"].iloc[0]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('base = "table"\n[time]\nunit = "min"\n', "[time] unit = 'min': expected one of s, ms"),
        ('base = "table"\n[time]\norigin = "boot"\n', "origin = 'boot': expected one of start"),
        ('base = "table"\n[pose]\nposition = "feet"\n', "position = 'feet': expected one of"),
        ('base = "table"\n[battery]\ntopic = "/b"\n', "[battery]: unknown key 'topic'"),
        ('base = "table"\n[runs]\npayload_kg = "p:stone"\n', "unknown mass unit 'stone'"),
        ('base = "table"\n[runs]\ntime_zone = "Mars/Olympus"\n', "unknown time zone"),
        ('base = "table"\ntime = "log"\n', "a table profile's time is a table"),
    ],
)
def test_bad_table_profiles(tmp_path: Path, text: str, message: str) -> None:
    path = write_flight(tmp_path, "f1")
    profile = tmp_path / "bad.toml"
    profile.write_text(text)
    code, output = ingest(str(path), "--profile", str(profile), "--out", str(tmp_path / "o"))
    assert code == 2
    assert message in output, output


def test_csv_without_table_profile_is_an_error(tmp_path: Path) -> None:
    path = write_flight(tmp_path, "f1")
    code, output = ingest(str(path), "--out", str(tmp_path / "o"))
    assert code == 2
    assert "a telemetry table is read through a table profile" in output


def test_ingest_paths_finds_tables_with_a_table_profile(tmp_path: Path) -> None:
    flights = tmp_path / "flights"
    write_flight(flights / "day1", "f1")
    write_facts(flights / "day1", "f1")
    result = ingest_paths([flights], tmp_path / "out", write_profile(tmp_path))
    result.raise_for_failures()
    assert [r.run_id for r in result.runs] == ["f1"] and result.runs[0].time_is_utc


def test_times_beyond_int64_nanoseconds_are_dropped_with_a_warning(tmp_path: Path) -> None:
    path = write_flight(tmp_path / "flights", "f1")
    write_facts(tmp_path / "flights", "f1")
    lines = path.read_text().splitlines()
    lines[3] = "1e12" + lines[3][lines[3].index(",") :]  # line 4: 31,700 years after the start
    path.write_text("\n".join(lines) + "\n")
    code, output = ingest(
        str(path), "--profile", str(write_profile(tmp_path)), "--out", str(tmp_path / "o")
    )
    assert code == 0, output
    assert "f1.csv: 1 rows whose t is beyond the year 2262 in ns dropped (line 4)" in output
