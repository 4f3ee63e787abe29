"""Motion of a simulated run: re-time a planned path at the true robot's speeds and power, and
sample smooth kinematics from it (pure: arrays in, records out; no I/O).

:func:`build_timeline` turns waypoints into constant-power segments (drive, fly, transition) from
the true robot's energy model; :func:`sample_kinematics` samples position, velocity, attitude and
IMU quantities on a regular time grid. :mod:`agpipe.simulate.simulator` adds noise and writes bags.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from agpipe.config import EnergyParams
from agpipe.energy.model import drive_coefficients, edge_energy, fly_coefficients
from agpipe.errors import ConfigError
from agpipe.terrain.sampling import TerrainSampler
from agpipe.types import FloatArray, Mode, Waypoints

__all__ = [
    "Kinematics",
    "MotionParams",
    "TerrainSampler",
    "Timeline",
    "build_timeline",
    "check_nonneg",
    "path_arrays",
    "sample_kinematics",
]

IntArray = npt.NDArray[np.int64]
"""Ground elevation in metres at x, y (metres in the plan's CRS); NaN where unknown."""


def check_nonneg(obj: object, positive: Collection[str] = ()) -> None:
    """Every field of the dataclass ``obj`` a finite number >= 0, and those named in
    ``positive`` > 0; else a ConfigError naming the class and the field."""
    name = type(obj).__name__
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"{name}.{f.name} = {value!r}: expected >= 0")
    for field_name in positive:
        if getattr(obj, field_name) <= 0.0:
            raise ConfigError(f"{name}.{field_name} must be > 0")


@dataclass(frozen=True)
class MotionParams:
    """How the piecewise-linear plan becomes smooth motion.

    ``smoothing_s``: standard deviation in seconds of the Gaussian that rounds the corners of the
    position and of roll/pitch (bounded accelerations and rates); ``yaw_smoothing_s`` the same for
    the heading. ``min_transform_s``: duration used for a fold/unfold when the robot's
    ``transform_time_s`` is 0 but its energy is not. ``roll_baseline_m``: half-width over which
    the terrain cross slope is measured (only with a terrain sampler).
    """

    smoothing_s: float = 0.3
    yaw_smoothing_s: float = 0.5
    min_transform_s: float = 0.1
    roll_baseline_m: float = 1.0

    def __post_init__(self) -> None:
        check_nonneg(self, positive=[f.name for f in dataclasses.fields(self)])


@dataclass(frozen=True, eq=False)
class Timeline:
    """The executed path as segments of constant velocity and constant electrical power.

    Segment ``i`` runs from ``t0_s[i]`` to ``t1_s[i]`` (seconds from the start) and from
    ``start_xyz[i]`` to ``end_xyz[i]`` (metres, plan CRS), in ``mode[i]`` (0 drive, 1 fly,
    2 transition = fold/unfold on the spot), drawing ``power_w[i]`` watts; ``energy0_j[i]`` is
    the energy used before it.
    """

    t0_s: FloatArray
    t1_s: FloatArray
    start_xyz: FloatArray
    end_xyz: FloatArray
    mode: IntArray
    power_w: FloatArray
    energy0_j: FloatArray

    @property
    def duration_s(self) -> float:
        return float(self.t1_s[-1])

    @property
    def total_energy_j(self) -> float:
        return float(self.energy0_j[-1] + self.power_w[-1] * (self.t1_s[-1] - self.t0_s[-1]))

    @property
    def n_switches(self) -> int:
        return int(np.count_nonzero(self.mode == Mode.TRANSITION.code))

    def segment_at(self, t_s: FloatArray) -> IntArray:
        """Index of the segment running at each time (clamped to the first and last)."""
        idx = np.searchsorted(self.t0_s, t_s, side="right") - 1
        return np.clip(idx, 0, len(self.t0_s) - 1).astype(np.int64)

    def energy_at(self, t_s: FloatArray) -> FloatArray:
        """Cumulative electrical energy in joules at each time."""
        t = np.clip(t_s, 0.0, self.duration_s)
        i = self.segment_at(t)
        return np.asarray(self.energy0_j[i] + self.power_w[i] * (t - self.t0_s[i]), np.float64)

    def position_at(self, t_s: FloatArray) -> FloatArray:
        """Position (n, 3) in metres at each time, linear along each segment."""
        t = np.clip(t_s, 0.0, self.duration_s)
        i = self.segment_at(t)
        span = self.t1_s[i] - self.t0_s[i]
        frac = np.divide(t - self.t0_s[i], span, out=np.zeros_like(t), where=span > 0.0)
        return np.asarray(
            self.start_xyz[i] + frac[:, None] * (self.end_xyz[i] - self.start_xyz[i]), np.float64
        )


