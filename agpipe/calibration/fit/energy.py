"""Fit the energy-model parameters to measured power by robust bounded least squares (pure).

The residual of an observation is ``(model power - measured power) / s_mode``, with ``s_mode``
the robust (MAD) scale of the residuals in its mode, so a 5 kW flight and a 40 W drive weigh
alike. :func:`scipy.optimize.least_squares` minimises it with a robust loss inside the bounds
of :class:`CalibrationOptions`; the covariance is ``s^2 (J^T J)^-1`` from the loss-weighted
Jacobian at the solution, and the interval is the Student-t interval of that standard error.

Identifiability: a parameter is fitted only with at least ``min_samples`` observations that
depend on it; after each fit, a parameter whose estimate sits on a bound, or whose interval is
wider than ``max_relative_ci`` of its value, goes back to its prior (the worst first) and the
rest are fitted again. Every parameter ends as ``fitted`` or ``prior`` with the reason.

Transitions: ``transform_energy_j`` and ``transform_time_s`` come from the fold/unfold segments
(:mod:`agpipe.calibration.fit.switches`); the outcome records are in
:mod:`agpipe.calibration.fit.estimates`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize, stats

from agpipe.calibration.features.observations import PowerObservations, SwitchObservation
from agpipe.calibration.fit.estimates import (
    FIT_PARAMETERS,
    UNITS,
    EnergyFit,
    ParamEstimate,
    regime_stats,
)
from agpipe.calibration.fit.power_model import predicted_power_w
from agpipe.calibration.fit.switches import switch_estimates
from agpipe.calibration.records import (
    REGIMES,
    CalibrationOptions,
)
from agpipe.config import EnergyParams, RobotKind
from agpipe.energy.model import induced_power_w
from agpipe.types import FloatArray, Mode

__all__ = ["concat_observations", "fit_energy"]


@dataclass(frozen=True)
class _Solution:
    names: tuple[str, ...]
    x: FloatArray
    se: FloatArray
    ci: FloatArray  # (k, 2)
    corr: FloatArray
    n_samples: tuple[int, ...]
    at_bound: tuple[bool, ...]
    null_loading: FloatArray  # loading on directions the data do not determine (0: none)
    t_quantile: float


def concat_observations(observations: Sequence[PowerObservations]) -> PowerObservations:
    """All observations of several runs as one record (``run_id`` lists the runs)."""
    if not observations:
        empty = np.zeros(0)
        ints = np.zeros(0, np.int64)
        return PowerObservations(
            "",
            "",
            empty,
            empty,
            empty,
            empty,
            empty,
            empty,
            empty,
            empty,
            ints,
            ints,
            np.zeros(0, bool),
            empty,
        )
    cat = {
        f.name: np.concatenate([getattr(o, f.name) for o in observations])
        for f in dataclasses.fields(PowerObservations)
        if f.name not in ("run_id", "source")
    }
    return PowerObservations(
        run_id=",".join(o.run_id for o in observations),
        source=",".join(sorted({o.source for o in observations})),
        **cat,
    )


def _select(obs: PowerObservations, mask: np.ndarray) -> PowerObservations:
    values = {
        f.name: getattr(obs, f.name)[mask]
        for f in dataclasses.fields(PowerObservations)
        if f.name not in ("run_id", "source")
    }
    return PowerObservations(run_id=obs.run_id, source=obs.source, **values)


def _mad_scale(residual: FloatArray, floor: float) -> float:
    if residual.size == 0:
        return floor
    med = float(np.median(residual))
    return max(1.4826 * float(np.median(np.abs(residual - med))), floor)


def _mode_scales(obs: PowerObservations, p: EnergyParams, step_m: float | None) -> FloatArray:
    """Robust residual scale (W) of each observation's mode; floored at 1 W and 0.1 % of the
    mode's mean power so a noise-free run does not divide by zero."""
    residual = predicted_power_w(p, obs, step_m) - obs.power_w
    scale = np.ones(obs.t_s.shape)
    for mode in (Mode.DRIVE.code, Mode.FLY.code):
        sel = obs.mode == mode
        if sel.any():
            floor = max(1.0, 1e-3 * float(np.mean(np.abs(obs.power_w[sel]))))
            scale[sel] = _mad_scale(residual[sel], floor)
    return scale


