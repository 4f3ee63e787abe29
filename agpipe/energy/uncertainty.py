"""Predictive uncertainty of a path's energy (SPEC section 12): the distribution behind every
band, interval and breach probability, as pure functions.

A path's energy is split by mode: ``e_fly_j`` (flight edges, take-offs and landings: the
transform energy counts as fly) and ``e_drive_j`` (drive edges). The predicted energy is

    E = exp(z_fly) * e_fly_j + exp(z_drive) * e_drive_j,   z_m = bias_m + sigma_m * T(dof),

with ``T(dof)`` a Student-t variable scaled to unit variance (``dof`` = inf: a standard
normal), so ``sigma_m`` is the standard deviation of the log energy ratio
``log(measured / model)`` of mode ``m`` and ``bias_m`` its mean. The two modes are independent;
a path draws one factor per mode (the same factor along the whole path: a heavier payload or a
headwind is not averaged out over a long route). ``z`` holds both the calibrated parameters'
uncertainty and the run-to-run spread the parameters do not explain.

Everything is deterministic: a single mode (or a mode with ``sigma`` 0) is analytic; two
uncertain modes are a one-dimensional integral over the drive factor, taken by the trapezoid
rule on a fixed grid of normal scores (:data:`QUADRATURE_NODES` nodes out to 8.5 standard
scores, so the neglected tails hold under 1e-16 of the probability), and a quantile is found by
bisection on that integral.

A robot file without an ``[uncertainty]`` table has no distribution: its plans carry no band
and cannot be planned with ``--risk`` (no number is made up for an uncalibrated robot).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from agpipe.errors import ConfigError
from agpipe.types import FloatArray

__all__ = [
    "QUADRATURE_NODES",
    "EnergyUncertainty",
    "check_uncertainty",
    "energy_exceedance_probability",
    "energy_interval",
    "energy_quantile",
    "energy_quantiles",
    "mode_energies",
    "mode_quantile_factors",
    "predictive_from_log_errors",
    "reserve_breach_probability",
    "soc_band",
]

QUADRATURE_NODES = 401
"""Nodes of the fixed trapezoid grid over the integrated mode's normal score, -8.5..8.5."""

_SCORE_LIMIT = 8.5
# Bisections of the log energy between bounds at most a factor ~2e^(2 sigma t) apart: 32 leave
# a relative error under 1e-9.
_BISECTIONS = 32
# Fly shares at which a per-sample quantile is solved, then interpolated (relative error about
# 1e-4 between them for sigmas up to 0.3; 129 shares: 6e-6 at four times the cost).
_W_GRID = 33