def path_arrays(
    waypoints: pd.DataFrame | Waypoints | Mapping[str, Any],
) -> tuple[FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_], float]:
    """x, y, z, fly and the planned final energy (NaN if absent) of a waypoint table."""
    if isinstance(waypoints, Waypoints):
        fly = np.asarray(waypoints.fly, dtype=bool)
        xyz = [np.asarray(a, dtype=np.float64) for a in (waypoints.x, waypoints.y, waypoints.z)]
        energy = np.asarray(waypoints.energy_j, dtype=np.float64)
    else:
        df = waypoints if isinstance(waypoints, pd.DataFrame) else pd.DataFrame(dict(waypoints))
        missing = [c for c in ("x", "y", "z") if c not in df.columns]
        if "mode" not in df.columns and "fly" not in df.columns:
            missing.append("mode")
        if missing:
            raise ConfigError(f"waypoints lack the column(s) {', '.join(missing)}")
        if "seq" in df.columns:
            df = df.sort_values("seq", kind="stable")
        xyz = [df[c].to_numpy(dtype=np.float64) for c in ("x", "y", "z")]
        if "mode" in df.columns:
            modes = df["mode"].astype(str).to_numpy()
            bad = [i for i, m in enumerate(modes) if m not in ("drive", "fly")]
            if bad:
                raise ConfigError(
                    f"waypoint {bad[0]} has mode {modes[bad[0]]!r}: expected drive or fly"
                )
            fly = modes == "fly"
        else:
            fly = df["fly"].to_numpy(dtype=bool)
        energy = df["energy_j"].to_numpy(np.float64) if "energy_j" in df else np.array([np.nan])
    if len(xyz[0]) < 2:
        raise ConfigError(f"a path needs at least 2 waypoints, got {len(xyz[0])}")
    for name, arr in zip("xyz", xyz, strict=True):
        if not np.all(np.isfinite(arr)):
            bad_i = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise ConfigError(f"waypoint {bad_i} has a non-finite {name}")
    planned = float(energy[-1]) if energy.size else math.nan
    return xyz[0], xyz[1], xyz[2], fly, planned


def build_timeline(
    x: FloatArray,
    y: FloatArray,
    z: FloatArray,
    fly: npt.NDArray[np.bool_],
    energy: EnergyParams,
    motion: MotionParams = MotionParams(),
) -> Timeline:
    """Re-time a path (waypoint ``i`` reached by an edge in mode ``fly[i]``) at the robot's speeds.

    Each edge of 3D length L rising dh takes T = L / v (``v_drive_mps`` or ``v_fly_mps``) and
    draws the constant power the energy model implies: step/T + per_m*v + up*max(dh,0)/T +
    down*max(-dh,0)/T from :func:`~agpipe.energy.model.drive_coefficients` /
    :func:`~agpipe.energy.model.fly_coefficients`, clamped at zero like the model (so flying is
    hover power + drag*v + m*g*climb rate; driving friction and drag times v, m*g*climb rate and
    the standby energy spread over the edge). Zero-length edges are dropped. Between edges of
    different modes, a transition of ``transform_time_s`` draws ``transform_energy_j`` spread
    evenly; the robot starts and ends folded on the ground, so a first flown edge is preceded
    and a last flown edge followed by a transition too.
    """
    pts = np.column_stack([x, y, z]).astype(np.float64)
    d = np.diff(pts, axis=0)
    length = np.linalg.norm(d, axis=1)
    keep = length > 1e-9
    if not np.any(keep):
        raise ConfigError("the path has no edge of non-zero length")
    edge_fly = np.asarray(fly[1:], dtype=bool)[keep]
    starts, ends, length, dh = pts[:-1][keep], pts[1:][keep], length[keep], d[keep, 2]
    coeffs = (drive_coefficients(energy), fly_coefficients(energy))
    speed = np.where(edge_fly, energy.v_fly_mps, energy.v_drive_mps)
    duration = length / speed
    edge_e = np.where(
        edge_fly,
        edge_energy(coeffs[1], length, dh),
        edge_energy(coeffs[0], length, dh),
    )
    tr_time = energy.transform_time_s
    if tr_time <= 0.0 and energy.transform_energy_j > 0.0:
        tr_time = motion.min_transform_s

    t0: list[float] = []
    t1: list[float] = []
    seg_start: list[FloatArray] = []
    seg_end: list[FloatArray] = []
    mode: list[int] = []
    power: list[float] = []
    t = 0.0
    for i in range(len(length)):
        # A plan starts and ends on the ground, folded: the planner charges a transform on every
        # take-off and landing edge, including a take-off first and a landing last.
        previous_fly = bool(edge_fly[i - 1]) if i > 0 else False
        if edge_fly[i] != previous_fly and tr_time > 0.0:
            t0.append(t)
            t1.append(t + tr_time)
            seg_start.append(starts[i])
            seg_end.append(starts[i])
            mode.append(Mode.TRANSITION.code)
            power.append(energy.transform_energy_j / tr_time)
            t += tr_time
        t0.append(t)
        t1.append(t + float(duration[i]))
        seg_start.append(starts[i])
        seg_end.append(ends[i])
        mode.append(Mode.FLY.code if edge_fly[i] else Mode.DRIVE.code)
        power.append(float(edge_e[i] / duration[i]))
        t += float(duration[i])
    if edge_fly[-1] and tr_time > 0.0:
        t0.append(t)
        t1.append(t + tr_time)
        seg_start.append(ends[-1])
        seg_end.append(ends[-1])
        mode.append(Mode.TRANSITION.code)
        power.append(energy.transform_energy_j / tr_time)
        t += tr_time
    t0_a, t1_a, power_a = (np.array(v, dtype=np.float64) for v in (t0, t1, power))
    seg_energy = power_a * (t1_a - t0_a)
    energy0 = np.concatenate([[0.0], np.cumsum(seg_energy)[:-1]])
    return Timeline(
        t0_a,
        t1_a,
        np.array(seg_start),
        np.array(seg_end),
        np.array(mode, np.int64),
        power_a,
        energy0,
    )


