"""Whether a run stayed inside its plan's predictive band (pure).

A plan with a band (``soc_p05``/``soc_p95`` per waypoint, ``agpipe.energy.band``) predicts a
90 % interval of the SOC at every plan time, and so of the energy used: with
``SOC = SOC0 - E / Q`` the SOC's 5 % quantile is the energy's 95 % quantile,
``E_p95 = E + (soc - soc_p05) * Q`` (and ``E_p05 = E - (soc_p95 - soc) * Q``), ``Q`` the battery
the plan implies (:attr:`~agpipe.compare.inputs.PlannedPath.battery_j`).

* ``energy_in_band``: the measured energy at the end of the compared part against the band at
  the same plan time: ``inside``, ``above`` or ``below`` (empty without a band or a battery
  stream).
* ``soc_in_band_fraction``: the share of the measured SOC samples inside the band at their plan
  time, and ``soc_final_in_band`` the last one's verdict, as for the energy. The band starts at
  zero width (nothing is spent at the start), so a logged SOC that does not start at the plan's
  SOC0 is outside there: the fraction says how much.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agpipe.compare.inputs import PlannedPath
from agpipe.types import FloatArray

__all__ = ["BandCheck", "band_check", "band_verdict"]

_SLACK = 1e-9  # SOC / relative energy rounding


@dataclass(frozen=True)
class BandCheck:
    """A run against its plan's band (see the module docstring); energies J, SOC in [0, 1],
    NaN / empty without a band."""

    energy_predicted_p05_j: float = math.nan
    energy_predicted_p95_j: float = math.nan
    energy_in_band: str = ""
    soc_in_band_fraction: float = math.nan
    soc_final_in_band: str = ""


def band_verdict(value: float, lo: float, hi: float) -> str:
    """``inside`` when ``lo <= value <= hi`` (up to rounding), else ``above`` or ``below``;
    empty when any is not finite."""
    if not (math.isfinite(value) and math.isfinite(lo) and math.isfinite(hi)):
        return ""
    slack = _SLACK * max(1.0, abs(lo), abs(hi))
    if value > hi + slack:
        return "above"
    if value < lo - slack:
        return "below"
    return "inside"


def band_check(
    plan: PlannedPath,
    end_plan_s: float,
    energy_measured_j: float,
    battery_t_s: FloatArray,
    soc_measured: FloatArray,
) -> BandCheck:
    """The run's measured energy at the end of the compared part (plan time ``end_plan_s``)
    and its SOC samples (at plan times ``battery_t_s``) against the plan's band."""
    if plan.soc_p05 is None or plan.soc_p95 is None or len(plan) == 0:
        return BandCheck()
    q = plan.battery_j
    t = plan.t_s
    soc_end = float(np.interp(end_plan_s, t, plan.soc))
    lo_end = float(np.interp(end_plan_s, t, plan.soc_p05))
    hi_end = float(np.interp(end_plan_s, t, plan.soc_p95))
    e_end = float(np.interp(end_plan_s, t, plan.energy_j))
    e_lo, e_hi = e_end - (hi_end - soc_end) * q, e_end + (soc_end - lo_end) * q
    fraction, final = math.nan, ""
    good = np.isfinite(soc_measured)
    if np.any(good):
        bt, soc = battery_t_s[good], soc_measured[good]
        lo = np.interp(bt, t, plan.soc_p05) - _SLACK
        hi = np.interp(bt, t, plan.soc_p95) + _SLACK
        fraction = float(np.mean((soc >= lo) & (soc <= hi)))
        final = band_verdict(float(soc[-1]), float(lo[-1]), float(hi[-1]))
    return BandCheck(
        energy_predicted_p05_j=e_lo,
        energy_predicted_p95_j=e_hi,
        energy_in_band=band_verdict(energy_measured_j, e_lo, e_hi),
        soc_in_band_fraction=fraction,
        soc_final_in_band=final,
    )