@dataclass(frozen=True)
class EnergyUncertainty:
    """The predictive distribution of a robot's energy (the robot file's ``[uncertainty]``).

    ``fly_log_sigma``/``drive_log_sigma``: standard deviation of ``log(measured / model)`` of
    each mode's energy (0: that mode is taken as exact). ``fly_log_bias``/``drive_log_bias``:
    its mean (0: the model is the median). ``dof``: Student-t degrees of freedom of the
    standardised log error (> 2 so that ``sigma`` is a standard deviation; ``inf``: normal).
    ``source``: where it comes from (calibration writes what it measured on; ``"stated"``, the
    default, for numbers written by hand). ``runs``: how many runs it was estimated from (0 when
    stated).
    """

    fly_log_sigma: float
    drive_log_sigma: float
    fly_log_bias: float = 0.0
    drive_log_bias: float = 0.0
    dof: float = math.inf
    source: str = "stated"
    runs: int = 0

    def __post_init__(self) -> None:
        check_uncertainty(self)

    def as_dict(self) -> dict[str, Any]:
        """The ``[uncertainty]`` table's keys and values."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def check_uncertainty(unc: EnergyUncertainty, source: str = "<EnergyUncertainty>") -> None:
    """:class:`~agpipe.errors.ConfigError` naming ``source`` and the key of the first bad
    value: sigmas finite and >= 0, biases finite, ``dof`` > 2 or inf, ``runs`` >= 0, a
    non-empty ``source``."""
    where = f"{source}: [uncertainty]"
    for name in ("fly_log_sigma", "drive_log_sigma", "fly_log_bias", "drive_log_bias", "dof"):
        value = getattr(unc, name)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} {name} = {value!r}: expected a number")
        if name == "dof":
            if math.isnan(value) or value <= 2.0:
                raise ConfigError(
                    f"{where} dof = {value} is out of range (expected > 2, or inf for a normal)"
                )
            continue
        if not math.isfinite(value):
            raise ConfigError(f"{where} {name} = {value} is not finite")
        if name.endswith("sigma") and value < 0.0:
            raise ConfigError(f"{where} {name} = {value} is out of range (expected >= 0)")
    if isinstance(unc.runs, bool) or not isinstance(unc.runs, int) or unc.runs < 0:
        raise ConfigError(f"{where} runs = {unc.runs!r}: expected an integer >= 0")
    if not isinstance(unc.source, str) or not unc.source.strip():
        raise ConfigError(f"{where} source = {unc.source!r}: expected a non-empty string")


def predictive_from_log_errors(log_errors: Sequence[float]) -> tuple[float, float]:
    """``(sigma, dof)`` of the predictive distribution of the next log error, given ``n``
    observed log errors of a model taken as unbiased (mean 0 known, variance unknown, the
    Jeffreys prior): a Student-t with ``n`` degrees of freedom and scale
    ``s = sqrt(mean(e^2))``, whose standard deviation is ``s * sqrt(n / (n - 2))``. Needs
    ``n >= 3``."""
    e = np.asarray(log_errors, dtype=np.float64)
    n = int(e.size)
    if n < 3 or not np.all(np.isfinite(e)):
        raise ValueError(f"need at least 3 finite log errors, got {n}")
    scale = float(np.sqrt(np.mean(e**2)))
    return scale * math.sqrt(n / (n - 2.0)), float(n)


# --- the distribution of one mode's log factor -------------------------------------------


def _t_scale(dof: float) -> float:
    """Scale of a standard Student-t with ``dof`` degrees of freedom to unit variance."""
    return 1.0 if math.isinf(dof) else math.sqrt((dof - 2.0) / dof)


def _std_cdf(x: FloatArray, dof: float) -> FloatArray:
    from scipy import special

    if math.isinf(dof):
        return np.asarray(special.ndtr(x), dtype=np.float64)
    return np.asarray(special.stdtr(dof, x / _t_scale(dof)), dtype=np.float64)


def _std_ppf(p: FloatArray | float, dof: float) -> FloatArray:
    from scipy import special

    if math.isinf(dof):
        return np.asarray(special.ndtri(p), dtype=np.float64)
    return np.asarray(special.stdtrit(dof, p) * _t_scale(dof), dtype=np.float64)


def _log_sf(z: FloatArray, bias: float, sigma: float, dof: float) -> FloatArray:
    """P(Z > z) of one mode's log factor ``Z = bias + sigma * T(dof)``."""
    if sigma == 0.0:
        return (z < bias).astype(np.float64)
    return _std_cdf(-(z - bias) / sigma, dof)


def _log_ppf(p: float, bias: float, sigma: float, dof: float) -> float:
    return float(bias + sigma * _std_ppf(p, dof)) if sigma > 0.0 else bias


def _score_grid(bias: float, sigma: float, dof: float) -> tuple[FloatArray, FloatArray]:
    """Log factors of one mode at a fixed grid of normal scores and their trapezoid weights
    (summing to 1 over the grid): the quadrature of an expectation over that mode."""
    from scipy import special

    v = np.linspace(-_SCORE_LIMIT, _SCORE_LIMIT, QUADRATURE_NODES)
    lower = special.ndtr(-np.abs(v))  # the tail probability, accurate far out on both sides
    t = np.sign(v) * -_std_ppf(lower, dof)
    w = np.exp(-0.5 * v**2)
    w[[0, -1]] *= 0.5
    return bias + sigma * t, w / w.sum()


def mode_quantile_factors(unc: EnergyUncertainty, p: float) -> tuple[float, float]:
    """``(fly, drive)``: each mode's energy factor ``exp(z_m)`` at probability ``p`` (the
    factor a mode's energy stays under with probability ``p``): what a planner prices edges
    with to keep a path under a risk of ``1 - p``."""
    _check_p(p)
    return (
        math.exp(_log_ppf(p, unc.fly_log_bias, unc.fly_log_sigma, unc.dof)),
        math.exp(_log_ppf(p, unc.drive_log_bias, unc.drive_log_sigma, unc.dof)),
    )


