"""Measured electrical power aligned with the motion: the observations the energy fit uses.

Power is ``P = V*I`` per battery sample from :func:`agpipe.energy.measured.battery_power_w`
(current positive while discharging, as ingest normalised it: the one sign policy). When
no current is logged, the power is the SOC slope times the battery capacity ``Q`` over windows of
``soc_window_s`` that each lie inside one regime. Each observation carries the mean motion
features of the time it covers and whether it is clear of mode and regime changes (``used``).
Transitions (mode ``transition``) become :class:`SwitchObservation` records of the energy of
each fold/unfold.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agpipe.calibration.features.motion import MotionFeatures, regime_code
from agpipe.calibration.features.timeseries import interp_in_pieces, piece_ids, sample_intervals
from agpipe.calibration.records import (
    BatterySeries,
    CalibrationOptions,
    IntArray,
    ModeSeries,
)
from agpipe.energy.measured import battery_power_w
from agpipe.types import FloatArray, Mode, SwitchKind

__all__ = [
    "MeasuredPower",
    "PowerObservations",
    "SwitchObservation",
    "measured_power",
    "power_observations",
    "switch_observations",
]


@dataclass(frozen=True, eq=False)
class MeasuredPower:
    """Measured power over intervals ``[t0_s, t1_s]`` (equal for instantaneous V*I samples),
    watts positive while discharging; ``duration_s`` is the time each value stands for.
    ``resolved`` (SOC slope) is False for a window whose SOC changed by too few quanta to
    resolve a power: kept for the run's energy (so which windows exist depends on the sample
    times alone), never fitted on."""

    t0_s: FloatArray
    t1_s: FloatArray
    power_w: FloatArray
    duration_s: FloatArray
    source: str  # "V*I" or "SOC slope"
    soc_t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    soc: FloatArray = field(default_factory=lambda: np.zeros(0))
    capacity_j: float = float("nan")
    resolved: np.ndarray | None = None  # None: every value resolves a power


@dataclass(frozen=True, eq=False)
class PowerObservations:
    """One run's power observations with the motion features the energy model needs.

    ``speed_mps`` 3D and ``hspeed_mps`` horizontal speed, ``vz_mps`` vertical rate, ``speed3``
    mean cube of the speed, ``step_factor`` = max(|cos|, |sin|) of the course (grid step length
    is cell / step_factor), ``mode`` and ``regime`` codes, ``used`` clear of every change (and
    not screened out), ``mass_kg`` the run's own mass when known (NaN: the prior's).
    """

    run_id: str
    source: str
    t_s: FloatArray
    duration_s: FloatArray
    power_w: FloatArray
    speed_mps: FloatArray
    hspeed_mps: FloatArray
    vz_mps: FloatArray
    speed3: FloatArray
    step_factor: FloatArray
    mode: IntArray
    regime: IntArray
    used: np.ndarray
    mass_kg: FloatArray  # the run's mass (a runs CSV or a proxy); NaN: the prior's

    def __len__(self) -> int:
        return int(self.t_s.size)


@dataclass(frozen=True)
class SwitchObservation:
    """Measured energy (J) of one transition of the run, from ``t0_s`` to ``t1_s``."""

    run_id: str
    kind: str  # a SwitchKind (takeoff before flying, landing after) or "switch" (other modes)
    t0_s: float
    t1_s: float
    energy_j: float


def measured_power(
    battery: BatterySeries | None,
    capacity_j: float,
    options: CalibrationOptions,
    breaks_s: FloatArray | None = None,
) -> tuple[MeasuredPower | None, list[str]]:
    """The measured power of a run and notes on how it was obtained (or why there is none).

    ``breaks_s`` are the times SOC-slope windows must not straddle (mode and regime changes);
    each window keeps ``regime_guard_s`` clear of them."""
    notes: list[str] = []
    if battery is None:
        return None, ["no battery stream: no measured power"]
    t = battery.t_s
    if t.size < 2:
        return None, [f"battery stream has {t.size} sample(s): at least 2 are needed"]
    power = battery_power_w(battery.voltage_v, battery.current_a)
    finite = np.isfinite(power)
    if finite.sum() >= 2:
        t_p, p = t[finite], power[finite]
        dur = sample_intervals(t_p, options.max_gap_s)
        return MeasuredPower(t_p, t_p, p, dur, "V*I"), notes
    if np.isfinite(battery.current_a).any() and not np.isfinite(battery.voltage_v).any():
        reason = "current is logged but voltage is not"
    else:
        reason = "current is NaN in every sample (not measured)"
    breaks = np.sort(breaks_s) if breaks_s is not None else np.zeros(0)
    soc_power = _soc_slope_power(t, battery.soc, capacity_j, options, breaks)
    if soc_power is None:
        return None, [f"{reason} and the SOC does not resolve a power: no measured power"]
    notes.append(
        f"{reason}: power from the SOC slope times the capacity "
        f"({capacity_j / 3600.0:g} Wh, from the prior) over {options.soc_window_s:g} s windows"
    )
    return soc_power, notes


def _soc_slope_power(
    t: FloatArray,
    soc: FloatArray,
    capacity_j: float,
    options: CalibrationOptions,
    breaks: FloatArray,
) -> MeasuredPower | None:
    finite = np.isfinite(soc)
    t, soc = t[finite], soc[finite]
    if t.size < 3 or float(np.ptp(soc)) <= 0.0:
        return None
    steps = np.abs(np.diff(soc))
    quantum = float(steps[steps > 0].min()) if np.any(steps > 0) else 0.0
    t0s: list[float] = []
    t1s: list[float] = []
    powers: list[float] = []
    resolved: list[bool] = []
    pieces = piece_ids(t, options.max_gap_s)
    w, guard = options.soc_window_s, options.regime_guard_s
    for piece in np.unique(pieces):
        idx = np.flatnonzero(pieces == piece)
        start, end = float(t[idx[0]]), float(t[idx[-1]])
        inner = breaks[(breaks > start) & (breaks < end)]
        edges = np.concatenate([[start - guard], inner, [end + guard]])
        for a, b in zip(edges[:-1] + guard, edges[1:] - guard, strict=True):
            length = b - a
            if length < 0.5 * w:
                continue
            n = max(1, int(length // w))
            for k in range(n):
                lo, hi = a + k * length / n, a + (k + 1) * length / n
                sel = idx[(t[idx] >= lo) & (t[idx] <= hi)]
                if sel.size < 3:
                    continue
                slope = float(np.polyfit(t[sel], soc[sel], 1)[0])
                span = float(t[sel[-1]] - t[sel[0]])
                # Too few quanta of SOC change resolve no power (the window is not fitted on).
                resolved.append(abs(slope) * span >= 3.0 * quantum)
                t0s.append(float(t[sel[0]]))
                t1s.append(float(t[sel[-1]]))
                powers.append(-slope * capacity_j)
    if not any(resolved):
        return None
    t0, t1 = np.array(t0s), np.array(t1s)
    return MeasuredPower(
        t0, t1, np.array(powers), t1 - t0, "SOC slope", t, soc, capacity_j, np.array(resolved)
    )


def power_observations(
    run_id: str, power: MeasuredPower, motion: MotionFeatures, options: CalibrationOptions
) -> PowerObservations:
    """Align the measured power with the motion features and mark the observations to fit."""
    t0, t1 = power.t0_s, power.t1_s
    mid = 0.5 * (t0 + t1)
    speed = motion.mean_over("speed_mps", t0, t1)
    hspeed = motion.mean_over("hspeed_mps", t0, t1)
    vz = motion.mean_over("vz_mps", t0, t1)
    speed3 = motion.mean_over("speed3", t0, t1)
    course = motion.at("course_rad", mid)
    step_factor = np.maximum(np.abs(np.cos(course)), np.abs(np.sin(course)))
    # Mode and regime at the middle; purity is checked against the change times below.
    mode = _nearest(motion.t_s, motion.mode, mid)
    regime = _nearest(motion.t_s, motion.regime, mid)
    covered = np.isfinite(speed) & np.isfinite(
        interp_in_pieces(motion.t_s, motion.speed_mps, mid, motion.max_gap_s)
    )
    clear = _clear_of(motion.regime_change_s, t0, t1, options.regime_guard_s)
    clear &= _clear_of(
        motion.mode_change_s, t0, t1, max(options.mode_guard_s, motion.mode_resolution_s)
    )
    # Driving round a corner, the smoothed pose cuts it (the speed dips) while the power of the
    # edges does not: keep clear of course changes as of regime changes.
    g = options.regime_guard_s
    turn = np.abs(motion.at("heading_rad", t1 + g) - motion.at("heading_rad", t0 - g))
    cornering = (mode == Mode.DRIVE.code) & ~(np.degrees(turn) <= options.turn_guard_deg)
    clear &= ~cornering
    used = covered & clear & np.isfinite(power.power_w)
    if power.resolved is not None:
        used &= power.resolved
    used &= mode != Mode.TRANSITION.code
    return PowerObservations(
        run_id=run_id,
        source=power.source,
        t_s=mid,
        duration_s=power.duration_s,
        power_w=power.power_w,
        speed_mps=speed,
        hspeed_mps=hspeed,
        vz_mps=vz,
        speed3=speed3,
        step_factor=step_factor,
        mode=mode,
        regime=np.where(covered, regime, regime_code("idle")),
        used=used,
        mass_kg=np.full(mid.shape, np.nan),
    )


def _nearest(t: FloatArray, values: IntArray, at: FloatArray) -> IntArray:
    if t.size == 0:
        return np.zeros(at.shape, np.int64)
    i = np.clip(np.searchsorted(t, at), 0, t.size - 1)
    j = np.clip(i - 1, 0, t.size - 1)
    pick = np.where(np.abs(t[j] - at) < np.abs(t[i] - at), j, i)
    return np.asarray(values[pick], np.int64)


def _clear_of(changes: FloatArray, t0: FloatArray, t1: FloatArray, guard: float) -> np.ndarray:
    """True where no change time lies in ``[t0 - guard, t1 + guard]``."""
    if changes.size == 0:
        return np.ones(t0.shape, bool)
    lo = np.searchsorted(changes, t0 - guard, side="left")
    hi = np.searchsorted(changes, t1 + guard, side="right")
    return np.asarray(hi == lo)


def switch_observations(
    run_id: str,
    modes: ModeSeries | None,
    power: MeasuredPower | None,
    options: CalibrationOptions,
) -> tuple[list[SwitchObservation], list[str]]:
    """The measured energy of every transition segment of the run, and notes."""
    if modes is None or modes.t_s.size == 0:
        return [], []
    notes: list[str] = []
    out: list[SwitchObservation] = []
    codes = modes.codes
    direct = int(
        np.count_nonzero(
            (codes[1:] != codes[:-1])
            & (codes[1:] != Mode.TRANSITION.code)
            & (codes[:-1] != Mode.TRANSITION.code)
        )
    )
    if direct:
        notes.append(
            f"{direct} mode switch(es) without a transition segment: their fold/unfold energy "
            "cannot be separated"
        )
    for i in np.flatnonzero(codes == Mode.TRANSITION.code):
        if i + 1 >= codes.size:
            notes.append("the run ends during a transition: that transition is not measured")
            continue
        t0, t1 = float(modes.t_s[i]), float(modes.t_s[i + 1])
        before = int(codes[i - 1]) if i > 0 else -1
        after = int(codes[i + 1])
        kind = (
            SwitchKind.TAKEOFF
            if after == Mode.FLY.code
            else SwitchKind.LANDING
            if before == Mode.FLY.code
            else "switch"
        )
        energy = (
            _interval_energy(power, t0, t1, options, modes.resolution_s)
            if power is not None
            else np.nan
        )
        if np.isfinite(energy):
            out.append(SwitchObservation(run_id, kind, t0, t1, energy))
        elif power is not None:
            notes.append(f"the {kind} transition at t = {t0:.1f} s is not covered by the power")
    return out, notes


def _interval_energy(
    power: MeasuredPower,
    t0: float,
    t1: float,
    options: CalibrationOptions,
    resolution_s: float = 0.0,
) -> float:
    """Energy in joules used over ``[t0, t1]``: the mean power of the samples inside, clear of
    the ends by a quarter of the interval (a change is known only to the mode topic's message
    interval: 1 s for a 1 Hz topic), times its length. A sample
    at an end may belong to the neighbouring segment (an instantaneous reading just after the
    switch, or a fuel gauge's mean since its previous sample); NaN when the power does not
    cover the interval."""
    # The middle half: a mode topic that repeats its mode at 1 Hz places a change up to a
    # message interval late, so the samples near the recorded ends may belong to a neighbour.
    length = t1 - t0
    guard = min(max(options.mode_guard_s, resolution_s, 0.25 * length), 0.4 * length)
    a, b = t0 + guard, t1 - guard
    if power.source == "V*I":
        t = power.t1_s
        sel = (t - power.duration_s >= a) & (t <= b)
        edges = np.concatenate([[a], t[sel], [b]])
        if np.count_nonzero(sel) < 2 or np.max(np.diff(edges)) > options.max_gap_s:
            return float("nan")
        return float(np.mean(power.power_w[sel]) * (t1 - t0))
    ts, soc = power.soc_t_s, power.soc
    sel = (ts >= a) & (ts <= b)
    inside = ts[sel]
    if inside.size < 2:
        return float("nan")
    edges = np.concatenate([[a], inside, [b]])
    if np.max(np.diff(edges)) > options.max_gap_s or inside[-1] - inside[0] < 0.5 * (b - a):
        return float("nan")
    slope = float(np.polyfit(inside, soc[sel], 1)[0])
    return float(-slope * power.capacity_j * (t1 - t0))
