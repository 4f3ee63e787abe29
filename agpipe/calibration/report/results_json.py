"""``REPORT/calibration.json``: the calibration's outcome, machine-readable (pure + one writer).

Per run: ``run_id``, ``role`` (``fit``: leave-one-run-out; ``holdout``: given with
``--holdout``), ``used_for_energy``, ``excluded_reason``, ``flight_power_w_median``,
``airborne_s``, ``configuration``, ``mass_kg``, ``energy_measured_j``, ``energy_predicted_j``
(the fit on all runs, in the run's configuration), ``energy_heldout_j`` (fitted without the run,
predicted from its motion and facts; for a holdout run, the fit on all runs), its 90 % interval
``energy_heldout_p05_j`` to ``energy_heldout_p95_j`` and ``heldout_basis``. Per fitted
parameter: ``value``, ``estimate``, ``ci_low``, ``ci_high``, ``status``, ``reason``.
``uncertainty`` is the robot file's ``[uncertainty]`` (or null). Non-finite numbers are
``null``. Schema: ``schemas/calibration.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from agpipe.calibration.calibrate import CalibrationResult
from agpipe.calibration.prepared import RunCalibration
from agpipe.files import atomic_path

__all__ = ["SCHEMA_VERSION", "calibration_json", "write_calibration_json"]

SCHEMA_VERSION = 2


def _num(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _run_facts(p: RunCalibration) -> dict[str, Any]:
    screen = p.screen
    return {
        "flight_power_w_median": _num(screen.flight_power_w_median) if screen else None,
        "airborne_s": _num(screen.airborne_s) if screen else None,
        "mass_kg": _num(p.run.mass_kg),
    }


def _uncertainty(result: CalibrationResult) -> dict[str, Any] | None:
    unc = result.uncertainty
    if unc is None:
        return None
    doc = unc.as_dict()
    doc["dof"] = _num(unc.dof)
    return doc


def calibration_json(result: CalibrationResult) -> dict[str, Any]:
    """The document (see the module doc)."""
    checks = {c.run_id: c for c in result.validation}
    runs = []
    for role, group in (("fit", result.runs), ("holdout", result.holdout)):
        for p in group:
            c = checks.get(p.run.run_id)
            used = "energy" in p.used_for if role == "fit" else False
            reason = ""
            if p.screen is not None and p.screen.reason:
                reason = p.screen.reason
            elif role == "fit" and not used:
                reason = "no power observation clear of mode and regime changes"
            runs.append(
                {
                    "run_id": p.run.run_id,
                    "role": role,
                    "used_for_energy": used,
                    "excluded_reason": reason,
                    **_run_facts(p),
                    "configuration": c.configuration if c else "",
                    "energy_measured_j": _num(c.measured_j) if c else None,
                    "energy_predicted_j": _num(c.calibrated_j) if c else None,
                    "energy_heldout_j": _num(c.held_out_j) if c else None,
                    "energy_heldout_p05_j": _num(c.held_out_p05_j) if c else None,
                    "energy_heldout_p95_j": _num(c.held_out_p95_j) if c else None,
                    "heldout_error": _num(c.held_out_error) if c else None,
                    "heldout_basis": c.held_out_basis if c else "",
                }
            )
    parameters = {
        e.name: {
            "unit": e.unit,
            "prior": _num(e.prior),
            "value": _num(e.value),
            "estimate": _num(e.estimate),
            "ci_low": _num(e.ci_low),
            "ci_high": _num(e.ci_high),
            "n_samples": e.n_samples,
            "status": e.status,
            "reason": e.reason,
        }
        for e in result.energy.estimates
    }
    structure = result.structure
    return {
        "schema_version": SCHEMA_VERSION,
        "kind": result.kind.value,
        "structure": structure.summary if structure else "",
        "structure_candidates": [
            {
                "mode": c.mode,
                "label": c.label,
                "aic": _num(c.aic),
                "k": c.k,
                "n": c.n,
                "chosen": c.chosen,
            }
            for c in (structure.candidates if structure else ())
        ],
        "screening": result.screen_summary,
        "contradictions": list(result.contradictions),
        "configurations": [
            {"name": c.name, "runs": list(c.runs), "hover_power_w": _num(c.hover_power_w)}
            for c in result.configurations
        ],
        "parameters": parameters,
        "uncertainty": _uncertainty(result),
        "runs": runs,
    }


def write_calibration_json(result: CalibrationResult, folder: Path) -> Path:
    """Write ``folder/calibration.json`` atomically, mode 0644."""
    path = folder / "calibration.json"
    text = json.dumps(calibration_json(result), indent=2, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
        tmp.chmod(0o644)
    return path
