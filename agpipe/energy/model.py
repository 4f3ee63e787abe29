"""The paper's energy model ("Energy Consumption Model"), as pure functions of the parameters.

E = E_hover(mode) + E_move(mode) + E_transform.

* Flying an edge of 3D length L (m) rising dh (m):
  E = P_hover / (eta * v_fly) * L + rho*A_fly*Cd*v_fly^2/2 * L + m*g*max(dh, 0),
  with P_hover = sqrt(1/(2*pi*rho)) * (m*g/x)^(3/2) * x / r the ideal induced power of x rotors.
* Driving an edge: E = standby + mu*m*g*L + rho*A_drive*Cd*v_drive^2/2 * L (+ m*g*dh uphill when
  ``drive_slope_term``; minus ``drive_regen_fraction``*m*g*|dh| downhill; never below zero).
* Each take-off and each landing costs ``transform_energy_j`` (E_expand/fold + ground effect).
* ``fly_energy_scale`` / ``drive_energy_scale`` multiply every flight / drive edge energy (1 in
  the paper's model; ``--risk`` plans with each mode's energy quantile factor there).

Every edge energy is the affine form ``step + per_m*L + up_per_m*max(dh,0) + down_per_m*max(-dh,0)``
(clamped at zero), so one tuple of four coefficients per mode describes the whole model to the
search kernels; :class:`EdgeCoefficients` is that tuple.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from agpipe.config import EnergyParams
from agpipe.types import FloatArray

__all__ = [
    "EdgeCoefficients",
    "affine_edge_energy",
    "drive_coefficients",
    "drive_edge_energy",
    "edge_energy",
    "fly_coefficients",
    "fly_edge_energy",
    "hover_power_w",
    "induced_power_w",
    "joules_per_soc",
]


class EdgeCoefficients(NamedTuple):
    """Energy of an edge = step_j + per_m_j*L + up_per_m_j*max(dh,0) + down_per_m_j*max(-dh,0)."""

    step_j: float
    per_m_j: float
    up_per_m_j: float
    down_per_m_j: float

    def as_array(self) -> FloatArray:
        return np.array(self, dtype=np.float64)


def induced_power_w(p: EnergyParams) -> float:
    """Ideal (momentum theory) hover power of all rotors, watts, before motor losses."""
    thrust_per_rotor_n = p.mass_kg * p.gravity_mps2 / p.n_props
    return float(
        math.sqrt(1.0 / (2.0 * math.pi * p.air_density_kgpm3))
        * thrust_per_rotor_n**1.5
        * p.n_props
        / p.prop_radius_m
    )


def hover_power_w(p: EnergyParams) -> float:
    """Electrical hover power, watts: induced power divided by motor efficiency (about 4.6 kW
    for the paper's robot)."""
    return induced_power_w(p) / p.motor_efficiency


def _drag_per_m(area_m2: float, v_mps: float, p: EnergyParams) -> float:
    return 0.5 * p.air_density_kgpm3 * area_m2 * p.drag_coefficient * v_mps**2


def fly_coefficients(p: EnergyParams) -> EdgeCoefficients:
    drag = _drag_per_m(p.area_fly_m2, p.v_fly_mps, p)
    if p.drag_through_motor_efficiency:
        drag /= p.motor_efficiency
    climb = p.mass_kg * p.gravity_mps2 if p.fly_climb_term else 0.0
    if p.climb_through_motor_efficiency:
        climb /= p.motor_efficiency
    k = p.fly_energy_scale
    return EdgeCoefficients(0.0, k * (hover_power_w(p) / p.v_fly_mps + drag), k * climb, 0.0)


def drive_coefficients(p: EnergyParams) -> EdgeCoefficients:
    per_m = p.friction_coefficient * p.mass_kg * p.gravity_mps2 + _drag_per_m(
        p.area_drive_m2, p.v_drive_mps, p
    )
    step = p.standby_energy_j
    if p.standby_mode == "per_second":
        per_m += p.standby_energy_j / p.v_drive_mps
        step = 0.0
    mg = p.mass_kg * p.gravity_mps2
    up = mg if p.drive_slope_term else 0.0
    k = p.drive_energy_scale
    return EdgeCoefficients(k * step, k * per_m, k * up, -k * p.drive_regen_fraction * mg)


def affine_edge_energy(
    step_j: float,
    per_m_j: float,
    up_per_m_j: float,
    down_per_m_j: float,
    length_m: FloatArray | float,
    dh_m: FloatArray | float,
    steps: FloatArray | float,
) -> FloatArray | float:
    """The edge energy formula itself, in joules, on arrays or scalars: plain arithmetic that
    numba compiles too (the drive-edge table kernel calls it per edge), so the formula is
    written once for numpy and the kernels."""
    e = (
        step_j * steps
        + per_m_j * length_m
        + up_per_m_j * np.maximum(dh_m, 0.0)
        + down_per_m_j * np.maximum(-dh_m, 0.0)
    )
    return np.maximum(e, 0.0)  # type: ignore[no-any-return]


def edge_energy(
    coeffs: EdgeCoefficients,
    length_m: FloatArray | float,
    dh_m: FloatArray | float,
    steps: FloatArray | float = 1.0,
) -> FloatArray:
    """Energy in joules of edges of 3D length ``length_m`` rising ``dh_m``; vectorised. The one
    home of the edge energy formula (:func:`affine_edge_energy`). ``steps``: how many ``step_j``
    each edge pays (1 per grid move; a smoothed curve spreads a run's moves over its pieces)."""
    e = affine_edge_energy(
        coeffs.step_j,
        coeffs.per_m_j,
        coeffs.up_per_m_j,
        coeffs.down_per_m_j,
        np.asarray(length_m, dtype=np.float64),
        np.asarray(dh_m, dtype=np.float64),
        np.asarray(steps, dtype=np.float64),
    )
    return np.asarray(e, dtype=np.float64)


def fly_edge_energy(
    p: EnergyParams, length_m: FloatArray | float, dh_m: FloatArray | float
) -> FloatArray:
    return edge_energy(fly_coefficients(p), length_m, dh_m)


def drive_edge_energy(
    p: EnergyParams, length_m: FloatArray | float, dh_m: FloatArray | float
) -> FloatArray:
    return edge_energy(drive_coefficients(p), length_m, dh_m)


def joules_per_soc(p: EnergyParams) -> float:
    """Battery energy Q in joules (SOC 1.0 = Q)."""
    return p.battery_capacity_wh * 3600.0
