"""Leave-one-run-out check of the energy the model predicts for a run against what it used.

For each run with measured power, the parameters are fitted again on the *other* runs and the
run's energy is predicted with them, with the prior and with the fit on all runs. A run's
energy is ``sum(P * dt)`` over its drive and flight observations the model can predict (every
observation with motion, not only those clear of changes), plus its measured transitions
against ``transform_energy_j`` each (pure).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from agpipe.calibration.fit_energy import EnergyFit, fit_energy
from agpipe.calibration.observations import PowerObservations, SwitchObservation
from agpipe.calibration.power_model import predicted_power_w
from agpipe.calibration.records import MODE_DRIVE, MODE_FLY, CalibrationOptions
from agpipe.config import EnergyParams

__all__ = ["RunEnergyCheck", "leave_one_run_out", "run_energy_j"]


@dataclass(frozen=True)
class RunEnergyCheck:
    """Energies (J) of one run: measured, and predicted with the prior, with the fit on all runs
    and with the fit on the other runs only (NaN when no other run has power)."""

    run_id: str
    duration_s: float
    measured_j: float
    prior_j: float
    calibrated_j: float
    held_out_j: float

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


def _predictable(obs: PowerObservations, prior: EnergyParams, step_m: float | None) -> np.ndarray:
    pred = predicted_power_w(prior, obs, step_m)
    moving_modes = (obs.mode == MODE_DRIVE) | (obs.mode == MODE_FLY)
    return np.asarray(moving_modes & np.isfinite(pred) & np.isfinite(obs.power_w))


def run_energy_j(
    obs: PowerObservations,
    switches: Sequence[SwitchObservation],
    params: EnergyParams,
    mask: np.ndarray,
    step_m: float | None,
) -> tuple[float, float]:
    """(measured, predicted) energy in joules of the observations in ``mask`` and the switches."""
    pred = predicted_power_w(params, obs, step_m)
    measured = float(np.sum(obs.power_w[mask] * obs.duration_s[mask]))
    predicted = float(np.sum(pred[mask] * obs.duration_s[mask]))
    measured += float(sum(s.energy_j for s in switches))
    predicted += len(switches) * params.transform_energy_j
    return measured, predicted


def leave_one_run_out(
    observations: Mapping[str, PowerObservations],
    switches: Mapping[str, Sequence[SwitchObservation]],
    prior: EnergyParams,
    calibrated: EnergyParams,
    options: CalibrationOptions,
    step_m: float | None = None,
    fit: Callable[..., EnergyFit] = fit_energy,
) -> tuple[RunEnergyCheck, ...]:
    """One :class:`RunEnergyCheck` per run that has predictable observations."""
    checks = []
    for run_id, obs in observations.items():
        mask = _predictable(obs, prior, step_m)
        if not mask.any():
            continue
        run_switches = switches.get(run_id, ())
        measured, prior_j = run_energy_j(obs, run_switches, prior, mask, step_m)
        _, calibrated_j = run_energy_j(obs, run_switches, calibrated, mask, step_m)
        others = [o for r, o in observations.items() if r != run_id]
        held_out = float("nan")
        if any(o.used.any() for o in others):
            other_switches = [s for r, ss in switches.items() if r != run_id for s in ss]
            loo = fit(others, other_switches, prior, options, step_m)
            _, held_out = run_energy_j(obs, run_switches, loo.energy, mask, step_m)
        duration = float(np.sum(obs.duration_s[mask]))
        checks.append(RunEnergyCheck(run_id, duration, measured, prior_j, calibrated_j, held_out))
    return tuple(checks)
