"""The outcomes of the energy calibration: each parameter's estimate, the fit quality per
regime, and the calibrated parameters (frozen records; pure).

:mod:`agpipe.calibration.fit.energy` (the least-squares fit of the power model) and
:mod:`agpipe.calibration.fit.switches` (the fold/unfold transitions) both produce
:class:`ParamEstimate` rows in the units of :data:`UNITS`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agpipe.config import EnergyParams
from agpipe.types import FloatArray

__all__ = [
    "FIT_PARAMETERS",
    "UNITS",
    "EnergyFit",
    "ParamEstimate",
    "RegimeStats",
    "regime_stats",
]

FIT_PARAMETERS = (
    "motor_efficiency",
    "drag_coefficient",
    "friction_coefficient",
    "standby_energy_j",
)
UNITS = {
    "motor_efficiency": "1",
    "drag_coefficient": "1",
    "friction_coefficient": "1",
    "standby_energy_j": "J per step or W",
    "transform_energy_j": "J",
    "transform_time_s": "s",
    "hover_power_w": "W",
}


@dataclass(frozen=True)
class ParamEstimate:
    """One parameter's outcome: ``value`` is what the robot file gets (the estimate when
    ``status == "fitted"``, else the prior); ``estimate``/``ci_low``/``ci_high``/``std_error``
    are the last fit attempted (NaN when none was possible); ``n_samples`` the observations
    that inform it."""

    name: str
    unit: str
    prior: float
    value: float
    estimate: float
    ci_low: float
    ci_high: float
    std_error: float
    n_samples: int
    status: str  # "fitted" | "prior"
    reason: str

    @classmethod
    def kept_prior(
        cls, name: str, prior: float, reason: str, *, estimate: float = math.nan, n_samples: int = 0
    ) -> ParamEstimate:
        """The outcome of a parameter that keeps its ``prior`` for ``reason`` (``estimate``:
        a value measured but not trusted; no interval)."""
        nan = math.nan
        return cls(
            name, UNITS[name], prior, prior, estimate, nan, nan, nan, n_samples, "prior", reason
        )


@dataclass(frozen=True)
class RegimeStats:
    """Fit quality over one regime: sample count, R^2, residual RMSE and mean residual (W)."""

    regime: str
    n: int
    r2: float
    rmse_w: float
    bias_w: float
    mean_power_w: float


@dataclass(frozen=True, eq=False)
class EnergyFit:
    """The calibrated energy parameters, every parameter's outcome, and the fit quality."""

    energy: EnergyParams
    estimates: tuple[ParamEstimate, ...]
    regimes: tuple[RegimeStats, ...]
    overall: RegimeStats
    notes: tuple[str, ...]

    def estimate(self, name: str) -> ParamEstimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)


def regime_stats(
    measured: FloatArray, predicted: FloatArray, regime: FloatArray | np.ndarray, name: str
) -> RegimeStats:
    """Fit quality of ``predicted`` against ``measured`` (W) for one regime or a group."""
    ok = np.isfinite(measured) & np.isfinite(predicted)
    m, p = measured[ok], predicted[ok]
    del regime
    if m.size == 0:
        nan = float("nan")
        return RegimeStats(name, 0, nan, nan, nan, nan)
    resid = m - p
    ss_tot = float(np.sum((m - m.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0.0 else float("nan")
    return RegimeStats(
        name,
        int(m.size),
        r2,
        float(np.sqrt(np.mean(resid**2))),
        float(np.mean(-resid)),
        float(m.mean()),
    )
