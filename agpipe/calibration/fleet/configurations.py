"""Fleets and payloads: per-run hover power, configurations, per-run facts and the hover-thrust
proxy, and the energy a run is predicted to use (pure).

A run's hover power ``P_h`` (W) is fitted from that run alone, every other parameter held at the
fleet fit. Runs of one airframe whose hover powers differ by more than their intervals (payload,
battery, propellers) are split into configurations: sorted by ``P_h``, a new configuration starts
where the next run's interval does not overlap the current configuration's.

A run's own facts (a runs CSV: ``run_id`` and ``mass_kg`` or ``payload_kg``) enter the model as its
mass. Without them, PX4's hover thrust estimate (normalised thrust to hover, about proportional to
the mass) is a proxy: ``log P_h = a + b log h`` over the runs that have both predicts the hover
power of a run from its thrust alone.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agpipe.calibration.features.observations import PowerObservations
from agpipe.calibration.fit.energy import fit_energy
from agpipe.calibration.records import CalibrationOptions
from agpipe.config import EnergyParams, RobotKind, RobotParams
from agpipe.energy.model import induced_power_w
from agpipe.errors import CalibrationError
from agpipe.run_facts import RunsMap, read_run_facts

__all__ = [
    "Configuration",
    "HoverProxy",
    "RunHover",
    "configurations",
    "hover_proxy",
    "read_runs_csv",
    "run_hover",
    "with_hover_power",
]

_MIN_GAP = 0.03  # relative hover-power gap below which runs are one configuration anyway


@dataclass(frozen=True)
class RunHover:
    """One run's own hover power (W) with its 95 % interval."""

    run_id: str
    hover_power_w: float
    ci_low: float
    ci_high: float


@dataclass(frozen=True)
class Configuration:
    """Runs of one configuration and their hover power (W; median of the runs, with range)."""

    name: str
    runs: tuple[str, ...]
    hover_power_w: float
    low_w: float
    high_w: float


@dataclass(frozen=True)
class HoverProxy:
    """``P_h = exp(a) * h**b`` from PX4's hover thrust ``h``, fitted on ``n`` runs; ``r2`` of the
    log fit and the median leave-one-out error of the predicted hover power (fraction)."""

    a: float
    b: float
    n: int
    r2: float
    loo_error: float

    def predict(self, hover_thrust: float) -> float:
        return float(math.exp(self.a) * hover_thrust**self.b)


def read_runs_csv(
    path: Path, prior: RobotParams, runs_map: RunsMap | None = None
) -> dict[str, float]:
    """Per-run masses (kg) from a facts table, read through ``runs_map`` (default: columns
    ``run_id`` and ``mass_kg`` or ``payload_kg``; a payload is added to the prior's mass). A run
    id may also be the log's file name. Bad rows, and a row with neither mass nor payload, are
    errors naming the line."""
    facts = read_run_facts(path, runs_map or RunsMap(), CalibrationError)
    out: dict[str, float] = {}
    for run_id, fact in facts.items():
        if fact.mass_kg is not None:
            out[run_id] = fact.mass_kg
        elif fact.payload_kg is not None:
            out[run_id] = prior.energy.mass_kg + fact.payload_kg
        else:
            raise CalibrationError(
                f"{path}: line {fact.line}: run {run_id!r} has neither a mass nor a payload"
            )
    return out


def _one_run_eta(
    obs: PowerObservations, energy: EnergyParams, options: CalibrationOptions, step: float | None
) -> tuple[float, float, float]:
    fixed = dict.fromkeys(
        ("drag_coefficient", "friction_coefficient", "standby_energy_j"), "fleet value"
    )
    fit = fit_energy([obs], [], energy, options, step, kind=RobotKind.MULTIROTOR, fixed=fixed)
    e = fit.estimate("motor_efficiency")
    return e.estimate, e.ci_low, e.ci_high


def run_hover(
    observations: Mapping[str, PowerObservations],
    energy: EnergyParams,
    options: CalibrationOptions,
    step: float | None,
) -> list[RunHover]:
    """Each run's own hover power, the other parameters at ``energy`` (the fleet fit)."""
    ideal = induced_power_w(energy)
    out = []
    for run_id, obs in observations.items():
        if not obs.used.any():
            continue
        eta, lo, hi = _one_run_eta(obs, energy, options, step)
        if not (math.isfinite(eta) and eta > 0):
            continue
        mass = obs.mass_kg[np.isfinite(obs.mass_kg)]
        scale = (float(mass[0]) / energy.mass_kg) ** 1.5 if mass.size else 1.0
        hover = ideal * scale / eta
        low = ideal * scale / hi if math.isfinite(hi) and hi > 0 else math.nan
        high = ideal * scale / lo if math.isfinite(lo) and lo > 0 else math.nan
        out.append(RunHover(run_id, hover, low, high))
    return out


def configurations(hovers: Sequence[RunHover]) -> list[Configuration]:
    """Runs grouped where their hover-power intervals overlap (see the module doc)."""
    ordered = sorted(hovers, key=lambda h: h.hover_power_w)
    groups: list[list[RunHover]] = []
    for h in ordered:
        if groups:
            last = groups[-1]
            top = max(g.ci_high if math.isfinite(g.ci_high) else g.hover_power_w for g in last)
            low = h.ci_low if math.isfinite(h.ci_low) else h.hover_power_w
            ref = float(np.median([g.hover_power_w for g in last]))
            if low <= top or h.hover_power_w <= ref * (1.0 + _MIN_GAP):
                last.append(h)
                continue
        groups.append([h])
    out = []
    for i, g in enumerate(groups, start=1):
        powers = [h.hover_power_w for h in g]
        out.append(
            Configuration(
                f"config{i}",
                tuple(h.run_id for h in g),
                float(np.median(powers)),
                min(powers),
                max(powers),
            )
        )
    return out


def hover_proxy(hovers: Sequence[RunHover], thrust: Mapping[str, float]) -> HoverProxy | None:
    """The log-log fit of hover power on PX4's hover thrust over the runs with both (>= 3)."""
    pairs = [(thrust[h.run_id], h.hover_power_w) for h in hovers if h.run_id in thrust]
    if len(pairs) < 3:
        return None
    x = np.log([p[0] for p in pairs])
    y = np.log([p[1] for p in pairs])
    if float(np.ptp(x)) <= 0:
        return None
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss if ss > 0 else math.nan
    errors = []
    for i in range(len(pairs)):
        keep = np.arange(len(pairs)) != i
        if float(np.ptp(x[keep])) <= 0:
            continue
        bi, ai = np.polyfit(x[keep], y[keep], 1)
        errors.append(abs(math.exp(ai + bi * x[i]) / math.exp(y[i]) - 1.0))
    loo = float(np.median(errors)) if errors else math.nan
    return HoverProxy(float(a), float(b), len(pairs), r2, loo)


def with_hover_power(energy: EnergyParams, hover_power_w: float) -> EnergyParams:
    """``energy`` with the motor efficiency that gives this hover power at its mass."""
    eta = induced_power_w(energy) / hover_power_w
    return dataclasses.replace(energy, motor_efficiency=float(eta))
