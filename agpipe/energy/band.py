"""A plan's predictive band and its risk (SPEC section 12), from the robot's
:class:`~agpipe.energy.uncertainty.EnergyUncertainty` (pure).

:func:`with_band` gives a plan its per-waypoint ``soc_p05``/``soc_p95``, ``energy_j_p95`` and
``reserve_breach_probability``; with a ``risk`` it also turns a plan whose breach probability
exceeds the risk into an ``infeasible`` one, with the reason. :func:`priced_robot` is the robot a
planner searches with under a risk: every edge energy scaled to its mode's ``1 - risk`` quantile
factor, so a path whose risky mode is short costs less to the search;
:func:`at_model_energy` takes the plan found back to the model's (median) energies.

A robot without ``[uncertainty]`` has no band: :func:`with_band` leaves its plans as they are,
:func:`priced_robot` refuses it, and :func:`band_note` says ``no uncertainty calibrated``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from agpipe.config import RobotParams
from agpipe.energy.model import joules_per_soc
from agpipe.energy.uncertainty import (
    EnergyUncertainty,
    energy_quantile,
    mode_energies,
    mode_quantile_factors,
    reserve_breach_probability,
    soc_band,
)
from agpipe.errors import ConfigError
from agpipe.types import Plan, PlanStatus

__all__ = [
    "BAND_LEVEL",
    "BREACH_REASON",
    "NO_BAND_NOTE",
    "at_model_energy",
    "band_note",
    "check_risk",
    "priced_robot",
    "required_uncertainty",
    "with_band",
]

BAND_LEVEL = 0.9
"""The central probability of a plan's SOC band: ``soc_p05`` and ``soc_p95``."""

BREACH_REASON = "reserve breach probability"
"""How the reason of a plan that only its breach probability made infeasible begins."""

NO_BAND_NOTE = "no uncertainty calibrated"
"""What the terminal line says for a robot without ``[uncertainty]``."""


def check_risk(risk: float | None, where: str = "--risk") -> float | None:
    """``risk`` if it is None or a probability in (0, 1), else ValueError naming ``where``."""
    if risk is None:
        return None
    if not (isinstance(risk, int | float) and math.isfinite(risk) and 0.0 < risk < 1.0):
        raise ValueError(f"{where} {risk!r}: expected a probability above 0 and below 1")
    return float(risk)


def required_uncertainty(robot: RobotParams, source: str = "the robot file") -> EnergyUncertainty:
    """The robot's ``[uncertainty]``; a ConfigError naming ``source`` when it has none (a risk
    cannot be judged without a distribution)."""
    if robot.uncertainty is None:
        raise ConfigError(
            f"{source} ({robot.name}) has no [uncertainty] table, so --risk cannot be judged: "
            "calibrate the robot with held-out runs or state the table (docs/robot.md)"
        )
    return robot.uncertainty


def priced_robot(robot: RobotParams, risk: float, source: str = "the robot file") -> RobotParams:
    """The robot a planner searches with under ``risk``: every flight edge and transform energy
    scaled by the fly mode's ``1 - risk`` quantile factor ``k_fly``, every drive edge energy by
    the drive mode's ``k_drive``, so the search prices edges at the energy quantile.

    The battery is scaled by ``K = max(k_fly, k_drive, 1)`` and the reserve set to 0, so the
    SOC the search sees is never below the model's (the search rejects a path only where the
    model's SOC itself falls below 0, and the SOC rule on one flight's share of the battery is
    no stricter than without a risk): :func:`at_model_energy` brings the plan back to the
    model's energies, where the caller checks the reserve, and :func:`with_band` judges its
    exact breach probability. ConfigError (naming ``source``) without ``[uncertainty]``."""
    unc = required_uncertainty(robot, source)
    k_fly, k_drive = mode_quantile_factors(unc, 1.0 - risk)
    e = robot.energy
    energy = dataclasses.replace(
        e,
        fly_energy_scale=e.fly_energy_scale * k_fly,
        drive_energy_scale=e.drive_energy_scale * k_drive,
        transform_energy_j=e.transform_energy_j * k_fly,
        battery_capacity_wh=e.battery_capacity_wh * max(k_fly, k_drive, 1.0),
    )
    battery = dataclasses.replace(robot.battery, soc_reserve=0.0)
    return dataclasses.replace(robot, energy=energy, battery=battery)


