"""The spread of blind energy predictions, as an :class:`EnergyUncertainty` (pure).

Two estimates, for two uses:

- :func:`training_spread`: the interval of one held-out prediction comes from the fold's own
  training runs (so it is as blind as the prediction): the log errors
  ``log(measured / predicted)`` of each training run's energy per mode, predicted as a held-out
  run would be (its mass, else its hover thrust, else the fleet fit), with the parameters
  spent on that mode subtracted from the degrees of freedom, ``s^2 = sum(e^2) / (n - p)``, and
  the prediction's own parameter error added (``s * sqrt(1 + p / n)``), as a Student-t with
  ``n - p`` degrees of freedom.
- :func:`heldout_spread`: the robot file's ``[uncertainty]`` comes from the leave-one-run-out
  log errors themselves (each predicted by a fit without its run): both the parameters'
  uncertainty and the run-to-run spread, through
  :func:`agpipe.energy.uncertainty.predictive_from_log_errors`.

A mode no run has energy in has sigma 0 (nothing of it is predicted); a mode with too few runs
for a spread gives None: no interval is made up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agpipe.energy.uncertainty import EnergyUncertainty, predictive_from_log_errors

__all__ = ["MIN_SPREAD_DOF", "heldout_spread", "log_error", "training_spread"]

MIN_SPREAD_DOF = 3
"""Fewest degrees of freedom (runs minus parameters) a mode's spread is estimated from (a
Student-t's standard deviation needs more than 2)."""


def log_error(measured_j: float, predicted_j: float) -> float | None:
    """``log(measured / predicted)``, or None when either is not a positive energy."""
    if not (math.isfinite(measured_j) and math.isfinite(predicted_j)):
        return None
    if measured_j <= 0.0 or predicted_j <= 0.0:
        return None
    return math.log(measured_j / predicted_j)


def _mode_spread(errors: Sequence[float], params: int) -> tuple[float, float] | None:
    """(standard deviation, dof) of one mode's next log error, from in-sample errors."""
    n = len(errors)
    dof = n - params
    if n == 0:
        return 0.0, math.inf
    if dof < MIN_SPREAD_DOF:
        return None
    e = np.asarray(errors, dtype=np.float64)
    scale = math.sqrt(float(np.sum(e**2)) / dof) * math.sqrt(1.0 + params / n)
    return scale * math.sqrt(dof / (dof - 2.0)), float(dof)


def training_spread(
    fly_errors: Sequence[float],
    drive_errors: Sequence[float],
    fly_params: int,
    drive_params: int,
    source: str,
) -> EnergyUncertainty | None:
    """The predictive distribution of a run held out from a fold, from the in-sample log
    errors of the fold's training runs per mode and the parameters each mode spent."""
    fly = _mode_spread(fly_errors, fly_params)
    drive = _mode_spread(drive_errors, drive_params)
    if fly is None or drive is None:
        return None
    runs = max(len(fly_errors), len(drive_errors))
    return EnergyUncertainty(fly[0], drive[0], dof=min(fly[1], drive[1]), source=source, runs=runs)


def heldout_spread(
    fly_errors: Sequence[float], drive_errors: Sequence[float], source: str
) -> EnergyUncertainty | None:
    """The predictive distribution of a new run's energy from held-out log errors per mode
    (None when a mode that has energy has fewer than 3)."""
    sigmas: list[float] = []
    dofs: list[float] = []
    for errors in (fly_errors, drive_errors):
        if not errors:
            sigmas.append(0.0)
            continue
        if len(errors) < MIN_SPREAD_DOF:
            return None
        sigma, dof = predictive_from_log_errors(errors)
        sigmas.append(sigma)
        dofs.append(dof)
    if not dofs:
        return None
    runs = max(len(fly_errors), len(drive_errors))
    return EnergyUncertainty(sigmas[0], sigmas[1], dof=min(dofs), source=source, runs=runs)