def _check_p(p: float) -> None:
    if not 0.0 < p < 1.0:
        raise ValueError(f"probability {p} must be strictly between 0 and 1")


# --- the energy of a path ------------------------------------------------------------------


def _exceedance(a: FloatArray, b: FloatArray, s: FloatArray, unc: EnergyUncertainty) -> FloatArray:
    """P(a*exp(z_fly) + b*exp(z_drive) > s), elementwise over equal-shaped ``a, b, s``
    (energies >= 0, ``s`` > 0)."""
    fly = (unc.fly_log_bias, unc.fly_log_sigma, unc.dof)
    drive = (unc.drive_log_bias, unc.drive_log_sigma, unc.dof)
    # Integrate over the mode with the smaller spread: the wider mode's survival function is
    # then smooth on the grid of the narrower one's scores (a narrow inner mode would make it
    # a near-step the trapezoid rule cannot resolve).
    if unc.drive_log_sigma <= unc.fly_log_sigma:
        inner, outer, x, y = fly, drive, a, b
    else:
        inner, outer, x, y = drive, fly, b, a
    nodes, weights = _score_grid(*outer)
    # The outer mode's energy at each node; t's far tail may overflow to inf, which is simply
    # above every budget.
    with np.errstate(over="ignore"):
        yv = y[..., None] * np.exp(np.minimum(nodes, 700.0))
    rest = s[..., None] - yv
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.log(rest / x[..., None])
    sf = _log_sf(np.where(rest > 0.0, z, -np.inf), *inner)
    sf = np.where(rest > 0.0, sf, 1.0)
    sf = np.where(x[..., None] > 0.0, sf, (rest < 0.0).astype(np.float64))
    return np.asarray(sf @ weights, dtype=np.float64)


def _quantile_pairs(a: FloatArray, b: FloatArray, p: float, unc: EnergyUncertainty) -> FloatArray:
    """The ``p`` quantile of ``a*exp(z_fly) + b*exp(z_drive)`` for each pair (bisection in
    log energy between bounds that always hold: ``max(a*X_p, b*Y_p)`` below, and
    ``2*max(a*X_q, b*Y_q)`` with ``q = (1+p)/2`` above)."""
    kf, kd = mode_quantile_factors(unc, p)
    hf, hd = mode_quantile_factors(unc, 0.5 * (1.0 + p))
    lo = np.maximum(a * kf, b * kd)
    hi = 2.0 * np.maximum(a * hf, b * hd)
    out = np.zeros_like(a)
    live = (a > 0.0) | (b > 0.0)
    if not live.any():
        return out
    single = live & ((a == 0.0) | (b == 0.0))
    out[single] = lo[single]  # one mode only: its own quantile, exactly
    both = live & ~single
    if both.any():
        la, lb = np.log(lo[both]), np.log(hi[both])
        for _ in range(_BISECTIONS):
            mid = 0.5 * (la + lb)
            above = _exceedance(a[both], b[both], np.exp(mid), unc) > 1.0 - p
            la = np.where(above, mid, la)
            lb = np.where(above, lb, mid)
        out[both] = np.exp(0.5 * (la + lb))
    return out


def energy_quantile(e_fly_j: float, e_drive_j: float, unc: EnergyUncertainty, p: float) -> float:
    """The ``p`` quantile of a path's energy (J) whose model energy is ``e_fly_j`` flown
    (transforms included) and ``e_drive_j`` driven."""
    _check_p(p)
    a = np.array([max(float(e_fly_j), 0.0)])
    b = np.array([max(float(e_drive_j), 0.0)])
    return float(_quantile_pairs(a, b, p, unc)[0])