def at_model_energy(plan: Plan, robot: RobotParams, priced: RobotParams) -> Plan:
    """A plan found with :func:`priced_robot` ``priced`` with its energies and SOC those of
    ``robot`` (each waypoint's energy step divided by its mode's price factor: every edge
    energy is linear in the scales). The status and reason are left as they are: the caller
    checks the reserve on the model's SOC (``agpipe.planning.paths.reserve_status``)."""
    wp = plan.waypoints
    if wp is None or len(wp) == 0:
        return plan
    k_fly = priced.energy.fly_energy_scale / robot.energy.fly_energy_scale
    k_drive = priced.energy.drive_energy_scale / robot.energy.drive_energy_scale
    e = np.asarray(wp.energy_j, dtype=np.float64)
    step = np.diff(e, prepend=e[:1])
    energy = np.cumsum(step / np.where(np.asarray(wp.fly, dtype=bool), k_fly, k_drive))
    soc = robot.battery.soc0 - energy / joules_per_soc(robot.energy)
    soc_min = float(soc.min())
    return dataclasses.replace(
        plan,
        waypoints=dataclasses.replace(wp, energy_j=energy, soc=soc),
        energy_j=float(energy[-1]),
        soc_final=float(soc[-1]),
        soc_min=soc_min if math.isfinite(soc_min) else math.nan,
    )


def with_band(plan: Plan, robot: RobotParams, risk: float | None = None) -> Plan:
    """``plan`` with its band: per-waypoint ``soc_p05``/``soc_p95`` (the SOC's 5 % and 95 %
    quantiles), ``energy_j_p95``, ``reserve_breach_probability`` and ``metadata["uncertainty"]``
    the distribution's source. A plan without waypoints, or of a robot without
    ``[uncertainty]``, is returned as it is. With ``risk``, an ``ok`` plan whose breach
    probability exceeds it becomes ``infeasible`` with the reason."""
    wp = plan.waypoints
    unc = robot.uncertainty
    if unc is None or wp is None or len(wp) == 0:
        return plan
    q = joules_per_soc(robot.energy)
    soc0 = robot.battery.soc0
    reserve = robot.battery.soc_reserve
    lo, hi = soc_band(wp.energy_j, wp.fly, unc, soc0=soc0, battery_j=q, level=BAND_LEVEL)
    f, d = mode_energies(wp.energy_j, wp.fly)
    e_fly, e_drive = float(f[-1]), float(d[-1])
    breach = reserve_breach_probability(
        e_fly, e_drive, unc, soc0=soc0, soc_reserve=reserve, battery_j=q
    )
    banded = dataclasses.replace(
        plan,
        waypoints=dataclasses.replace(wp, soc_p05=lo, soc_p95=hi),
        energy_j_p95=energy_quantile(e_fly, e_drive, unc, 0.95),
        reserve_breach_probability=breach,
        metadata={**plan.metadata, "uncertainty": unc.source},
    )
    if risk is None or not plan.ok or breach <= risk:
        return banded
    e_risk = energy_quantile(e_fly, e_drive, unc, 1.0 - risk)
    reason = (
        f"{BREACH_REASON} {breach:.3f} exceeds --risk {risk:g}: its "
        f"{100.0 * (1.0 - risk):g} % energy {e_risk / 1000:.1f} kJ "
        f"(median {float(wp.energy_j[-1]) / 1000:.1f} kJ) takes the SOC to "
        f"{soc0 - e_risk / q:.3f}, below the reserve {reserve:.2f} (median SOC "
        f"{float(wp.soc[-1]):.3f}; uncertainty: {unc.source})"
    )
    return dataclasses.replace(banded, status=PlanStatus.INFEASIBLE, reason=reason)


def band_note(plan: Plan, robot: RobotParams | None) -> str:
    """The band's part of a plan's terminal line: ``SOC p05 0.212, E p95 41.2 kJ, breach
    0.3 %`` for a plan with a band, :data:`NO_BAND_NOTE` for a robot without ``[uncertainty]``,
    empty otherwise (a plan without waypoints)."""
    if robot is not None and robot.uncertainty is None:
        return NO_BAND_NOTE
    wp = plan.waypoints
    if wp is None or wp.soc_p05 is None or not math.isfinite(plan.reserve_breach_probability):
        return ""
    return (
        f"SOC p05 {float(wp.soc_p05[-1]):.3f}, E p95 {plan.energy_j_p95 / 1000:.1f} kJ, "
        f"breach {100.0 * plan.reserve_breach_probability:.1f} %"
    )
