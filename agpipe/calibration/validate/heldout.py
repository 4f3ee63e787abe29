"""Held-out checks of the energy the model predicts for a run against what it used.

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

from agpipe.calibration.features.observations import PowerObservations, SwitchObservation
from agpipe.calibration.fit.energy import fit_energy
from agpipe.calibration.fit.estimates import EnergyFit
from agpipe.calibration.fit.power_model import predicted_power_w
from agpipe.calibration.records import CalibrationOptions
from agpipe.config import EnergyParams
from agpipe.types import Mode

__all__ = ["HeldOut", "RunEnergyCheck", "leave_one_run_out", "predictable", "run_energy_j"]


@dataclass(frozen=True)
class RunEnergyCheck:
    """Energies (J) of one run: measured, and predicted with the prior, with the fit on all runs
    (in the run's own configuration) and held out: fitted without this run, predicted from its
    motion and facts only (``held_out_basis`` says which). NaN where it cannot be said."""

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


def predictable(obs: PowerObservations, prior: EnergyParams, step_m: float | None) -> np.ndarray:
    """The observations whose energy is compared: drive and flight with a model power."""
    pred = predicted_power_w(prior, obs, step_m)
    moving_modes = (obs.mode == Mode.DRIVE.code) | (obs.mode == Mode.FLY.code)
    return np.asarray(moving_modes & np.isfinite(pred) & np.isfinite(obs.power_w))


def run_energy_j(
    obs: PowerObservations,
    switches: Sequence[SwitchObservation],
    params: EnergyParams,
    mask: np.ndarray,
    step_m: float | None,
) -> tuple[float, float]:
    """(measured, predicted) energy in joules of the observations in ``mask`` and the switches.

    The prediction uses the observations' motion, times and mass only, never their power."""
    pred = predicted_power_w(params, obs, step_m)
    measured = float(np.sum(obs.power_w[mask] * obs.duration_s[mask]))
    predicted = float(np.sum(pred[mask] * obs.duration_s[mask]))
    measured += float(sum(s.energy_j for s in switches))
    predicted += len(switches) * params.transform_energy_j
    return measured, predicted


HeldOut = Callable[[str, Sequence[str]], tuple[EnergyParams, str] | None]
"""(run id, the runs to fit on) -> the parameters to predict that run with and how they were
found, or None when nothing can be fitted."""


def leave_one_run_out(
    observations: Mapping[str, PowerObservations],
    switches: Mapping[str, Sequence[SwitchObservation]],
    prior: EnergyParams,
    calibrated: EnergyParams | Mapping[str, EnergyParams],
    options: CalibrationOptions,
    step_m: float | None = None,
    fit: Callable[..., EnergyFit] = fit_energy,
    *,
    used: Sequence[str] | None = None,
    held_out: HeldOut | None = None,
) -> tuple[RunEnergyCheck, ...]:
    """One :class:`RunEnergyCheck` per run that has predictable observations.

    ``calibrated`` is the fit on all runs, or per run (its configuration's); ``used`` the runs
    that may be fitted on (default: all); ``held_out`` predicts a run from the others (default:
    refit on the other used runs with ``fit``)."""
    fit_on = list(used) if used is not None else list(observations)
    checks = []
    for run_id, obs in observations.items():
        mask = predictable(obs, prior, step_m)
        if not mask.any():
            continue
        run_switches = switches.get(run_id, ())
        measured, prior_j = run_energy_j(obs, run_switches, prior, mask, step_m)
        own = calibrated if isinstance(calibrated, EnergyParams) else calibrated[run_id]
        _, calibrated_j = run_energy_j(obs, run_switches, own, mask, step_m)
        others = [r for r in fit_on if r != run_id and observations[r].used.any()]
        value, basis = float("nan"), "no other run to fit on"
        if others:
            if held_out is not None:
                got = held_out(run_id, others)
            else:
                other_switches = [s for r in others for s in switches.get(r, ())]
                loo = fit([observations[r] for r in others], other_switches, prior, options, step_m)
                got = (loo.energy, "fit on the other runs")
            if got is not None:
                _, value = run_energy_j(obs, run_switches, got[0], mask, step_m)
                basis = got[1]
        duration = float(np.sum(obs.duration_s[mask]))
        checks.append(
            RunEnergyCheck(
                run_id, duration, measured, prior_j, calibrated_j, value, held_out_basis=basis
            )
        )
    return tuple(checks)