def _solve(
    obs: PowerObservations,
    base: EnergyParams,
    names: Sequence[str],
    options: CalibrationOptions,
    step_m: float | None,
    start: Mapping[str, float] | None = None,
) -> _Solution:
    lb = np.array([options.bounds[n][0] for n in names])
    ub = np.array([options.bounds[n][1] for n in names])
    begin = {n: float(getattr(base, n)) for n in names} | dict(start or {})
    x0 = np.clip([begin[n] for n in names], lb, ub)
    x0 = np.where(x0 <= lb, lb + 1e-3 * (ub - lb), np.where(x0 >= ub, ub - 1e-3 * (ub - lb), x0))

    def params(x: FloatArray) -> EnergyParams:
        values: dict[str, Any] = {n: float(v) for n, v in zip(names, x, strict=True)}
        return dataclasses.replace(base, **values)

    scale = _mode_scales(obs, base, step_m)
    x = x0
    res = None
    for _ in range(2):  # fit, re-estimate the residual scales at the fit, fit again

        def fun(x: FloatArray, scale: FloatArray = scale) -> FloatArray:
            return np.asarray((predicted_power_w(params(x), obs, step_m) - obs.power_w) / scale)

        res = optimize.least_squares(
            fun, x, bounds=(lb, ub), loss=options.loss, f_scale=options.f_scale, x_scale="jac"
        )
        x = np.asarray(res.x, np.float64)
        scale = _mode_scales(obs, params(x), step_m)
    assert res is not None
    jac = np.asarray(res.jac, np.float64)
    n, k = jac.shape
    dof = max(n - k, 1)
    s2 = 2.0 * float(res.cost) / dof * _autocorrelation_factor(np.asarray(res.fun))
    cov, null_loading = _covariance(jac, s2)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    informed = tuple(int(np.count_nonzero(np.abs(jac[:, j]) > 1e-12)) for j in range(k))
    se = np.where((np.array(informed) > 0) & (null_loading <= 1e-6), se, np.inf)
    tq = float(stats.t.ppf(0.5 + options.confidence / 2.0, dof))
    ci = np.column_stack([np.maximum(x - tq * se, lb), np.minimum(x + tq * se, ub)])
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    tol = 1e-6 * np.maximum(1.0, np.abs(ub - lb))
    at_bound = tuple(bool(v) for v in (np.abs(x - lb) <= tol) | (np.abs(x - ub) <= tol))
    return _Solution(tuple(names), x, se, ci, corr, informed, at_bound, null_loading, tq)


def _autocorrelation_factor(residual: FloatArray) -> float:
    """Variance inflation ``(1 + r) / (1 - r)`` for residuals with lag-1 autocorrelation ``r``
    (clipped to [0, 0.95]): consecutive samples of a real log are not independent, and treating
    them so would make the intervals far too narrow. 1 for independent (simulated) noise."""
    if residual.size < 3 or not np.any(residual):
        return 1.0
    r = residual - residual.mean()
    denom = float(np.dot(r, r))
    rho = float(np.dot(r[1:], r[:-1])) / denom if denom > 0 else 0.0
    rho = min(max(rho, 0.0), 0.95)
    return (1.0 + rho) / (1.0 - rho)


