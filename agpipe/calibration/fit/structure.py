"""Choose the model structure the data can tell apart, by Akaike's information criterion (pure).

Candidates, each fitted with :func:`agpipe.calibration.fit.energy.fit_energy`:

- flight: drag on or off (``drag_coefficient`` fitted, or held at 0; compared only when the
  drag-on fit identifies the drag or runs it to 0, since at one speed the two cannot be told
  apart), and the
  climb term ``m*g*vz`` through the motor efficiency or not (``climb_through_motor_efficiency``;
  compared only with at least ``min_samples`` climbing observations);
- driving: a constant standby power (``standby_mode = "per_second"``, watts) or a standby per
  grid move (``"per_step"``, proportional to the moves per second). Without a grid step the
  per-step candidate is fitted on a 1 m step (joules per metre of axis move); the robot file's
  J per move is that times the step, so it can be written only when a step is known.

The criterion of a mode is ``AIC = n ln(RSS / n) + 2 k`` over its used observations, with ``k``
the parameters the fit kept for that mode. A candidate replaces the prior's structure only when
it lowers the AIC by more than 2 (the usual threshold of a real difference); the chosen
structure and every candidate's AIC are reported.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agpipe.calibration.features.observations import PowerObservations, SwitchObservation
from agpipe.calibration.fit.energy import concat_observations, fit_energy
from agpipe.calibration.fit.estimates import EnergyFit
from agpipe.calibration.fit.power_model import predicted_power_w
from agpipe.calibration.records import CalibrationOptions
from agpipe.config import EnergyParams, RobotKind
from agpipe.types import Mode

__all__ = ["NOMINAL_STEP_M", "Candidate", "StructureChoice", "choose_structure"]

NOMINAL_STEP_M = 1.0
_AIC_MARGIN = 2.0
_FLY_PARAMS = ("motor_efficiency", "drag_coefficient")
_DRIVE_PARAMS = ("friction_coefficient", "standby_energy_j", "drag_coefficient")


@dataclass(frozen=True)
class Candidate:
    """One candidate structure of one mode: its label, AIC, parameters and observations."""

    mode: str
    label: str
    aic: float
    k: int
    n: int
    chosen: bool


@dataclass(frozen=True)
class StructureChoice:
    """The prior with the chosen structure's flags, whether drag is off, the step used for a
    per-step standby fit, and every candidate."""

    energy: EnergyParams
    drag_off: bool
    fit_step_m: float | None
    candidates: tuple[Candidate, ...]

    @property
    def summary(self) -> str:
        chosen = [f"{c.mode}: {c.label}" for c in self.candidates if c.chosen]
        return "; ".join(chosen) or "the prior's structure (too few observations to compare)"


def _aic(
    fit: EnergyFit, obs: PowerObservations, step: float | None, mode: Mode, names: Sequence[str]
) -> tuple[float, int, int]:
    sel = obs.used & (obs.mode == mode.code)
    pred = predicted_power_w(fit.energy, obs, step)
    sel &= np.isfinite(pred)
    n = int(np.count_nonzero(sel))
    k = sum(1 for n_ in names if fit.estimate(n_).status == "fitted")
    if n <= k + 1:
        return math.inf, k, n
    rss = float(np.sum((pred[sel] - obs.power_w[sel]) ** 2))
    return n * math.log(max(rss, 1e-12) / n) + 2 * k, k, n


def choose_structure(
    observations: Sequence[PowerObservations],
    switches: Sequence[SwitchObservation],
    prior: EnergyParams,
    options: CalibrationOptions,
    step_m: float | None,
    kind: RobotKind,
) -> StructureChoice:
    """The structure with the lowest AIC per mode (see the module doc)."""
    obs = concat_observations(observations)
    candidates: list[Candidate] = []
    energy = prior
    drag_off = False
    fly_n = int(np.count_nonzero(obs.used & (obs.mode == Mode.FLY.code)))
    if kind.flies and fly_n > 2 * options.min_samples:
        rows: list[tuple[str, float, int, int, dict[str, Any], bool]] = []
        climbs = int(np.count_nonzero(obs.used & (obs.mode == Mode.FLY.code) & (obs.vz_mps > 0.3)))
        throughs = (
            (False, True)
            if climbs >= options.min_samples
            else (prior.climb_through_motor_efficiency,)
        )
        drags: tuple[bool, ...] = (True, False)
        _drag_identified = False
        for drag in drags:
            if not drag and rows and not _drag_identified:
                break  # one speed: drag on and off cannot be told apart; keep the prior's
            for through in throughs:
                flags: dict[str, Any] = {"climb_through_motor_efficiency": through}
                if not drag:
                    flags["drag_coefficient"] = 0.0
                trial = dataclasses.replace(prior, **flags)
                fixed = {} if drag else {"drag_coefficient": "drag off (the chosen structure)"}
                step = step_m if step_m is not None else NOMINAL_STEP_M
                fit = fit_energy(
                    observations, switches, trial, options, step, kind=kind, fixed=fixed
                )
                aic, k, n = _aic(fit, obs, step, Mode.FLY, _FLY_PARAMS)
                cd = fit.estimate("drag_coefficient")
                to_zero = cd.reason.startswith("the estimate ran to its bound 0")
                if drag and (cd.status == "fitted" or to_zero):
                    _drag_identified = True  # fitted, or the data push it to 0: compare "off"
                label = (
                    f"drag {'on' if drag else 'off'}, climb "
                    f"{'through' if through else 'not through'} the motor efficiency"
                )
                is_prior = through == prior.climb_through_motor_efficiency and drag
                rows.append((label, aic, k, n, flags, is_prior))
        best = _pick(rows)
        for i, (label, aic, k, n, _, _) in enumerate(rows):
            candidates.append(Candidate("fly", label, aic, k, n, i == best))
        energy = dataclasses.replace(energy, **rows[best][4])
        drag_off = "drag_coefficient" in rows[best][4]
    drive_n = int(np.count_nonzero(obs.used & (obs.mode == Mode.DRIVE.code)))
    fit_step = step_m
    if kind.drives and drive_n > 2 * options.min_samples:
        rows = []
        for mode in ("per_second", "per_step"):
            step = step_m if step_m is not None else NOMINAL_STEP_M
            trial = dataclasses.replace(energy, standby_mode=mode)
            fixed = {"drag_coefficient": "drag off (the chosen structure)"} if drag_off else {}
            fit = fit_energy(observations, switches, trial, options, step, kind=kind, fixed=fixed)
            aic, k, n = _aic(fit, obs, step, Mode.DRIVE, _DRIVE_PARAMS)
            label = (
                "constant standby power (per_second)"
                if mode == "per_second"
                else "standby per grid move (per_step)"
            )
            rows.append((label, aic, k, n, {"standby_mode": mode}, mode == prior.standby_mode))
        best = _pick(rows)
        for i, (label, aic, k, n, _, _) in enumerate(rows):
            candidates.append(Candidate("drive", label, aic, k, n, i == best))
        energy = dataclasses.replace(energy, **rows[best][4])
        if energy.standby_mode == "per_step" and step_m is None:
            fit_step = NOMINAL_STEP_M
    elif energy.standby_mode == "per_step" and step_m is None and drive_n:
        fit_step = None
    return StructureChoice(energy, drag_off, fit_step, tuple(candidates))


def _pick(rows: Sequence[tuple[str, float, int, int, dict[str, Any], bool]]) -> int:
    """The lowest AIC, unless it beats the prior's structure by no more than the margin."""
    aics = [r[1] for r in rows]
    best = int(np.argmin(aics))
    prior = next((i for i, r in enumerate(rows) if r[5]), best)
    if math.isfinite(aics[prior]) and aics[best] > aics[prior] - _AIC_MARGIN:
        return prior
    return best
