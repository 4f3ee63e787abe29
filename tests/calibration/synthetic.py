"""Runs built directly as arrays (no bag): piecewise-constant velocity legs with the power a
robot with known parameters draws, written out here independently of agpipe's power model."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agpipe.calibration import BatterySeries, ImuSeries, ModeSeries, PoseSeries, RunStreams
from agpipe.config import EnergyParams

CODES = {"drive": 0, "fly": 1, "transition": 2}


@dataclass(frozen=True)
class Seg:
    """``duration_s`` in ``mode`` at velocity (vx, vy, vz) m/s; ``power_w`` overrides the
    physics (transitions)."""

    mode: str
    duration_s: float
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    power_w: float | None = None


def physical_power_w(p: EnergyParams, mode: str, v: tuple[float, float, float]) -> float:
    """Power of the paper's model written out: momentum-theory hover power over eta plus drag
    and climb in flight; standby (W) plus rolling friction, drag and climb on the ground."""
    speed = math.sqrt(sum(c * c for c in v))
    mg = p.mass_kg * p.gravity_mps2
    if mode == "fly":
        hover = math.sqrt(1 / (2 * math.pi * p.air_density_kgpm3)) * (mg / p.n_props) ** 1.5
        hover *= p.n_props / p.prop_radius_m
        drag = 0.5 * p.air_density_kgpm3 * p.area_fly_m2 * p.drag_coefficient * speed**3
        return float(hover / p.motor_efficiency + drag + mg * max(v[2], 0.0))
    assert p.standby_mode == "per_second"
    drag = 0.5 * p.air_density_kgpm3 * p.area_drive_m2 * p.drag_coefficient * speed**3
    return float(
        p.standby_energy_j + p.friction_coefficient * mg * speed + drag + mg * max(v[2], 0.0)
    )


def synthetic_run(
    segs: Sequence[Seg],
    truth: EnergyParams,
    *,
    run_id: str = "synthetic",
    seed: int = 0,
    power_noise_w: float = 2.0,
    battery_hz: float = 10.0,
    pose_hz: float = 20.0,
    pitch_rad: float = 0.0,
) -> RunStreams:
    """The run as :class:`RunStreams` (no mode smoothing: velocities step at segment ends)."""
    rng = np.random.default_rng(seed)
    ends = np.cumsum([s.duration_s for s in segs])
    starts = ends - np.array([s.duration_s for s in segs])
    total = float(ends[-1])

    def seg_at(t: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(ends, t, side="right"), 0, len(segs) - 1)

    tp = np.arange(0.0, total, 1.0 / pose_hz)
    vel = np.array([segs[i].velocity for i in seg_at(tp)])
    pos = np.cumsum(vel, axis=0) / pose_hz
    tb = np.arange(0.0, total, 1.0 / battery_hz)
    power = np.array(
        [
            s.power_w if s.power_w is not None else physical_power_w(truth, s.mode, s.velocity)
            for s in (segs[i] for i in seg_at(tb))
        ]
    ) + rng.normal(0.0, power_noise_w, tb.size)
    volts = np.full(tb.size, 48.0)
    soc = 1.0 - np.cumsum(power) / battery_hz / (truth.battery_capacity_wh * 3600.0)
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    nan = np.full(tp.size, np.nan)
    pose = PoseSeries(
        tp,
        pos[:, 0],
        pos[:, 1],
        pos[:, 2],
        vel[:, 0],
        vel[:, 1],
        vel[:, 2],
        np.zeros(tp.size),
        np.full(tp.size, pitch_rad),
        heading,
        "map",
    )
    imu = ImuSeries(
        tp, np.zeros(tp.size), np.full(tp.size, pitch_rad), heading, nan, nan, nan, nan, "base_link"
    )
    modes = ModeSeries(starts, np.array([CODES[s.mode] for s in segs], np.int64))
    battery = BatterySeries(tb, volts, power / volts, soc)
    return RunStreams(
        run_id, f"/synthetic/{run_id}", "0" * 64, "ros1", True, 0, battery, pose, imu, None, modes
    )
