"""Screening of runs and flight segments for the energy fit, and prior-versus-data checks (pure).

Every run, and every flight segment of it, is accepted or excluded for energy with a reason, by
rules that look at that run only, so a run is treated the same calibrated alone or in a folder:

- a PX4 SITL log (its battery is PX4's simulated one);
- no measured power (no battery stream, current not measured and no usable SOC);
- a clock jump (times going backwards in the battery or pose stream; a forward jump is a gap,
  reported and never bridged);
- a bench log: a robot that only flies, powered but never airborne per the mode source;
- per flight segment: zero power, constant power or a constant current (a stuck or simulated
  sensor) while flying.

One rule compares the runs with the prior, and it only reports: a flight whose median power is
below the ideal induced (hover) power of the prior's mass cannot have carried that mass. When
only a minority of the flying runs do so, each is noted; when most do, the prior is
contradicted (its mass or rotors are wrong) and :func:`prior_contradictions` says so. The
battery voltage is checked against the prior's cell count the same way. Only the runs fitted
on vote: a ``--holdout`` run's power never decides about another run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agpipe.calibration.features.observations import MeasuredPower
from agpipe.calibration.records import RunStreams
from agpipe.config import RobotKind, RobotParams
from agpipe.energy.model import induced_power_w
from agpipe.types import FloatArray, Mode

__all__ = [
    "CELL_VOLTAGE_RANGE_V",
    "RunScreen",
    "SegmentScreen",
    "fleet_screen",
    "prior_contradictions",
    "screen_run",
]

CELL_VOLTAGE_RANGE_V = (3.0, 4.35)
"""A loaded Li-ion/LiPo cell (LiHV full charge 4.35 V, cut-off about 3.0 V)."""

_GUARD_S = 1.0  # samples this close to a segment's ends may belong to the neighbour
_MIN_AIRBORNE_S = 3.0  # a flying robot airborne for less than this is a bench log
_ZERO_POWER_W = 1.0


@dataclass(frozen=True)
class SegmentScreen:
    """One flight segment: its span (s), median power (W) and whether it is used."""

    t0_s: float
    t1_s: float
    power_w_median: float
    used: bool
    reason: str = ""


@dataclass(frozen=True)
class RunScreen:
    """A run's screening: used for energy or not and why, its flight segments, its airborne
    time with power (s), the median flight power (W, NaN without one) and median voltage."""

    run_id: str
    used_for_energy: bool
    reason: str
    segments: tuple[SegmentScreen, ...]
    airborne_s: float
    flight_power_w_median: float
    voltage_v_median: float

    def segment_mask(self, t_s: FloatArray) -> np.ndarray:
        """False at times inside an excluded flight segment."""
        keep = np.ones(t_s.shape, bool)
        for s in self.segments:
            if not s.used:
                keep &= ~((t_s >= s.t0_s) & (t_s <= s.t1_s))
        return keep


def _fly_segments(run: RunStreams, end_s: float) -> list[tuple[float, float]]:
    modes = run.modes
    if modes is None or modes.t_s.size == 0:
        return []
    out = []
    ends = np.append(modes.t_s[1:], max(end_s, float(modes.t_s[-1])))
    for t0, t1, code in zip(modes.t_s, ends, modes.codes, strict=True):
        if code == Mode.FLY.code and t1 > t0:
            out.append((float(t0), float(t1)))
    return out


def _clock_jump(run: RunStreams) -> str:
    """A clock that went backwards (the stream had to be sorted). A forward jump of every
    stream is a gap: reported, and nothing is interpolated or integrated across it."""
    for stream in ("battery", "pose"):
        if any(n.startswith(f"{stream}: times were not strictly increasing") for n in run.notes):
            return f"clock jump: the {stream} times go backwards"
    return ""


def _stuck_current(run: RunStreams, t0: float, t1: float) -> float | None:
    """The current (A) when it never changes over ``[t0, t1]`` (a stuck sensor whose V*I
    still sags with the voltage), else None."""
    battery = run.battery
    if battery is None:
        return None
    inside = (battery.t_s >= t0) & (battery.t_s <= t1) & np.isfinite(battery.current_a)
    amps = battery.current_a[inside]
    if amps.size < 10:
        return None
    median = float(np.median(amps))
    if abs(median) < 1e-6 or float(np.ptp(amps)) > 1e-6 * max(1.0, abs(median)):
        return None
    return median


def screen_run(
    run: RunStreams,
    power: MeasuredPower | None,
    power_note: str,
    kind: RobotKind,
) -> RunScreen:
    """Screen one run (see the module doc); ``kind`` is the robot kind that flew it."""
    nan = float("nan")
    voltage = nan
    if run.battery is not None and np.isfinite(run.battery.voltage_v).any():
        voltage = float(np.nanmedian(run.battery.voltage_v))

    def out(reason: str, segments: Sequence[SegmentScreen] = (), air: float = 0.0) -> RunScreen:
        used = [s.power_w_median for s in segments if s.used]
        median = float(np.median(used)) if used else nan
        return RunScreen(run.run_id, not reason, reason, tuple(segments), air, median, voltage)

    if run.px4_sitl:
        return out("PX4 SITL log: simulated battery")
    if power is None:
        return out(f"no measured power ({power_note})")
    if jump := _clock_jump(run):
        return out(jump)
    end = float(power.t1_s[-1]) if power.t1_s.size else 0.0
    segments = []
    airborne = 0.0
    for t0, t1 in _fly_segments(run, end):
        inside = (power.t1_s >= t0 + _GUARD_S) & (power.t0_s <= t1 - _GUARD_S)
        p = power.power_w[inside & np.isfinite(power.power_w)]
        if p.size < 2:
            continue
        airborne += t1 - t0
        median = float(np.median(p))
        reason = ""
        if abs(median) < _ZERO_POWER_W:
            reason = f"zero power while flying (median {median:.2f} W)"
        elif float(np.ptp(p)) <= max(0.01, 1e-4 * abs(median)):
            reason = f"constant power while flying ({median:.1f} W throughout: a stuck sensor)"
        elif (amps := _stuck_current(run, t0 + _GUARD_S, t1 - _GUARD_S)) is not None:
            reason = f"constant current while flying ({amps:.2f} A throughout: a stuck sensor)"
        segments.append(SegmentScreen(t0, t1, median, not reason, reason))
    if kind is RobotKind.MULTIROTOR and airborne < _MIN_AIRBORNE_S:
        return out(
            f"bench log: powered but airborne with power for under {_MIN_AIRBORNE_S:g} s "
            "(per the mode source)",
            segments,
        )
    if segments and not any(s.used for s in segments):
        return out(segments[0].reason, segments, airborne)
    return out("", segments, airborne)


def _ideal_w(prior: RobotParams, mass_kg: float) -> float:
    ideal = induced_power_w(prior.energy)
    if math.isfinite(mass_kg):
        ideal *= (mass_kg / prior.energy.mass_kg) ** 1.5
    return ideal


def fleet_screen(
    screens: Sequence[RunScreen], runs: Sequence[RunStreams], prior: RobotParams
) -> tuple[bool, list[str]]:
    """The hover-power rule across runs, which only reports (a fleet-level rule never excludes
    a run: a run is screened the same alone or in a folder, and no run's power decides about
    another's): whether most flying runs draw less than the ideal hover power of the prior's
    mass (then the prior is contradicted), and one note per run below it when only a minority
    is (rotors idling under a mis-detected flight, or a lighter configuration)."""
    mass = {r.run_id: r.mass_kg for r in runs}
    flying = [s for s in screens if s.used_for_energy and math.isfinite(s.flight_power_w_median)]
    below = [
        s for s in flying if s.flight_power_w_median < _ideal_w(prior, mass.get(s.run_id, math.nan))
    ]
    if not below:
        return False, []
    if 2 * len(below) >= len(flying):
        return True, []
    return False, [
        f"{s.run_id}: flight power {s.flight_power_w_median:.1f} W is below the "
        f"{_ideal_w(prior, mass.get(s.run_id, math.nan)):.1f} W ideal hover power of the prior's "
        "mass (rotors idling?); reported, not excluded (a fleet-level rule)"
        for s in below
    ]


def prior_contradictions(
    screens: Sequence[RunScreen],
    runs: Sequence[RunStreams],
    prior: RobotParams,
    hover_contradicted: bool,
) -> list[str]:
    """One line per way the logs contradict the prior (hover power, battery voltage)."""
    lines = []
    flying = [s for s in screens if s.used_for_energy and math.isfinite(s.flight_power_w_median)]
    if hover_contradicted and flying:
        median = float(np.median([s.flight_power_w_median for s in flying]))
        ideal = induced_power_w(prior.energy)
        lines.append(
            f"hover power: {len(flying)} flying run(s) draw a median {median:.1f} W in flight, "
            f"below the {ideal:.1f} W ideal induced power of the prior's {prior.energy.mass_kg:g} "
            f"kg with {prior.energy.n_props} rotors of {prior.energy.prop_radius_m:g} m (motor "
            "efficiency would exceed 1): the prior's mass or rotors are not this robot's"
        )
    cells = prior.battery.n_cells
    low, high = CELL_VOLTAGE_RANGE_V
    if cells > 0:
        volts = [s.voltage_v_median for s in screens if math.isfinite(s.voltage_v_median)]
        odd = [v for v in volts if not low <= v / cells <= high]
        if odd:
            v = float(np.median(odd))
            guess = max(1, round(v / 3.8))
            lines.append(
                f"battery voltage: {len(odd)} run(s) have a median {v:.1f} V, {v / cells:.2f} V "
                f"per cell for the prior's {cells} cells (a cell is {low:g}-{high:g} V): the pack "
                f"has about {guess} cells"
            )
    logged = {int(r.vehicle["cells"]) for r in runs if "cells" in r.vehicle}
    if cells > 0 and logged and logged != {cells}:
        lines.append(
            f"battery cells: the logs say {', '.join(map(str, sorted(logged)))} cells "
            f"(BAT1_N_CELLS), the prior {cells}"
        )
    return lines
