"""The spread of blind energy predictions, as an :class:`EnergyUncertainty` (pure).

Two estimates, for two uses:

- :func:`training_spread`: the interval of one held-out prediction comes from the fold's own
  training runs (so it is as blind as the prediction): the log errors
  ``e = log(measured / model)`` of each training run's energy per mode, predicted as a held-out
  run would be (its mass, else its hover thrust, else the fleet fit). Their mean is the bias
  (what the power fit, made on observations clear of changes, misses over a whole run:
  transitions of regime, gusts); around it ``s^2 = sum((e - mean)^2) / (n - p - 1)`` with ``p``
  the parameters that mode fitted, widened by the prediction's own parameter error
  (``s * sqrt(1 + (p + 1) / n)``), a Student-t with ``n - p - 1`` degrees of freedom.
- :func:`heldout_spread`: the robot file's ``[uncertainty]`` comes from the leave-one-run-out
  log errors of the model itself (each predicted by a fit without its run): both the
  parameters' uncertainty and the run-to-run spread; the bias is their mean, the spread the
  predictive one of the next run (``std * sqrt(1 + 1 / n)``, Student-t with ``n - 1``
  degrees of freedom).

A mode no run has energy in has sigma 0 (nothing of it is predicted); a mode with too few runs
for a spread gives None: no interval is made up.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agpipe.energy.uncertainty import EnergyUncertainty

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


def _mode_spread(errors: Sequence[float], params: int) -> tuple[float, float, float] | None:
    """(bias, standard deviation, dof) of one mode's next log error, from ``errors`` whose
    fit spent ``params`` parameters (the bias is one more)."""
    n = len(errors)
    spent = params + 1
    dof = n - spent
    if n == 0:
        return 0.0, 0.0, math.inf
    if dof < MIN_SPREAD_DOF:
        return None
    e = np.asarray(errors, dtype=np.float64)
    bias = float(np.mean(e))
    scale = math.sqrt(float(np.sum((e - bias) ** 2)) / dof) * math.sqrt(1.0 + spent / n)
    return bias, scale * math.sqrt(dof / (dof - 2.0)), float(dof)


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
    return _uncertainty(fly, drive, source, max(len(fly_errors), len(drive_errors)))


def _uncertainty(
    fly: tuple[float, float, float], drive: tuple[float, float, float], source: str, runs: int
) -> EnergyUncertainty:
    return EnergyUncertainty(
        fly[1],
        drive[1],
        fly_log_bias=fly[0],
        drive_log_bias=drive[0],
        dof=min(fly[2], drive[2]),
        source=source,
        runs=runs,
    )


def heldout_spread(
    fly_errors: Sequence[float], drive_errors: Sequence[float], source: str
) -> EnergyUncertainty | None:
    """The predictive distribution of a new run's energy from held-out log errors per mode
    (None when a mode that has energy has too few for a spread, or no mode has any)."""
    if not fly_errors and not drive_errors:
        return None
    # Held-out errors spent no parameter of their own: only the bias.
    fly = _mode_spread(fly_errors, 0)
    drive = _mode_spread(drive_errors, 0)
    if fly is None or drive is None:
        return None
    return _uncertainty(fly, drive, source, max(len(fly_errors), len(drive_errors)))