def _covariance(jac: FloatArray, s2: float) -> tuple[FloatArray, FloatArray]:
    """``s2 (J^T J)^-1`` by the SVD of the column-scaled Jacobian, and each parameter's loading
    on the directions the data do not determine at all (rank deficiency: the covariance is
    infinite there, which a pseudo-inverse would hide)."""
    k = jac.shape[1]
    norms = np.linalg.norm(jac, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    _, sv, vt = np.linalg.svd(jac / norms, full_matrices=False)
    tol = 1e-10 * (sv[0] if sv.size else 1.0)
    keep = sv > tol
    inv = (vt[keep].T / sv[keep] ** 2) @ vt[keep]
    cov = s2 * inv / np.outer(norms, norms)
    null = vt[~keep]
    loading = np.max(np.abs(null), axis=0) if null.size else np.zeros(k)
    return cov, loading


def _problem(
    sol: _Solution, j: int, prior: float, options: CalibrationOptions
) -> tuple[float, str] | None:
    """(badness, reason) when parameter ``j`` of the solution is not identified, else None.

    Not identified: too few observations depend on it; its interval is wider than
    ``max_relative_ci`` of its value; or it sits on a bound. Confounding is judged only once
    every free parameter passes these (:func:`_confounded`).
    """
    name, x = sol.names[j], float(sol.x[j])
    if sol.n_samples[j] < options.min_samples:
        return math.inf, f"only {sol.n_samples[j]} observations depend on it"
    if name == "motor_efficiency" and x > 1.0:
        return math.inf, (
            f"the flights imply an efficiency of {x:.3g} > 1 with the prior's mass: their hover "
            "power is below the ideal induced power (see the prior contradiction)"
        )
    if sol.null_loading[j] > 1e-6:
        # Drop the parameter most tied to the undetermined direction first.
        return 1e12 * (1.0 + float(sol.null_loading[j])), (
            "not identifiable from these runs: the data do not separate it from "
            + ", ".join(n for i, n in enumerate(sol.names) if i != j and sol.null_loading[i] > 1e-6)
        )
    rel = _relative_half_width(sol, j, prior)
    low, high = options.bounds[name]
    bound = low if abs(x - low) <= abs(x - high) else high
    at_bound = f"the estimate ran to its bound {bound:g}" if sol.at_bound[j] else ""
    if rel > options.max_relative_ci:
        return rel, (
            f"not identifiable from these runs: its {options.confidence:.0%} interval is "
            f"+-{rel:.0%} of the value (at most {options.max_relative_ci:.0%} is accepted)"
            + (f"; {at_bound}" if at_bound else "")
            + _confounding(sol, j)
        )
    if at_bound:
        return math.inf, f"{at_bound}: the logs do not support a value inside the bounds"
    return None


def _confounded(
    sol: _Solution, j: int, prior: float, options: CalibrationOptions
) -> tuple[float, str] | None:
    """(badness, reason) when parameter ``j``, itself known only to worse than
    ``confounded_relative_ci``, is confounded with a better determined one."""
    rel = _relative_half_width(sol, j, prior)
    if rel <= options.confounded_relative_ci:
        return None
    for i, other in enumerate(sol.names):
        corr = float(sol.corr[j, i])
        if i == j or not math.isfinite(corr) or abs(corr) <= options.max_correlation:
            continue
        rel_other = _relative_half_width(sol, i, float("nan"))
        if rel > rel_other:
            return rel, (
                f"confounded with {other} (correlation {corr:+.2f}) in these runs, which "
                f"determine {other} better (interval +-{rel_other:.0%} against +-{rel:.0%})"
            )
    return None


def _relative_half_width(sol: _Solution, j: int, prior: float) -> float:
    """Half-width of the interval (before clipping to the bounds) over the value's size."""
    x = float(sol.x[j])
    ref = max(abs(x), abs(prior) if math.isfinite(prior) else 0.0, 1e-12)
    if not math.isfinite(float(sol.se[j])):
        return math.inf
    return sol.t_quantile * float(sol.se[j]) / ref


def _confounding(sol: _Solution, j: int) -> str:
    others = [i for i in range(len(sol.names)) if i != j and np.isfinite(sol.corr[j, i])]
    if not others:
        return ""
    i = max(others, key=lambda i: abs(float(sol.corr[j, i])))
    corr = float(sol.corr[j, i])
    return f"; confounded with {sol.names[i]} (correlation {corr:+.2f})" if abs(corr) > 0.9 else ""


def _candidates(
    obs: PowerObservations,
    prior: EnergyParams,
    options: CalibrationOptions,
    step_m: float | None,
    empty_reason: str,
    kind: RobotKind = RobotKind.HYBRID,
    fixed: Mapping[str, str] | None = None,
) -> tuple[list[str], dict[str, str]]:
    if len(obs) == 0:
        return [], dict.fromkeys(FIT_PARAMETERS, empty_reason)
    reasons = dict(fixed or {})
    if not kind.drives:
        reasons["friction_coefficient"] = (
            f"a {kind.value} does not drive: rolling friction does not apply"
        )
    if not kind.flies:
        reasons["motor_efficiency"] = f"a {kind.value} does not fly"
        reasons.setdefault("drag_coefficient", reasons["motor_efficiency"])
    n_fly = int(np.count_nonzero(obs.mode == Mode.FLY.code))
    drive = obs.mode == Mode.DRIVE.code
    n_drive = int(np.count_nonzero(drive))
    n_moving = int(np.count_nonzero(drive & (obs.regime != REGIMES.index("idle"))))
    need = options.min_samples
    if n_fly < need:
        reasons.setdefault(
            "motor_efficiency", f"{n_fly} usable flight observations (at least {need})"
        )
        reasons.setdefault("drag_coefficient", reasons["motor_efficiency"])
    elif prior.area_fly_m2 <= 0.0:
        reasons.setdefault(
            "drag_coefficient", "area_fly_m2 is 0: the drag coefficient has no effect"
        )
    per_step = prior.standby_mode == "per_step"
    if per_step and step_m is None and n_drive:
        why = (
            "standby_mode is per_step (J per grid move): converting it to power needs the grid "
            "step (give --dem or --drive-step)"
        )
        reasons.setdefault("standby_energy_j", why)
        reasons.setdefault("friction_coefficient", f"{why}, which is part of every driving power")
    if per_step and not kind.drives:
        reasons.setdefault(
            "standby_energy_j",
            f"standby_mode is per_step (J per grid move) and a {kind.value} does not drive",
        )
    if n_moving < need:
        reasons.setdefault(
            "friction_coefficient", f"{n_moving} usable moving-drive observations (at least {need})"
        )
        if per_step:
            reasons.setdefault("standby_energy_j", reasons["friction_coefficient"])
    if n_drive < need:
        reasons.setdefault(
            "standby_energy_j", f"{n_drive} usable driving observations (at least {need})"
        )
    return [n for n in FIT_PARAMETERS if n not in reasons], reasons


def fit_energy(
    observations: Sequence[PowerObservations],
    switches: Sequence[SwitchObservation],
    prior: EnergyParams,
    options: CalibrationOptions,
    step_m: float | None = None,
    *,
    empty_reason: str = "no power observation",
    kind: RobotKind = RobotKind.HYBRID,
    fixed: Mapping[str, str] | None = None,
    start: Mapping[str, float] | None = None,
) -> EnergyFit:
    """Fit the energy parameters to the ``used`` observations of every run (see module doc).

    ``empty_reason`` is the reason every parameter keeps its prior when no run has an
    observation to fit; ``kind`` leaves out the parameters of modes the robot does not have;
    ``fixed`` maps parameters held at the prior's value (the model structure) to the reason;
    ``start`` gives starting values (default: the prior's) of parameters to fit."""
    everything = concat_observations(observations)
    base_pred = predicted_power_w(prior, everything, step_m)
    obs = _select(everything, everything.used & np.isfinite(base_pred))
    notes: list[str] = []
    free, reasons = _candidates(obs, prior, options, step_m, empty_reason, kind, fixed)
    attempts: dict[str, tuple[_Solution, int]] = {}
    sol: _Solution | None = None
    while free:
        sol = _solve(obs, prior, free, options, step_m, start)
        for j, name in enumerate(sol.names):
            attempts[name] = (sol, j)
        problems = [
            (p[0], name, p[1])
            for j, name in enumerate(sol.names)
            if (p := _problem(sol, j, float(getattr(prior, name)), options)) is not None
        ]
        if not problems:
            # Only parameters that are each identified can be judged confounded with another.
            problems = [
                (p[0], name, p[1])
                for j, name in enumerate(sol.names)
                if (p := _confounded(sol, j, float(getattr(prior, name)), options)) is not None
            ]
        if not problems:
            break
        _, worst, why = max(problems)
        reasons[worst] = why
        free = [n for n in free if n != worst]
        sol = None
    fitted: dict[str, Any] = (
        {n: float(sol.x[j]) for j, n in enumerate(sol.names)} if sol is not None else {}
    )
    energy = dataclasses.replace(prior, **fitted)
    estimates = []
    for name in FIT_PARAMETERS:
        prior_value = float(getattr(prior, name))
        nan = float("nan")
        if name in attempts:
            s, j = attempts[name]
            est, lo, hi, se, n = (
                float(s.x[j]),
                float(s.ci[j, 0]),
                float(s.ci[j, 1]),
                float(s.se[j]),
                s.n_samples[j],
            )
        else:
            est, lo, hi, se, n = nan, nan, nan, nan, 0
        status = "fitted" if name in fitted else "prior"
        reason = reasons.get(name, "")
        if status == "fitted":
            reason = f"robust least squares ({options.loss}) over {n} observations"
        estimates.append(
            ParamEstimate(
                name,
                UNITS[name],
                prior_value,
                fitted.get(name, prior_value),
                est,
                lo,
                hi,
                se,
                n,
                status,
                reason,
            )
        )
    no_switch = (
        "no transition (fold/unfold) segment with measured power in the mode streams"
        if len(everything)
        else empty_reason
    )
    transform, transform_time = switch_estimates(switches, prior, options, no_switch)
    estimates = [*_with_hover_power(estimates, prior), transform, transform_time]
    energy = dataclasses.replace(
        energy, transform_energy_j=transform.value, transform_time_s=transform_time.value
    )
    notes += _plausibility(obs, prior)
    pred = predicted_power_w(energy, obs, step_m)
    regimes = tuple(
        regime_stats(obs.power_w[obs.regime == r], pred[obs.regime == r], obs.regime, REGIMES[r])
        for r in range(len(REGIMES))
        if np.any(obs.regime == r)
    )
    overall = regime_stats(obs.power_w, pred, obs.regime, "all")
    return EnergyFit(energy, tuple(estimates), regimes, overall, tuple(notes))


def _with_hover_power(estimates: list[ParamEstimate], prior: EnergyParams) -> list[ParamEstimate]:
    """The hover power the flights identify, ``P_h = P_induced(m) / eta``, beside the motor
    efficiency, which only follows from it through the prior's (assumed) mass ``m``."""
    eta = next(e for e in estimates if e.name == "motor_efficiency")
    ideal = induced_power_w(prior)
    nan = float("nan")

    def inv(v: float) -> float:
        return ideal / v if math.isfinite(v) and v > 0 else nan

    hover = ParamEstimate(
        "hover_power_w",
        "W",
        inv(eta.prior),
        inv(eta.estimate) if math.isfinite(eta.estimate) else inv(eta.value),
        inv(eta.estimate),
        inv(eta.ci_high),
        inv(eta.ci_low),
        nan,
        eta.n_samples,
        "fitted" if math.isfinite(eta.estimate) and eta.n_samples else "prior",
        "identified by the flights: the power to hover at zero speed and climb"
        if math.isfinite(eta.estimate) and eta.n_samples
        else eta.reason,
    )
    out = []
    for e in estimates:
        if e.name == "motor_efficiency" and math.isfinite(e.estimate):
            e = dataclasses.replace(
                e,
                reason=f"{e.reason}; it follows from the hover power "
                f"{inv(e.estimate):.4g} W and the prior's assumed mass {prior.mass_kg:g} kg "
                f"(ideal induced power {ideal:.4g} W): another mass gives another efficiency",
            )
        out.append(e)
        if e.name == "motor_efficiency":
            out.append(hover)
    return out


def _plausibility(obs: PowerObservations, prior: EnergyParams) -> list[str]:
    """Physical sanity of the flight samples: a flying robot draws at least its ideal induced
    power (motor efficiency <= 1)."""
    fly = obs.mode == Mode.FLY.code
    if not fly.any():
        return []
    median = float(np.median(obs.power_w[fly]))
    ideal = induced_power_w(prior)
    if median >= ideal:
        return []
    return [
        f"the {int(fly.sum())} flight observations draw a median {median:.1f} W, less than the "
        f"{ideal:.1f} W ideal induced (hover) power of a {prior.mass_kg:g} kg robot with "
        f"{prior.n_props} rotors of {prior.prop_radius_m:g} m: the {Mode.FLY.value} "
        "segments cannot have been carrying the robot's weight (bench test, rotors idling, a "
        "mis-detected flight, or the prior's mass or rotor size is wrong)"
    ]
