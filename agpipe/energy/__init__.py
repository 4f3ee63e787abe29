"""Energy model and SOC traces (pure functions)."""

from agpipe.energy.model import (
    EdgeCoefficients,
    drive_coefficients,
    drive_edge_energy,
    edge_energy,
    fly_coefficients,
    fly_edge_energy,
    hover_power_w,
    induced_power_w,
    joules_per_soc,
)

__all__ = [
    "EdgeCoefficients",
    "drive_coefficients",
    "drive_edge_energy",
    "edge_energy",
    "fly_coefficients",
    "fly_edge_energy",
    "hover_power_w",
    "induced_power_w",
    "joules_per_soc",
]
