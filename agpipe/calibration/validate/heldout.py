"""Held-out checks of the energy the model predicts for a run against what it used (pure).

For each run with measured power, the parameters are fitted again on the *other* runs and the
run's energy is predicted blind (:mod:`agpipe.calibration.validate.folds`), with the prior and
with the fit on all runs. A run's energy is ``sum(P * dt)`` over its drive and flight
observations the model can predict (every observation with motion, not only those clear of
changes), plus its measured transitions against ``transform_energy_j`` each.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RunEnergyCheck"]


@dataclass(frozen=True)
class RunEnergyCheck:
    """Energies (J) of one run: measured, and predicted with the prior, with the fit on all runs
    (in the run's own configuration) and held out: fitted without this run, predicted from its
    motion and facts only (``held_out_basis`` says which), with its 90 % interval
    (``held_out_p05_j``, ``held_out_p95_j``), the measured energy per mode (flight with its
    transitions, driving) and the held-out fold's model energy per mode (before the fold's
    bias, which ``held_out_j`` includes). NaN where it cannot be said."""

    run_id: str
    duration_s: float
    measured_j: float
    prior_j: float
    calibrated_j: float
    held_out_j: float
    used_for_energy: bool = True
    excluded_reason: str = ""
    role: str = "fit"  # "fit" (leave-one-run-out) | "holdout" (--holdout)
    configuration: str = ""
    held_out_basis: str = ""
    held_out_p05_j: float = float("nan")
    held_out_p95_j: float = float("nan")
    measured_fly_j: float = float("nan")
    measured_drive_j: float = float("nan")
    held_out_fly_j: float = float("nan")
    held_out_drive_j: float = float("nan")

    @staticmethod
    def _error(predicted: float, measured: float) -> float:
        return (predicted - measured) / measured if measured != 0.0 else float("nan")

    @property
    def prior_error(self) -> float:
        return self._error(self.prior_j, self.measured_j)

    @property
    def held_out_error(self) -> float:
        return self._error(self.held_out_j, self.measured_j)

    @property
    def calibrated_error(self) -> float:
        return self._error(self.calibrated_j, self.measured_j)

    @property
    def inside_interval(self) -> bool | None:
        """Whether the measured energy lies in the held-out 90 % interval (None: no
        interval)."""
        lo, hi = self.held_out_p05_j, self.held_out_p95_j
        if not (np.isfinite(lo) and np.isfinite(hi) and np.isfinite(self.measured_j)):
            return None
        return bool(lo <= self.measured_j <= hi)
