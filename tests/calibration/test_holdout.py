"""``--holdout`` and the runs CSV on the simulated campaign: REPORT/calibration.json holds the
held-out run's prediction, and every training run's leave-one-run-out energy."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from agpipe.calibration.fleet.configurations import RunHover, hover_proxy, read_runs_csv
from agpipe.cli.main import app
from agpipe.config import RobotParams, load_robot
from agpipe.errors import CalibrationError
from tests.calibration.conftest import PAPER_ROBOT, SimulatedCampaign


@pytest.fixture(scope="module")
def report(campaign: SimulatedCampaign, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("holdout")
    result = CliRunner().invoke(
        app, campaign.calibrate_args(1, out, "--holdout", str(campaign.held_out), "-q")
    )
    assert result.exit_code == 0, result.output
    assert "runs for energy: 2 used, 0 excluded" in result.output
    doc: dict[str, Any] = json.loads((out / "report" / "calibration.json").read_text())
    return doc


def test_held_out_run_is_predicted_from_the_fit(report: dict[str, Any]) -> None:
    roles = {r["run_id"]: r for r in report["runs"]}
    held = [r for r in roles.values() if r["role"] == "holdout"]
    assert len(held) == 1 and not held[0]["used_for_energy"]
    error = held[0]["energy_heldout_j"] / held[0]["energy_measured_j"] - 1.0
    assert abs(error) < 0.01, error
    fit = [r for r in roles.values() if r["role"] == "fit"]
    assert len(fit) == 2
    for r in fit:
        assert r["used_for_energy"] and math.isfinite(r["heldout_error"])
        assert abs(r["heldout_error"]) < 0.01
        assert r["heldout_basis"] == "fit on the other runs"
    eta = report["parameters"]["motor_efficiency"]
    assert eta["status"] == "fitted" and eta["ci_low"] <= eta["value"] <= eta["ci_high"]


def test_runs_csv_masses_and_payloads(tmp_path: Path) -> None:
    prior = RobotParams()
    path = tmp_path / "runs.csv"
    path.write_text("run_id,mass_kg,payload_kg\na,40,\nb.bag,,2.5\n")
    assert read_runs_csv(path, prior) == {"a": 40.0, "b.bag": prior.energy.mass_kg + 2.5}
    path.write_text("run_id,mass_kg\nc,heavy\n")
    with pytest.raises(CalibrationError, match="line 2: mass_kg = 'heavy' is not a number"):
        read_runs_csv(path, prior)
    path.write_text("mass_kg\n3\n")
    with pytest.raises(CalibrationError, match="run_id"):
        read_runs_csv(path, prior)


def test_hover_thrust_proxy_predicts_hover_power_as_thrust_to_the_1_5() -> None:
    # Hover power ~ mass^1.5 and hover thrust ~ mass: the fit finds the exponent.
    thrust = {f"r{i}": 0.4 + 0.05 * i for i in range(5)}
    hovers = [RunHover(r, 200.0 * (h / 0.4) ** 1.5, math.nan, math.nan) for r, h in thrust.items()]
    proxy = hover_proxy(hovers, thrust)
    assert proxy is not None and proxy.n == 5
    assert proxy.b == pytest.approx(1.5, abs=1e-9) and proxy.loo_error < 1e-9
    assert proxy.predict(0.5) == pytest.approx(200.0 * 1.25**1.5)
    assert load_robot(PAPER_ROBOT).kind.value == "hybrid"


def test_runs_without_a_row_in_the_runs_csv_are_named() -> None:
    from agpipe.calibration.paths import _with_masses
    from agpipe.calibration.records import RunStreams

    def run(run_id: str, source: str) -> RunStreams:
        return RunStreams(run_id, source, "", "csv", False, 0, None, None, None, None, None)

    runs = [run("1", "/fleet/flights/1.csv"), run("x", "/logs/a.bag"), run("y", "")]
    matched, unmatched = _with_masses(runs, {"1": 2.7, "a.bag": 3.0})
    assert [r.mass_kg for r in matched[:2]] == [2.7, 3.0] and math.isnan(matched[2].mass_kg)
    assert unmatched == ["y"]
    assert _with_masses(runs, None) == (runs, [])
