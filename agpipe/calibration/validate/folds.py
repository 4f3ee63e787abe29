"""Validation folds that cannot leak, by construction (pure).

A fold is fitted by :func:`fit_fold` from :class:`TrainingRun` records only: the structure
choice, the fit, each training run's hover power, the hover-thrust proxy and the predictive
spread all come from its training runs. A run it predicts enters only as a :class:`BlindRun`,
a type with no battery field: the motion at the measurement's sample times (when the battery
reported, never what), the modes of the mode source (never relabelled by power), its per-run
facts (mass) and non-power telemetry (PX4's hover-thrust estimate). :func:`predict` maps a
fold and a blind run to the energy of each mode and its 90 % interval, whose spread comes
from the fold's training runs too (:func:`~agpipe.calibration.validate.spread.training_spread`).

The energy compared is that of the observations in drive or flight with finite motion (every
one, not only those clear of changes), plus one ``transform_energy_j`` per transition of the
mode source that the measurement covers. Transitions count as flight (as in
:mod:`agpipe.energy.uncertainty`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from agpipe.calibration.features.observations import PowerObservations, SwitchObservation
from agpipe.calibration.fit.energy import fit_energy
from agpipe.calibration.fit.estimates import EnergyFit
from agpipe.calibration.fit.power_model import predicted_power_w
from agpipe.calibration.fit.structure import StructureChoice, choose_structure
from agpipe.calibration.fleet.configurations import (
    HoverProxy,
    hover_proxy,
    run_hover,
    with_hover_power,
)
from agpipe.calibration.records import CalibrationOptions, IntArray
from agpipe.calibration.validate.spread import log_error, training_spread
from agpipe.config import EnergyParams, RobotKind
from agpipe.energy.uncertainty import EnergyUncertainty, energy_interval
from agpipe.types import FloatArray, Mode

__all__ = [
    "INTERVAL_LEVEL",
    "BlindRun",
    "FoldModel",
    "ModeEnergy",
    "Prediction",
    "TrainingRun",
    "blind_run",
    "fit_fold",
    "measured_energy",
    "model_energy",
    "predict",
]

INTERVAL_LEVEL = 0.9
"""The central probability of a held-out prediction's interval (``energy_heldout_p05_j`` to
``energy_heldout_p95_j``)."""


@dataclass(frozen=True, eq=False)
class BlindRun:
    """What a predicted run shows the model: no battery field (see the module doc).

    Per observation: time and the time it stands for (s), 3D and horizontal speed, vertical
    rate (m/s), mean cubed speed (m^3/s^3), the course's grid step factor, the mode-source mode
    and regime codes; ``transitions`` the transitions the measurement covers; ``mass_kg`` the
    run's own mass (runs CSV; NaN: unknown), ``hover_thrust`` PX4's estimate (NaN: none)."""

    run_id: str
    t_s: FloatArray
    duration_s: FloatArray
    speed_mps: FloatArray
    hspeed_mps: FloatArray
    vz_mps: FloatArray
    speed3: FloatArray
    step_factor: FloatArray
    mode: IntArray
    regime: IntArray
    transitions: int
    mass_kg: float = math.nan
    hover_thrust: float = math.nan

    @property
    def predicted(self) -> np.ndarray:
        """The observations whose energy is predicted: drive or flight with finite motion."""
        moving = (self.mode == Mode.DRIVE.code) | (self.mode == Mode.FLY.code)
        finite = np.isfinite(self.speed_mps) & np.isfinite(self.hspeed_mps)
        finite &= np.isfinite(self.vz_mps) & np.isfinite(self.speed3)
        finite &= np.isfinite(self.step_factor)
        return np.asarray(moving & finite, bool)

    def observations(self) -> PowerObservations:
        """The motion as :class:`PowerObservations` for the power model, power NaN."""
        nan = np.full(self.t_s.shape, np.nan)
        return PowerObservations(
            self.run_id,
            "blind",
            self.t_s,
            self.duration_s,
            nan,
            self.speed_mps,
            self.hspeed_mps,
            self.vz_mps,
            self.speed3,
            self.step_factor,
            self.mode,
            self.regime,
            np.zeros(self.t_s.shape, bool),
            np.full(self.t_s.shape, self.mass_kg),
        )


def blind_run(
    obs: PowerObservations,
    switches: Sequence[SwitchObservation],
    mass_kg: float,
    hover_thrust: float,
) -> BlindRun:
    """The blind view of a run's observations *as the mode source labels them* (before any
    relabelling by power) and its covered transitions."""
    return BlindRun(
        obs.run_id,
        obs.t_s,
        obs.duration_s,
        obs.speed_mps,
        obs.hspeed_mps,
        obs.vz_mps,
        obs.speed3,
        obs.step_factor,
        obs.mode,
        obs.regime,
        len(switches),
        mass_kg,
        hover_thrust,
    )


@dataclass(frozen=True)
class ModeEnergy:
    """Energy (J) of a run in flight (with its transitions) and driving; NaN where unknown."""

    fly_j: float
    drive_j: float

    @property
    def total_j(self) -> float:
        return self.fly_j + self.drive_j


def measured_energy(
    blind: BlindRun, power_w: FloatArray, switches: Sequence[SwitchObservation]
) -> ModeEnergy:
    """The measured energy over the observations :attr:`BlindRun.predicted` compares."""
    mask = blind.predicted
    e = power_w * blind.duration_s
    fly = float(np.sum(e[mask & (blind.mode == Mode.FLY.code)]))
    drive = float(np.sum(e[mask & (blind.mode == Mode.DRIVE.code)]))
    return ModeEnergy(fly + float(sum(s.energy_j for s in switches)), drive)


@dataclass(frozen=True, eq=False)
class TrainingRun:
    """A run a fold may fit on: its screened observations and transitions, its blind view
    and its measured energy over that view (for the spread of the predictions)."""

    run_id: str
    observations: PowerObservations
    switches: tuple[SwitchObservation, ...]
    blind: BlindRun
    measured: ModeEnergy


@dataclass(frozen=True, eq=False)
class FoldModel:
    """A fold fitted on ``training`` only: the parameters, the structure, the step the fit
    used (J per metre for a per-step standby without a grid step), the hover-thrust proxy
    (None with per-run masses or without thrust), the log errors of the training runs per
    mode (``fly_residuals``, ``drive_residuals``) with the parameters each mode has spent
    (``fly_params``, ``drive_params``), and the predictive spread they give (None: too few
    runs for one)."""

    energy: EnergyParams
    fit: EnergyFit
    structure: StructureChoice
    step_m: float | None
    proxy: HoverProxy | None
    training: tuple[str, ...]
    fly_residuals: tuple[float, ...] = ()
    drive_residuals: tuple[float, ...] = ()
    fly_params: int = 0
    drive_params: int = 0
    uncertainty: EnergyUncertainty | None = None


def fit_fold(
    training: Sequence[TrainingRun],
    prior: EnergyParams,
    options: CalibrationOptions,
    step_m: float | None,
    kind: RobotKind,
    *,
    empty_reason: str = "no power observation",
    start: Mapping[str, float] | None = None,
) -> FoldModel:
    """Structure, fit, hover powers and proxy from ``training`` alone (see the module doc).
    ``start``: starting values of the fitted parameters (from runs none of which is predicted
    with this fold)."""
    obs = [t.observations for t in training]
    switches = [s for t in training for s in t.switches]
    structure = choose_structure(obs, switches, prior, options, step_m, kind)
    fit_step = structure.fit_step_m if step_m is None else step_m
    fixed = {"drag_coefficient": "drag off (the chosen structure)"} if structure.drag_off else {}
    fit = fit_energy(
        obs,
        switches,
        structure.energy,
        options,
        fit_step,
        empty_reason=empty_reason,
        kind=kind,
        fixed=fixed,
        start=start,
    )
    energy = fit.energy
    has_mass = any(math.isfinite(t.blind.mass_kg) for t in training)
    thrust = {
        t.run_id: t.blind.hover_thrust for t in training if math.isfinite(t.blind.hover_thrust)
    }
    proxy = None
    if kind.flies and not has_mass and len(thrust) >= 3:
        used = {t.run_id: t.observations for t in training if t.run_id in thrust}
        proxy = hover_proxy(run_hover(used, energy, options, fit_step), thrust)
    model = FoldModel(energy, fit, structure, fit_step, proxy, tuple(t.run_id for t in training))
    fly_res: list[float] = []
    drive_res: list[float] = []
    for t in training:
        got = predict(model, t.blind).energy
        for res, m, p in (
            (fly_res, t.measured.fly_j, got.fly_j),
            (drive_res, t.measured.drive_j, got.drive_j),
        ):
            if (e := log_error(m, p)) is not None:
                res.append(e)
    # The proxy's intercept takes the efficiency's place; its exponent is one more.
    fly_params = _fitted(fit, _FLY_PARAMETERS) + (1 if proxy is not None else 0)
    drive_params = _fitted(fit, _DRIVE_PARAMETERS)
    spread = training_spread(
        fly_res, drive_res, fly_params, drive_params, f"training runs of a fold ({len(training)})"
    )
    return dataclasses.replace(
        model,
        fly_residuals=tuple(fly_res),
        drive_residuals=tuple(drive_res),
        fly_params=fly_params,
        drive_params=drive_params,
        uncertainty=spread,
    )


# The parameters whose fit makes each mode's in-sample run errors smaller than a held-out
# run's (the transform energy is fitted on the transitions, which are a small part of a run).
_FLY_PARAMETERS = ("motor_efficiency", "drag_coefficient")
_DRIVE_PARAMETERS = ("friction_coefficient", "standby_energy_j")


def _fitted(fit: EnergyFit, names: Sequence[str]) -> int:
    return sum(1 for e in fit.estimates if e.name in names and e.status == "fitted")


@dataclass(frozen=True)
class Prediction:
    """A blind run's model energy per mode (``energy``), the prediction (``median_j``: the
    model corrected by the fold's bias, when it has a spread), its :data:`INTERVAL_LEVEL`
    interval (J; NaN when the fold has no spread) and how it was predicted."""

    energy: ModeEnergy
    basis: str
    median_j: float
    p05_j: float = math.nan
    p95_j: float = math.nan


def predict(model: FoldModel, blind: BlindRun, how: str = "fit on the other runs") -> Prediction:
    """The energy ``model`` predicts for ``blind`` (its mass, else its hover thrust through
    the proxy, else the fold's fleet parameters)."""
    params, basis = model.energy, how
    if math.isfinite(blind.mass_kg):
        basis = f"{how} with the run's own mass (runs CSV)"
    elif model.proxy is not None and math.isfinite(blind.hover_thrust):
        hover = model.proxy.predict(blind.hover_thrust)
        params = with_hover_power(params, hover)
        basis = f"{how}; its hover power {hover:.1f} W from its hover thrust estimate"
    energy = model_energy(params, blind, model.step_m)
    unc = model.uncertainty
    if unc is None or not math.isfinite(energy.total_j):
        return Prediction(energy, basis, energy.total_j)
    fly, drive = max(energy.fly_j, 0.0), max(energy.drive_j, 0.0)
    lo, _, hi = energy_interval(fly, drive, unc, INTERVAL_LEVEL)
    # Each mode's median: its model energy times exp(bias).
    median = fly * math.exp(unc.fly_log_bias) + drive * math.exp(unc.drive_log_bias)
    return Prediction(energy, f"{basis}, times the fold's bias", median, lo, hi)


def model_energy(params: EnergyParams, blind: BlindRun, step_m: float | None) -> ModeEnergy:
    """The energy per mode ``params`` give for ``blind``'s motion and transitions."""
    mask = blind.predicted
    e = predicted_power_w(params, blind.observations(), step_m) * blind.duration_s
    fly = float(np.sum(e[mask & (blind.mode == Mode.FLY.code)]))
    drive = float(np.sum(e[mask & (blind.mode == Mode.DRIVE.code)]))
    return ModeEnergy(fly + blind.transitions * params.transform_energy_j, drive)
