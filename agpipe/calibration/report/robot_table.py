"""The robot file's ``[calibration]`` table: provenance and every outcome (pure)."""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Sequence
from typing import Any

import agpipe
from agpipe.calibration.fit.estimates import EnergyFit, ParamEstimate
from agpipe.calibration.fit.limits import LimitEstimate, LimitsFit
from agpipe.calibration.prepared import RunCalibration
from agpipe.calibration.validate.heldout import RunEnergyCheck

__all__ = ["calibration_table"]


def _finite(table: dict[str, Any]) -> dict[str, Any]:
    """The table without non-finite numbers (TOML readers differ on nan)."""
    return {k: v for k, v in table.items() if not (isinstance(v, float) and not math.isfinite(v))}


# The columns of each outcome's row, in the robot file's order: what the file gets first.
_OUTCOME = ("status", "prior", "value")
_PARAM_COLUMNS = (*_OUTCOME, "estimate", "ci_low", "ci_high", "std_error", "n_samples", "reason")
_LIMIT_COLUMNS = (*_OUTCOME, "observed", "maximum", "percentile", "n_samples", "source", "reason")


def _row(e: ParamEstimate | LimitEstimate, columns: tuple[str, ...]) -> dict[str, Any]:
    return _finite({k: getattr(e, k) for k in columns})


def calibration_table(
    prepared: Sequence[RunCalibration],
    energy: EnergyFit,
    limits: LimitsFit,
    validation: Sequence[RunEnergyCheck],
    prior_source: str,
    step_m: float | None,
    when: dt.datetime,
) -> dict[str, Any]:
    """The ``[calibration]`` table of the robot file: provenance and every outcome."""
    table: dict[str, Any] = {
        "date": when.isoformat(),
        "agpipe_version": agpipe.__version__,
        "prior": prior_source or "the paper's robot (built-in default)",
        "runs": [p.run.run_id for p in prepared],
    }
    if step_m is not None:
        table["drive_step_m"] = float(step_m)
    table["sources"] = {
        p.run.run_id: _finite(
            {
                "source": p.run.source,
                "sha256": p.run.sha256,
                "format": p.run.log_format,
                "simulated": p.run.simulated,
                "used_for": list(p.used_for),
            }
        )
        for p in prepared
    }
    table["parameters"] = {e.name: _row(e, _PARAM_COLUMNS) for e in energy.estimates}
    rows = {
        e.name.replace(" (body attitude)", "_body"): _row(e, _LIMIT_COLUMNS)
        for e in limits.estimates
    }
    rows[limits.turn_radius.name] = _row(limits.turn_radius, _LIMIT_COLUMNS)
    table["limits"] = rows
    table["fit"] = {
        r.regime: _finite({"n": r.n, "r2": r.r2, "rmse_w": r.rmse_w, "bias_w": r.bias_w})
        for r in (*energy.regimes, energy.overall)
    }
    if validation:
        table["validation"] = {
            v.run_id: _finite(
                {
                    "measured_j": v.measured_j,
                    "prior_j": v.prior_j,
                    "calibrated_j": v.calibrated_j,
                    "held_out_j": v.held_out_j,
                    "held_out_p05_j": v.held_out_p05_j,
                    "held_out_p95_j": v.held_out_p95_j,
                }
            )
            for v in validation
        }
    return table
