"""The fold/unfold transitions' energy and duration from their measured segments (pure).

``transform_energy_j`` is the robust mean of the measured energy of the transition segments,
``transform_time_s`` their mean duration: a location estimate per parameter, apart from the
least-squares fit of the power model (:mod:`agpipe.calibration.fit.energy`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy import optimize, stats

from agpipe.calibration.features.observations import SwitchObservation
from agpipe.calibration.fit.estimates import UNITS, ParamEstimate
from agpipe.calibration.records import CalibrationOptions
from agpipe.config import EnergyParams
from agpipe.types import FloatArray

__all__ = ["switch_estimates"]


def switch_estimates(
    switches: Sequence[SwitchObservation],
    prior: EnergyParams,
    options: CalibrationOptions,
    why: str,
) -> tuple[ParamEstimate, ParamEstimate]:
    """``transform_energy_j`` and ``transform_time_s``: the robust (Huber) mean of the
    transitions' measured energy (J) and duration (s), with its Student-t interval; the prior
    with ``why`` when there is no transition. The energy keeps its prior when the transitions
    differ by more than ``max_relative_ci``; the duration is taken as measured."""
    energy_prior, time_prior = prior.transform_energy_j, prior.transform_time_s
    if not switches:
        return (
            ParamEstimate.kept_prior("transform_energy_j", energy_prior, why),
            ParamEstimate.kept_prior("transform_time_s", time_prior, why),
        )
    energy = np.array([s.energy_j for s in switches])
    duration = np.array([s.t1_s - s.t0_s for s in switches])
    out = []
    for name, values, prior_value in (
        ("transform_energy_j", energy, energy_prior),
        ("transform_time_s", duration, time_prior),
    ):
        n = values.size
        if n == 1:
            value = float(values[0])
            est = ParamEstimate.kept_prior(
                name,
                prior_value,
                "a single transition: its value is shown but the spread "
                "between transitions is unknown",
                estimate=value,
                n_samples=1,
            )
            if name == "transform_time_s":
                est = dataclasses.replace(
                    est,
                    value=value,
                    status="fitted",
                    reason="measured duration of the one transition",
                )
            out.append(est)
            continue
        scale = max(
            1.4826 * float(np.median(np.abs(values - np.median(values)))),
            1e-6 * max(float(np.abs(values).max()), 1.0),
        )
        res = optimize.least_squares(
            _location_residual,
            [float(np.median(values))],
            args=(values, scale),
            loss="huber",
            f_scale=1.5,
        )
        x = float(res.x[0])
        se = float(np.std(values, ddof=1)) / math.sqrt(n)
        tq = float(stats.t.ppf(0.5 + options.confidence / 2.0, n - 1))
        low, high = options.bounds.get(name, (0.0, math.inf))
        x = min(max(x, low), high)
        ci = (max(x - tq * se, low), min(x + tq * se, high))
        rel = (ci[1] - ci[0]) / 2.0 / max(abs(x), 1e-12)
        ok = rel <= options.max_relative_ci or name == "transform_time_s"
        reason = (
            f"mean of {n} transitions"
            if ok
            else f"the {n} transitions differ too much: interval +-{rel:.0%} of the value"
        )
        out.append(
            ParamEstimate(
                name,
                UNITS[name],
                prior_value,
                x if ok else prior_value,
                x,
                ci[0],
                ci[1],
                se,
                n,
                "fitted" if ok else "prior",
                reason,
            )
        )
    return out[0], out[1]


def _location_residual(x: FloatArray, values: FloatArray, scale: float) -> FloatArray:
    return np.asarray((values - x[0]) / scale, np.float64)