@dataclass(frozen=True, eq=False)
class Kinematics:
    """Smoothed motion on a regular time grid ``t_s`` (seconds from the start).

    ``position_m``/``velocity_mps``/``accel_mps2`` are (n, 3) in the map frame (plan CRS, z up);
    ``roll_rad``/``pitch_rad``/``yaw_rad`` follow ROS (REP 103, ZYX: positive pitch is nose
    down, yaw counter-clockwise from +x); ``angular_velocity_radps``, ``specific_force_mps2``
    (what an accelerometer reads, gravity included) and ``body_velocity_mps`` are in base_link.
    ``mode`` is 0 drive, 1 fly, 2 transition.
    """

    t_s: FloatArray
    position_m: FloatArray
    velocity_mps: FloatArray
    accel_mps2: FloatArray
    roll_rad: FloatArray
    pitch_rad: FloatArray
    yaw_rad: FloatArray
    angular_velocity_radps: FloatArray
    specific_force_mps2: FloatArray
    body_velocity_mps: FloatArray
    mode: IntArray


def _fill_segments(values: FloatArray, prefer_next: npt.NDArray[np.bool_]) -> FloatArray:
    """Fill NaN entries with the previous valid one (or the next where ``prefer_next``)."""
    out = values.copy()
    idx = np.arange(len(out))
    valid = ~np.isnan(out)
    if not np.any(valid):
        return np.zeros_like(out)
    prev_i = np.maximum.accumulate(np.where(valid, idx, -1))
    next_i = np.minimum.accumulate(np.where(valid, idx, len(out))[::-1])[::-1]
    use_next = (prefer_next & (next_i < len(out))) | (prev_i < 0)
    src = np.where(use_next, next_i, prev_i)
    return np.asarray(out[np.clip(src, 0, len(out) - 1)], np.float64)


