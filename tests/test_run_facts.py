"""Per-run facts tables through a column map (agpipe.run_facts), and calibrate's --runs-map."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import pytest
from typer.testing import CliRunner

from agpipe.calibration.fleet.configurations import read_runs_csv
from agpipe.cli.main import app
from agpipe.config import RobotParams
from agpipe.errors import CalibrationError, ConfigError
from agpipe.run_facts import ColumnUnit, RunsMap, parse_runs_map, read_run_facts

CMU_LIKE = (
    "flight,speed,payload,altitude,date,local_time,route\n"
    "1,4.0,0.0,25,2019-04-07,10:13,R5\n"
    "76,4.0,750.0,25,2019-06-11,9:36,R1\n"
)
CMU_MAP = (
    "run_id=flight,payload_kg=payload:g,start_date=date,start_time=local_time,"
    "time_zone=America/New_York"
)


def test_cmu_layout_through_a_map(tmp_path: Path) -> None:
    path = tmp_path / "parameters.csv"
    path.write_text(CMU_LIKE)
    runs_map = parse_runs_map(CMU_MAP)
    assert runs_map.payload_kg == ColumnUnit("payload", "g") and runs_map.mass_kg is None
    facts = read_run_facts(path, runs_map, CalibrationError)
    assert facts["76"].payload_kg == pytest.approx(0.75) and facts["76"].line == 3
    # 9:36 EDT (UTC-4 in June) is 13:36 UTC; 10:13 EDT on 7 April 2019 is 14:13 UTC
    assert (
        facts["76"].start_ns
        == int(dt.datetime(2019, 6, 11, 13, 36, tzinfo=dt.UTC).timestamp()) * 10**9
    )
    assert (
        facts["1"].start_ns
        == int(dt.datetime(2019, 4, 7, 14, 13, tzinfo=dt.UTC).timestamp()) * 10**9
    )
    prior = RobotParams()
    masses = read_runs_csv(path, prior, runs_map)
    assert masses == {"1": prior.energy.mass_kg, "76": pytest.approx(prior.energy.mass_kg + 0.75)}


def test_default_map_is_agpipes_own_layout(tmp_path: Path) -> None:
    path = tmp_path / "runs.csv"
    path.write_text("run_id,payload_kg\na,0.5\n")
    assert read_run_facts(path, RunsMap(), CalibrationError)["a"].payload_kg == 0.5
    path.write_text("flight,payload\n1,0\n")
    with pytest.raises(
        CalibrationError, match=r"no column run_id, mass_kg or payload_kg.*--runs-map"
    ):
        read_run_facts(path, RunsMap(), CalibrationError)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("run_id=flight,payload=payload:g", "unknown key 'payload'"),
        ("run_id=flight,payload_kg=payload:stone", "unknown mass unit 'stone'"),
        ("run_id", "expected KEY=VALUE"),
        ("run_id=a,run_id=b", "run_id is given twice"),
        ("start_date=date", "start_date and start_time go together"),
        ("start=s,start_date=d,start_time=t", "not both"),
        ("time_zone=Nowhere/Else", "unknown time zone 'Nowhere/Else'"),
        ("", "empty"),
    ],
)
def test_bad_maps(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_runs_map(text)


@pytest.mark.parametrize(
    ("body", "message"),
    [
        ("flight,payload\n1,heavy\n", r"line 2: payload = 'heavy' is not a number"),
        ("flight,payload\n1,0\n1,250\n", r"line 3: run '1' is also on line 2"),
        ("flight,payload\n1,-5\n", "line 2: payload = '-5' must not be negative"),
        ("flight,weight\n1,5\n", "no column payload"),
        ('flight,payload\n"1,0\n2,0\n', "line 2: a quote opened on this line is not closed"),
    ],
)
def test_bad_facts_name_the_line(tmp_path: Path, body: str, message: str) -> None:
    path = tmp_path / "p.csv"
    path.write_text(body)
    with pytest.raises(CalibrationError, match=message):
        read_run_facts(path, parse_runs_map("run_id=flight,payload_kg=payload:g"), CalibrationError)


def test_calibrate_runs_csv_not_utf8_is_one_error_line(tmp_path: Path) -> None:
    runs = tmp_path / "parameters.csv"
    runs.write_bytes("flight,payload\n1,0\nZ\xfcrich,250\n".encode("latin-1"))
    result = CliRunner().invoke(
        app,
        [
            "calibrate",
            str(tmp_path),
            "--out",
            str(tmp_path / "r.toml"),
            "--runs",
            str(runs),
            "--runs-map",
            "run_id=flight,payload_kg=payload:g",
        ],
    )
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    why = "not UTF-8 text (line 3, byte offset 20); save it as UTF-8"
    assert lines == [f"error: {runs}: not a readable CSV file: {why}"]


def test_calibrate_runs_map_needs_runs(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["calibrate", str(tmp_path), "--out", str(tmp_path / "r.toml"), "--runs-map", CMU_MAP]
    )
    assert result.exit_code == 2
    assert "error: --runs-map says how to read a --runs CSV; give --runs too" in result.output