def energy_interval(
    e_fly_j: float, e_drive_j: float, unc: EnergyUncertainty, level: float = 0.9
) -> tuple[float, float, float]:
    """``(lo_j, median_j, hi_j)``: the central ``level`` interval of a path's energy and its
    median (0.9: the 5 %, 50 % and 95 % quantiles), from its model energy flown (``e_fly_j``,
    transforms included) and driven (``e_drive_j``). The interval plans and held-out
    predictions both use."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"interval level {level} must be strictly between 0 and 1")
    tail = 0.5 * (1.0 - level)
    return (
        energy_quantile(e_fly_j, e_drive_j, unc, tail),
        energy_quantile(e_fly_j, e_drive_j, unc, 0.5),
        energy_quantile(e_fly_j, e_drive_j, unc, 1.0 - tail),
    )


def energy_quantiles(
    e_fly_j: npt.ArrayLike, e_drive_j: npt.ArrayLike, unc: EnergyUncertainty, p: float
) -> FloatArray:
    """The ``p`` quantile of the energy at every sample of a path, from its cumulative model
    energies per mode (equal-shaped arrays, J). The quantile is the sample's total times a
    function of its fly share alone; that function is solved exactly at a fixed grid of shares
    (and at the last sample's share, so the path's final quantile is exact) and interpolated
    linearly between them."""
    _check_p(p)
    f = np.maximum(np.asarray(e_fly_j, dtype=np.float64), 0.0)
    d = np.maximum(np.asarray(e_drive_j, dtype=np.float64), 0.0)
    if f.shape != d.shape:
        raise ValueError(f"fly and drive energies differ in shape: {f.shape} vs {d.shape}")
    total = f + d
    if f.size == 0:
        return np.zeros(f.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(total > 0.0, f / np.where(total > 0.0, total, 1.0), 0.0)
    last = float(share.reshape(-1)[-1])
    grid = np.unique(np.concatenate([np.linspace(0.0, 1.0, _W_GRID), [last]]))
    factor = _quantile_pairs(grid, 1.0 - grid, p, unc)
    return np.asarray(total * np.interp(share, grid, factor), dtype=np.float64)


def energy_exceedance_probability(
    e_fly_j: float, e_drive_j: float, unc: EnergyUncertainty, budget_j: float
) -> float:
    """P(the path's energy > ``budget_j``)."""
    a = np.array([max(float(e_fly_j), 0.0)])
    b = np.array([max(float(e_drive_j), 0.0)])
    if budget_j <= 0.0:
        return 1.0 if (a[0] > 0.0 or b[0] > 0.0) else 0.0
    return float(np.clip(_exceedance(a, b, np.array([float(budget_j)]), unc)[0], 0.0, 1.0))


def reserve_breach_probability(
    e_fly_j: float,
    e_drive_j: float,
    unc: EnergyUncertainty,
    *,
    soc0: float,
    soc_reserve: float,
    battery_j: float,
) -> float:
    """P(the SOC falls below ``soc_reserve`` anywhere on the path): the path's edge energies are
    >= 0 and each mode's factor is one positive number for the whole path, so the SOC never
    rises and its lowest value is the last; the probability is that of the whole path's energy
    exceeding ``(soc0 - soc_reserve) * battery_j``."""
    return energy_exceedance_probability(e_fly_j, e_drive_j, unc, (soc0 - soc_reserve) * battery_j)


def mode_energies(
    energy_j: FloatArray, fly: npt.NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray]:
    """Cumulative model energy flown and driven at each waypoint (J), from the cumulative
    ``energy_j`` and the waypoints' ``fly`` flags (a waypoint's mode is that of the edge arriving
    at it; take-off and landing edges are flown, transform energy included)."""
    e = np.asarray(energy_j, dtype=np.float64)
    if e.size == 0:
        return np.zeros(0), np.zeros(0)
    step = np.diff(e, prepend=e[:1])
    flown = np.asarray(fly, dtype=bool)
    return np.cumsum(np.where(flown, step, 0.0)), np.cumsum(np.where(flown, 0.0, step))


def soc_band(
    energy_j: FloatArray,
    fly: npt.NDArray[np.bool_],
    unc: EnergyUncertainty,
    *,
    soc0: float,
    battery_j: float,
    level: float = 0.9,
) -> tuple[FloatArray, FloatArray]:
    """``(soc_lo, soc_hi)`` at every waypoint: the SOC's ``(1-level)/2`` and ``(1+level)/2``
    quantiles (0.9: ``soc_p05``, ``soc_p95``), in the units of ``soc``; ``soc_lo`` comes from
    the energy's upper quantile."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"band level {level} must be strictly between 0 and 1")
    f, d = mode_energies(energy_j, fly)
    tail = 0.5 * (1.0 - level)
    hi_j = energy_quantiles(f, d, unc, 1.0 - tail)
    lo_j = energy_quantiles(f, d, unc, tail)
    return soc0 - hi_j / battery_j, soc0 - lo_j / battery_j