def sample_kinematics(
    timeline: Timeline,
    energy: EnergyParams,
    rate_hz: float,
    end_s: float,
    motion: MotionParams = MotionParams(),
    terrain: TerrainSampler | None = None,
) -> Kinematics:
    """Smooth motion and attitude at ``rate_hz`` from 0 to ``end_s`` seconds.

    Position is the timeline's piecewise-linear path filtered by a Gaussian (``smoothing_s``);
    velocity is the segments' constant velocity through the same filter, and acceleration its
    numerical derivative. Heading follows the track
    (held through vertical segments). Driving and folding/unfolding, the body follows the ground:
    pitch from the path's slope, roll from the terrain's cross slope when ``terrain`` is given
    (0 otherwise). Flying, the body z axis is along the thrust that gives the motion's
    acceleration against gravity and drag (0.5*rho*Cd*A_fly*|v|*v).
    """
    dt = 1.0 / rate_hz
    n = math.floor(end_s * rate_hz + 1e-9) + 1
    pad = math.ceil(4.0 * max(motion.smoothing_s, motion.yaw_smoothing_s) * rate_hz)
    t_all = np.arange(n + pad, dtype=np.float64) * dt
    raw = timeline.position_at(t_all)
    origin = raw[0].copy()
    sigma = motion.smoothing_s * rate_hz
    rel = raw - origin
    seg = timeline.segment_at(t_all)
    mode = timeline.mode[seg]
    span = (timeline.t1_s - timeline.t0_s)[:, None]
    seg_vel = np.divide(
        timeline.end_xyz - timeline.start_xyz,
        span,
        out=np.zeros_like(timeline.end_xyz),
        where=span > 0.0,
    )
    raw_vel = np.where((t_all <= timeline.duration_s)[:, None], seg_vel[seg], 0.0)
    # Smooth position and velocity with the same (normalised) kernel and differentiate the
    # velocity numerically: derivative-of-Gaussian kernels are biased by the truncation, in
    # proportion to the signal's magnitude.
    pos = gaussian_filter1d(rel, sigma, axis=0, mode="nearest")
    vel = gaussian_filter1d(raw_vel, sigma, axis=0, mode="nearest")
    acc = np.gradient(vel, dt, axis=0) if len(t_all) > 1 else np.zeros_like(vel)

    # Per-segment heading and ground pitch, held where a segment has none.
    d = timeline.end_xyz - timeline.start_xyz
    horiz = np.hypot(d[:, 0], d[:, 1])
    moving = horiz > 1e-6
    heading = np.where(moving, np.arctan2(d[:, 1], d[:, 0]), np.nan)
    heading = np.unwrap(_fill_segments(heading, np.zeros(len(d), dtype=bool)))
    ground_pitch = np.where(
        (timeline.mode == Mode.DRIVE.code) & moving,
        -np.arctan2(d[:, 2], np.maximum(horiz, 1e-9)),
        np.nan,
    )
    # A landing transition takes the attitude of the drive that follows it.
    after_fly = np.concatenate([[False], timeline.mode[:-1] == Mode.FLY.code])
    ground_pitch = _fill_segments(ground_pitch, after_fly)
    yaw = gaussian_filter1d(heading[seg], motion.yaw_smoothing_s * rate_hz, mode="nearest")

    roll_g = np.zeros(len(t_all))
    if terrain is not None:
        b = motion.roll_baseline_m
        lx, ly = -np.sin(yaw) * b, np.cos(yaw) * b
        z_left = terrain(raw[:, 0] + lx, raw[:, 1] + ly)
        z_right = terrain(raw[:, 0] - lx, raw[:, 1] - ly)
        roll_g = np.nan_to_num(np.arctan((z_left - z_right) / (2.0 * b)), nan=0.0)

    drag_k = 0.5 * energy.air_density_kgpm3 * energy.drag_coefficient * energy.area_fly_m2
    speed = np.linalg.norm(vel, axis=1)
    thrust = acc + np.array([0.0, 0.0, energy.gravity_mps2])
    thrust += (drag_k / energy.mass_kg) * speed[:, None] * vel
    fwd = np.cos(yaw) * thrust[:, 0] + np.sin(yaw) * thrust[:, 1]
    left = -np.sin(yaw) * thrust[:, 0] + np.cos(yaw) * thrust[:, 1]
    fly_pitch = np.arctan2(fwd, thrust[:, 2])
    fly_roll = -np.arctan2(left, np.hypot(fwd, thrust[:, 2]))
    in_air = mode == Mode.FLY.code
    pitch = gaussian_filter1d(np.where(in_air, fly_pitch, ground_pitch[seg]), sigma, mode="nearest")
    roll = gaussian_filter1d(np.where(in_air, fly_roll, roll_g), sigma, mode="nearest")

    rot = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    omega = np.zeros((len(t_all), 3))
    if len(t_all) >= 3:
        omega[1:-1] = (rot[:-2].inv() * rot[2:]).as_rotvec() / (2.0 * dt)
        omega[0], omega[-1] = omega[1], omega[-2]
    inv = rot.inv()
    force = inv.apply(acc + np.array([0.0, 0.0, energy.gravity_mps2]))
    body_vel = inv.apply(vel)
    k = slice(0, n)
    return Kinematics(
        t_all[k],
        pos[k] + origin,
        vel[k],
        acc[k],
        roll[k],
        pitch[k],
        yaw[k],
        omega[k],
        np.asarray(force)[k],
        np.asarray(body_vel)[k],
        mode[k],
    )
