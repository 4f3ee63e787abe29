"""A simple battery for the run simulator: an OCV(SOC) curve and a series resistance.

The pack is ``n_cells_series`` Li-ion cells in series (12S by default: 50.4 V full, 36 V empty).
Its open-circuit voltage is a piecewise-linear curve of the state of charge; the terminal voltage
sags by ``I * r_internal_ohm`` under load. Given the electrical power ``P`` the robot draws at the
terminals, the current solves ``P = (OCV - I*R) * I``:

    I = (OCV - sqrt(OCV**2 - 4*R*P)) / (2*R)

(the smaller root, the physical one). SOC is charged with the terminal energy only (the same
definition as the planner's SOC trace, ``SOC = SOC0 - E/Q``); the ``I**2 R`` heat in the pack is
not counted against it. Pure functions of arrays and a frozen parameter record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agpipe.errors import ConfigError
from agpipe.types import FloatArray

__all__ = ["BatteryModel", "open_circuit_voltage_v", "terminal_current_a"]

# A generic Li-ion (NMC) cell curve, volts per cell at SOC 0, 0.05, 0.1, ..., 1.0.
_DEFAULT_SOC = (0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
_DEFAULT_CELL_V = (3.0, 3.3, 3.45, 3.55, 3.62, 3.68, 3.74, 3.82, 3.9, 3.98, 4.08, 4.2)


@dataclass(frozen=True)
class BatteryModel:
    """Electrical model of the pack.

    ``ocv_soc`` (fractions, increasing from 0 to 1) and ``ocv_cell_v`` (volts per cell) define the
    open-circuit curve; ``r_internal_ohm`` is the whole pack's series resistance in ohms;
    ``nominal_cell_v`` converts the pack energy (Wh) into a charge (Ah) for BatteryState's
    ``charge``/``capacity`` fields; ``temperature_c`` is reported as is.
    """

    n_cells_series: int = 12
    r_internal_ohm: float = 0.04
    nominal_cell_v: float = 3.7
    temperature_c: float = 25.0
    ocv_soc: tuple[float, ...] = _DEFAULT_SOC
    ocv_cell_v: tuple[float, ...] = _DEFAULT_CELL_V

    def __post_init__(self) -> None:
        if self.n_cells_series < 1:
            raise ConfigError(f"battery n_cells_series = {self.n_cells_series}: expected >= 1")
        if not (self.r_internal_ohm > 0.0 and np.isfinite(self.r_internal_ohm)):
            raise ConfigError(f"battery r_internal_ohm = {self.r_internal_ohm}: expected > 0")
        if not self.nominal_cell_v > 0.0:
            raise ConfigError(f"battery nominal_cell_v = {self.nominal_cell_v}: expected > 0")
        soc = np.asarray(self.ocv_soc, dtype=np.float64)
        volts = np.asarray(self.ocv_cell_v, dtype=np.float64)
        if soc.shape != volts.shape or soc.size < 2:
            raise ConfigError("battery ocv_soc and ocv_cell_v must have the same length (>= 2)")
        if soc[0] != 0.0 or soc[-1] != 1.0 or np.any(np.diff(soc) <= 0.0):
            raise ConfigError("battery ocv_soc must increase strictly from 0.0 to 1.0")
        if np.any(np.diff(volts) < 0.0) or volts[0] <= 0.0:
            raise ConfigError("battery ocv_cell_v must be positive and non-decreasing")

    @property
    def full_voltage_v(self) -> float:
        """Open-circuit voltage of the full pack, volts (50.4 V for 12S)."""
        return float(self.ocv_cell_v[-1] * self.n_cells_series)

    def capacity_ah(self, capacity_wh: float) -> float:
        """Charge capacity in ampere-hours of a pack holding ``capacity_wh`` watt-hours."""
        return capacity_wh / (self.nominal_cell_v * self.n_cells_series)


def open_circuit_voltage_v(model: BatteryModel, soc: FloatArray | float) -> FloatArray:
    """Open-circuit pack voltage in volts at state of charge ``soc`` (clipped to [0, 1])."""
    s = np.clip(np.asarray(soc, dtype=np.float64), 0.0, 1.0)
    cell = np.interp(s, model.ocv_soc, model.ocv_cell_v)
    return np.asarray(cell * model.n_cells_series, dtype=np.float64)


def terminal_current_a(model: BatteryModel, ocv_v: FloatArray, power_w: FloatArray) -> FloatArray:
    """Discharge current in amperes (positive) that delivers ``power_w`` watts at the terminals.

    Raises :class:`~agpipe.errors.ConfigError` when a power exceeds what the pack can deliver
    (``OCV**2 / (4*R)``), which means the battery model does not fit the robot.
    """
    ocv, power = np.broadcast_arrays(
        np.asarray(ocv_v, dtype=np.float64),
        np.maximum(np.asarray(power_w, dtype=np.float64), 0.0),
    )
    r = model.r_internal_ohm
    disc = ocv * ocv - 4.0 * r * power
    if np.any(disc < 0.0):
        worst = int(np.argmin(disc))
        limit = float(np.ravel(ocv)[worst] ** 2 / (4.0 * r))
        raise ConfigError(
            f"battery cannot deliver {float(np.ravel(power)[worst]):.0f} W "
            f"(limit {limit:.0f} W at r_internal_ohm = {r}); use a lower resistance"
        )
    # Written as 2P / (OCV + sqrt(disc)) to avoid cancellation at small power.
    return np.asarray(2.0 * power / (ocv + np.sqrt(disc)), dtype=np.float64)
