"""The paper's energy model as an instantaneous electrical power, for fitting against logs (pure).

Flying: ``P = P_induced(m, r, x, rho, g) / eta + D_fly * |v|^3 + m*g*max(vz, 0)`` with
``D_fly = 0.5*rho*A_fly*Cd`` (the drag and climb terms divided by ``eta`` when the robot file says
``drag_through_motor_efficiency`` / ``climb_through_motor_efficiency``; no climb term without
``fly_climb_term``). This is the power form of :func:`agpipe.energy.model.fly_coefficients`:
at the nominal speed ``v_fly`` it is exactly the model's energy per metre times the speed.

Driving: ``P = standby + mu*m*g*|v| + D_drive*|v|^3 + m*g*max(vz, 0) - regen*m*g*max(-vz, 0)``,
clamped at zero, with ``standby`` the power ``standby_energy_j`` (``standby_mode =
"per_second"``) or, for ``"per_step"`` (J per grid move), ``standby_energy_j`` times the moves
per second ``v_horizontal * max(|cos c|, |sin c|) / step`` (a move along an axis is one ``step``
long, a diagonal one ``sqrt(2)*step``; ``c`` the course).

Transition: ``transform_energy_j / transform_time_s``.
"""

from __future__ import annotations

import numpy as np

from agpipe.calibration.features.observations import PowerObservations
from agpipe.config import EnergyParams
from agpipe.energy.model import induced_power_w
from agpipe.types import FloatArray, Mode

__all__ = ["fly_power_w", "predicted_power_w"]


def fly_power_w(
    p: EnergyParams, speed3: FloatArray, vz_mps: FloatArray, mass_kg: FloatArray | None = None
) -> FloatArray:
    """Electrical power in flight (W) at mean cubed speed ``speed3`` and vertical rate ``vz``;
    ``mass_kg`` per sample (NaN or ``None``: the robot's) scales the induced power as m^1.5
    and the climb term as m."""
    m = _mass(p, mass_kg, np.shape(vz_mps))
    drag = 0.5 * p.air_density_kgpm3 * p.area_fly_m2 * p.drag_coefficient * speed3
    if p.drag_through_motor_efficiency:
        drag = drag / p.motor_efficiency
    climb = np.zeros_like(vz_mps)
    if p.fly_climb_term:
        climb = m * p.gravity_mps2 * np.maximum(vz_mps, 0.0)
        if p.climb_through_motor_efficiency:
            climb = climb / p.motor_efficiency
    induced = induced_power_w(p) * (m / p.mass_kg) ** 1.5
    return np.asarray(induced / p.motor_efficiency + drag + climb, np.float64)


def _mass(p: EnergyParams, mass_kg: FloatArray | None, shape: tuple[int, ...]) -> FloatArray:
    if mass_kg is None:
        return np.full(shape, p.mass_kg)
    return np.asarray(np.where(np.isfinite(mass_kg), mass_kg, p.mass_kg), np.float64)


def _drive_power_w(p: EnergyParams, obs: PowerObservations, step_m: float | None) -> FloatArray:
    mg = _mass(p, obs.mass_kg, obs.t_s.shape) * p.gravity_mps2
    if p.standby_mode == "per_second":
        standby = np.full(obs.t_s.shape, p.standby_energy_j)
    elif step_m is None:
        standby = np.full(obs.t_s.shape, np.nan)
    else:
        standby = p.standby_energy_j * obs.hspeed_mps * obs.step_factor / step_m
    drag = 0.5 * p.air_density_kgpm3 * p.area_drive_m2 * p.drag_coefficient * obs.speed3
    power = standby + p.friction_coefficient * mg * obs.speed_mps + drag
    if p.drive_slope_term:
        power = power + mg * np.maximum(obs.vz_mps, 0.0)
    power = power - p.drive_regen_fraction * mg * np.maximum(-obs.vz_mps, 0.0)
    return np.asarray(np.maximum(power, 0.0), np.float64)


def predicted_power_w(
    p: EnergyParams, obs: PowerObservations, step_m: float | None = None
) -> FloatArray:
    """Model power (W) of every observation; NaN where the model cannot say (a per-step standby
    without the grid step, missing motion)."""
    out = np.full(obs.t_s.shape, np.nan)
    fly = obs.mode == Mode.FLY.code
    drive = obs.mode == Mode.DRIVE.code
    out[fly] = fly_power_w(p, obs.speed3[fly], obs.vz_mps[fly], obs.mass_kg[fly])
    out[drive] = _drive_power_w(p, obs, step_m)[drive]
    if p.transform_time_s > 0.0:
        out[obs.mode == Mode.TRANSITION.code] = p.transform_energy_j / p.transform_time_s
    return out
