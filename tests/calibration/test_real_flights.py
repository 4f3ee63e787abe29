"""The four real flights (three px4-ulog-rs airframes and the ArduCopter DataFlash log, one
documented prior each) and all real logs in one folder with the default prior (skipped when
../shared/data is absent)."""

from __future__ import annotations

import json
import math
import stat
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from agpipe.cli.main import app
from agpipe.config import load_robot
from tests.calibration.conftest import REPO

FLIGHTS = {
    "px4_quad_8s_flight_86s.ulg": "px4_quad_8s_prior.toml",
    "px4_x500_4s_mission_89s.ulg": "px4_x500_prior.toml",
    "px4_quad_6s_esc_39s.ulg": "px4_quad_6s_prior.toml",
    "arducopter_4s_flight_243s.bin": "arducopter_4s_prior.toml",
}
SCHEMA = json.loads((REPO / "schemas" / "calibration.json").read_text())


def _check(doc: Any, schema: dict[str, Any], where: str = "$") -> None:
    """The subset of JSON Schema that schemas/calibration.json uses: type, required, enum,
    properties, items, additionalProperties."""
    kinds = schema.get("type")
    if kinds is not None:
        names = kinds if isinstance(kinds, list) else [kinds]
        py = {"object": dict, "array": list, "string": str, "boolean": bool, "null": type(None)}
        ok = any(
            (n == "number" and isinstance(doc, int | float) and not isinstance(doc, bool))
            or (n == "integer" and isinstance(doc, int) and not isinstance(doc, bool))
            or (n in py and isinstance(doc, py[n]))
            for n in names
        )
        assert ok, f"{where}: {doc!r} is not {kinds}"
    if "enum" in schema:
        assert doc in schema["enum"], f"{where}: {doc!r} not in {schema['enum']}"
    if isinstance(doc, dict):
        for key in schema.get("required", []):
            assert key in doc, f"{where}: missing {key}"
        for key, sub in schema.get("properties", {}).items():
            if key in doc:
                _check(doc[key], sub, f"{where}.{key}")
        extra = schema.get("additionalProperties")
        if isinstance(extra, dict):
            for key, value in doc.items():
                _check(value, extra, f"{where}.{key}")
    if isinstance(doc, list) and "items" in schema:
        for i, item in enumerate(doc):
            _check(item, schema["items"], f"{where}[{i}]")


@pytest.fixture(scope="module")
def flights(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("real-flights")
    out = {}
    for log, prior in FLIGHTS.items():
        folder = root / Path(log).stem
        result = CliRunner().invoke(
            app,
            [
                "calibrate",
                str(shared_data / "logs" / log),
                "--prior",
                str(REPO / "sample_data" / "robots" / prior),
                "--out",
                str(folder / "robot.toml"),
                "--report",
                str(folder / "report"),
                "-q",
            ],
        )
        assert result.exit_code == 0, result.output
        out[log] = folder
    return out


@pytest.mark.parametrize("log", sorted(FLIGHTS))
def test_each_airframe_hover_power_and_energy(flights: dict[str, Path], log: str) -> None:
    folder = flights[log]
    doc = json.loads((folder / "report" / "calibration.json").read_text())
    _check(doc, SCHEMA)
    hover = doc["parameters"]["hover_power_w"]
    (run,) = doc["runs"]
    assert run["used_for_energy"] and not run["excluded_reason"]
    median = run["flight_power_w_median"]
    assert hover["status"] == "fitted"
    assert hover["ci_low"] <= median <= hover["ci_high"], (hover, median)
    error = run["energy_predicted_j"] / run["energy_measured_j"] - 1.0
    assert abs(error) <= 0.05, error
    # A multirotor: no drive limit is learned, the prior's stay; the kind is written.
    robot = load_robot(folder / "robot.toml")
    prior = load_robot(REPO / "sample_data" / "robots" / FLIGHTS[log])
    assert robot.kind.value == doc["kind"] == "multirotor"
    for key in ("max_pitch_deg", "max_roll_deg", "max_turn_deg", "max_step_m"):
        assert getattr(robot.limits, key) == getattr(prior.limits, key)
        row = robot.calibration["limits"].get(key)
        assert row is None or row["status"] == "prior"
    # Report files are readable by everyone, whatever the umask.
    for name in ("report.md", "calibration.json"):
        mode = stat.S_IMODE((folder / "report" / name).stat().st_mode)
        assert mode == 0o644, oct(mode)
    # The efficiency follows from the prior's assumed mass, and says so.
    eta = doc["parameters"]["motor_efficiency"]
    assert "assumed mass" in eta["reason"]
    assert math.isclose(eta["estimate"] * hover["estimate"], _ideal(prior), rel_tol=1e-6)


def _ideal(prior: Any) -> float:
    from agpipe.energy.model import induced_power_w

    return float(induced_power_w(prior.energy))


def test_all_real_logs_with_the_default_prior_report_the_mismatch(
    shared_data: Path, tmp_path: Path
) -> None:
    args = ["calibrate", str(shared_data / "logs"), "--out", str(tmp_path / "r.toml")]
    result = CliRunner().invoke(app, [*args, "--report", str(tmp_path / "rep"), "-q"])
    assert result.exit_code == 1, result.output
    assert "warning: prior mismatch: hover power" in result.output
    assert "runs for energy: 4 used, 4 excluded" in result.output
    robot = load_robot(tmp_path / "r.toml")
    assert any("hover power" in c for c in robot.calibration["contradictions"])
    assert robot.energy.motor_efficiency == 0.58  # never written above 1
    doc = json.loads((tmp_path / "rep" / "calibration.json").read_text())
    _check(doc, SCHEMA)
    excluded = {r["run_id"]: r["excluded_reason"] for r in doc["runs"] if not r["used_for_energy"]}
    assert excluded["px4_sitl_takeoff_land"].startswith("PX4 SITL")
    assert excluded["px4_bench_small"].startswith("bench log")
    accepted = CliRunner().invoke(app, [*args, "-q", "--accept-prior-mismatch"])
    assert accepted.exit_code == 0, accepted.output
    assert "warning: prior mismatch" in accepted.output
