"""Run simulator: execute a planned path with a "true" robot and write it as a real ROS bag.

The path is re-timed at the true robot's speeds, the electrical power is the true robot's energy
model (:mod:`agpipe.energy.model`) turned into an instantaneous power, and the run is written with
the ``ros`` profile's topics (/battery, /odom, /imu/data, /fix, /mode) plus /agpipe/meta, which
says the run is simulated. See ``docs/simulate.md`` for every modelling choice.

Layers: :func:`build_timeline` and :func:`sample_kinematics` are pure (arrays in, records out);
:func:`simulate_run` adds noise, serialises messages with rosbags and writes the bag atomically;
:func:`read_plan` reads one scenario of a plan folder.
"""

from __future__ import annotations

import dataclasses
import heapq
import json
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from agpipe.config import EnergyParams, RobotParams, robot_to_dict
from agpipe.energy.model import (
    drive_coefficients,
    edge_energy,
    fly_coefficients,
    joules_per_soc,
)
from agpipe.errors import ConfigError, LogError, ScenarioError
from agpipe.logs.battery_model import BatteryModel, open_circuit_voltage_v, terminal_current_a
from agpipe.types import FloatArray, Terrain, Waypoints

__all__ = [
    "BagFormat",
    "Kinematics",
    "MotionParams",
    "NoiseParams",
    "PlannedRun",
    "SensorRates",
    "SimulationResult",
    "TerrainSampler",
    "Timeline",
    "build_timeline",
    "read_plan",
    "sample_kinematics",
    "simulate_run",
    "start_time_ns",
    "terrain_sampler",
]

IntArray = npt.NDArray[np.int64]
TerrainSampler = Callable[[FloatArray, FloatArray], FloatArray]
"""Ground elevation in metres at x, y (metres in the plan's CRS); NaN where unknown."""

DRIVE, FLY, TRANSITION = 0, 1, 2
MODE_NAMES = ("drive", "fly", "transition")
_BASE_EPOCH_S = 1_717_243_200  # 2024-06-01T12:00:00Z


class BagFormat(StrEnum):
    """Bag formats the simulator writes."""

    ROS1 = "ros1"
    ROS2_SQLITE = "ros2-sqlite"
    ROS2_MCAP = "ros2-mcap"


def _check_nonneg(obj: object) -> None:
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
            raise ConfigError(f"{type(obj).__name__}.{f.name} = {value!r}: expected >= 0")


@dataclass(frozen=True)
class NoiseParams:
    """Standard deviations of the zero-mean Gaussian sensor noise (0 turns a term off)."""

    voltage_std_v: float = 0.05
    current_std_a: float = 0.2
    position_std_m: float = 0.02  # odometry position
    velocity_std_mps: float = 0.02  # odometry linear velocity
    orientation_std_rad: float = 0.002  # IMU and odometry roll, pitch, yaw
    gyro_std_radps: float = 0.005
    accel_std_mps2: float = 0.05
    gnss_horizontal_std_m: float = 0.5
    gnss_vertical_std_m: float = 1.0

    def __post_init__(self) -> None:
        _check_nonneg(self)

    def scaled(self, factor: float) -> NoiseParams:
        """Every standard deviation multiplied by ``factor`` (0 gives a noise-free run)."""
        if not (math.isfinite(factor) and factor >= 0.0):
            raise ConfigError(f"noise scale = {factor}: expected a finite number >= 0")
        values = {f.name: getattr(self, f.name) * factor for f in dataclasses.fields(self)}
        return NoiseParams(**values)


@dataclass(frozen=True)
class SensorRates:
    """Publishing rates in hertz."""

    imu_hz: float = 100.0
    odom_hz: float = 50.0
    battery_hz: float = 10.0
    gnss_hz: float = 5.0

    def __post_init__(self) -> None:
        _check_nonneg(self)
        for f in dataclasses.fields(self):
            if getattr(self, f.name) <= 0.0:
                raise ConfigError(f"SensorRates.{f.name} must be > 0")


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
        _check_nonneg(self)
        for name in ("smoothing_s", "yaw_smoothing_s", "min_transform_s", "roll_baseline_m"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"MotionParams.{name} must be > 0")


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
        return int(np.count_nonzero(self.mode == TRANSITION))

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


def _path_arrays(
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
            mode.append(TRANSITION)
            power.append(energy.transform_energy_j / tr_time)
            t += tr_time
        t0.append(t)
        t1.append(t + float(duration[i]))
        seg_start.append(starts[i])
        seg_end.append(ends[i])
        mode.append(FLY if edge_fly[i] else DRIVE)
        power.append(float(edge_e[i] / duration[i]))
        t += float(duration[i])
    if edge_fly[-1] and tr_time > 0.0:
        t0.append(t)
        t1.append(t + tr_time)
        seg_start.append(ends[-1])
        seg_end.append(ends[-1])
        mode.append(TRANSITION)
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
        (timeline.mode == DRIVE) & moving, -np.arctan2(d[:, 2], np.maximum(horiz, 1e-9)), np.nan
    )
    # A landing transition takes the attitude of the drive that follows it.
    after_fly = np.concatenate([[False], timeline.mode[:-1] == FLY])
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
    in_air = mode == FLY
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


@dataclass(frozen=True)
class SimulationResult:
    """What :func:`simulate_run` wrote.

    ``energy_j`` is the electrical energy the true robot used until the run ended,
    ``model_energy_j`` the true robot's model energy of the whole planned path, and
    ``planned_energy_j`` the plan's own final energy (NaN when the waypoints had none), joules.
    Times ``start_ns``/``end_ns`` are UTC nanoseconds of the first and last message stamps.
    """

    path: Path
    format: BagFormat
    message_counts: dict[str, int]
    start_ns: int
    end_ns: int
    duration_s: float
    energy_j: float
    model_energy_j: float
    planned_energy_j: float
    soc_final: float
    stopped_early: bool
    battery_depleted: bool
    n_switches: int
    warnings: tuple[str, ...] = field(default=())

    @property
    def n_messages(self) -> int:
        return sum(self.message_counts.values())


def start_time_ns(seed: int) -> int:
    """UTC start of a simulated run in nanoseconds: 2024-06-01T12:00:00Z plus (seed mod 8760)
    hours, so runs made with different seeds do not overlap in time."""
    return (_BASE_EPOCH_S + (seed % 8760) * 3600) * 1_000_000_000


class _Ros:
    """Message classes and serialiser of one ROS generation (typestore from rosbags)."""

    def __init__(self, ros1: bool) -> None:
        from rosbags.typesys import Stores, get_typestore

        self.ros1 = ros1
        self.store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        self.types: dict[str, Any] = dict(self.store.types)

    def t(self, name: str) -> Any:
        return self.types[name]

    def header(self, stamp_ns: int, frame_id: str, seq: int) -> Any:
        stamp = self.t("builtin_interfaces/msg/Time")(
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
        )
        if self.ros1:
            return self.t("std_msgs/msg/Header")(seq=seq, stamp=stamp, frame_id=frame_id)
        return self.t("std_msgs/msg/Header")(stamp=stamp, frame_id=frame_id)

    def serialize(self, msg: Any, typename: str) -> bytes:
        if self.ros1:
            return bytes(self.store.serialize_ros1(msg, typename))
        return bytes(self.store.serialize_cdr(msg, typename))


IMU_T = "sensor_msgs/msg/Imu"
ODOM_T = "nav_msgs/msg/Odometry"
BATTERY_T = "sensor_msgs/msg/BatteryState"
FIX_T = "sensor_msgs/msg/NavSatFix"
STRING_T = "std_msgs/msg/String"


class _Stream(NamedTuple):
    """One topic: its stamps (UTC ns) and its serialised messages, built lazily in order."""

    topic: str
    msgtype: str
    stamps: IntArray
    payloads: Iterator[bytes]


def _diag(values: list[float], size: int) -> FloatArray:
    cov = np.zeros((size, size))
    np.fill_diagonal(cov, values)
    return cov.reshape(-1)


def _stamps(start_ns: int, t_s: FloatArray) -> IntArray:
    return start_ns + np.round(t_s * 1e9).astype(np.int64)


def _rows(*arrays: npt.NDArray[Any], block: int = 4096) -> Iterator[tuple[Any, ...]]:
    """Rows of equally long arrays as Python scalars/lists, converted one block at a time."""
    for start in range(0, len(arrays[0]), block):
        yield from zip(*(a[start : start + block].tolist() for a in arrays), strict=True)


def _interp(t: FloatArray, kin_t: FloatArray, arr: FloatArray) -> FloatArray:
    if arr.ndim == 1:
        return np.interp(t, kin_t, arr)
    return np.column_stack([np.interp(t, kin_t, arr[:, j]) for j in range(arr.shape[1])])


def _noisy_quats(
    kin: Kinematics, t: FloatArray, std_rad: float, rng: np.random.Generator
) -> FloatArray:
    """Orientation quaternions (x, y, z, w) at ``t`` with noise on roll, pitch and yaw."""
    ang = [_interp(t, kin.t_s, a) for a in (kin.yaw_rad, kin.pitch_rad, kin.roll_rad)]
    zyx = np.column_stack(ang) + rng.normal(0.0, std_rad, (len(t), 3))
    return np.asarray(Rotation.from_euler("ZYX", zyx).as_quat(), np.float64)


def _imu_stream(
    ros: _Ros, kin: Kinematics, t: FloatArray, start_ns: int, noise: NoiseParams, rng: Any
) -> _Stream:
    n = len(t)
    q = _noisy_quats(kin, t, noise.orientation_std_rad, rng)
    gyro = _interp(t, kin.t_s, kin.angular_velocity_radps)
    gyro = gyro + rng.normal(0.0, noise.gyro_std_radps, (n, 3))
    accel = _interp(t, kin.t_s, kin.specific_force_mps2)
    accel = accel + rng.normal(0.0, noise.accel_std_mps2, (n, 3))
    stamps = _stamps(start_ns, t)
    Imu, Q = ros.t(IMU_T), ros.t("geometry_msgs/msg/Quaternion")
    V = ros.t("geometry_msgs/msg/Vector3")
    cov_o = _diag([noise.orientation_std_rad**2] * 3, 3)
    cov_g = _diag([noise.gyro_std_radps**2] * 3, 3)
    cov_a = _diag([noise.accel_std_mps2**2] * 3, 3)

    def payloads() -> Iterator[bytes]:
        for k, (stamp, qk, gk, ak) in enumerate(_rows(stamps, q, gyro, accel)):
            msg = Imu(
                header=ros.header(stamp, "base_link", k),
                orientation=Q(x=qk[0], y=qk[1], z=qk[2], w=qk[3]),
                orientation_covariance=cov_o,
                angular_velocity=V(x=gk[0], y=gk[1], z=gk[2]),
                angular_velocity_covariance=cov_g,
                linear_acceleration=V(x=ak[0], y=ak[1], z=ak[2]),
                linear_acceleration_covariance=cov_a,
            )
            yield ros.serialize(msg, IMU_T)

    return _Stream("/imu/data", IMU_T, stamps, payloads())


def _odom_stream(
    ros: _Ros, kin: Kinematics, t: FloatArray, start_ns: int, noise: NoiseParams, rng: Any
) -> _Stream:
    n = len(t)
    pos = _interp(t, kin.t_s, kin.position_m) + rng.normal(0.0, noise.position_std_m, (n, 3))
    q = _noisy_quats(kin, t, noise.orientation_std_rad, rng)
    lin = _interp(t, kin.t_s, kin.body_velocity_mps)
    lin = lin + rng.normal(0.0, noise.velocity_std_mps, (n, 3))
    omega = _interp(t, kin.t_s, kin.angular_velocity_radps)
    omega = omega + rng.normal(0.0, noise.gyro_std_radps, (n, 3))
    stamps = _stamps(start_ns, t)
    T = ros.t
    Odom, Pose, PoseCov = (
        T(ODOM_T),
        T("geometry_msgs/msg/Pose"),
        T("geometry_msgs/msg/PoseWithCovariance"),
    )
    Twist, TwistCov = T("geometry_msgs/msg/Twist"), T("geometry_msgs/msg/TwistWithCovariance")
    Point, Q = T("geometry_msgs/msg/Point"), T("geometry_msgs/msg/Quaternion")
    V = T("geometry_msgs/msg/Vector3")
    pose_cov = _diag([noise.position_std_m**2] * 3 + [noise.orientation_std_rad**2] * 3, 6)
    twist_cov = _diag([noise.velocity_std_mps**2] * 3 + [noise.gyro_std_radps**2] * 3, 6)

    def payloads() -> Iterator[bytes]:
        for k, (stamp, p, qk, v, w) in enumerate(_rows(stamps, pos, q, lin, omega)):
            pose = Pose(
                position=Point(x=p[0], y=p[1], z=p[2]),
                orientation=Q(x=qk[0], y=qk[1], z=qk[2], w=qk[3]),
            )
            twist = Twist(linear=V(x=v[0], y=v[1], z=v[2]), angular=V(x=w[0], y=w[1], z=w[2]))
            msg = Odom(
                header=ros.header(stamp, "map", k),
                child_frame_id="base_link",
                pose=PoseCov(pose=pose, covariance=pose_cov),
                twist=TwistCov(twist=twist, covariance=twist_cov),
            )
            yield ros.serialize(msg, ODOM_T)

    return _Stream("/odom", ODOM_T, stamps, payloads())


class _BatteryTrace(NamedTuple):
    t_s: FloatArray
    power_w: FloatArray
    voltage_v: FloatArray
    current_a: FloatArray  # positive = discharging
    soc: FloatArray


def _battery_trace(
    timeline: Timeline, robot: RobotParams, model: BatteryModel, t: FloatArray
) -> _BatteryTrace:
    """Terminal power, voltage, current and SOC at the battery stamps ``t`` (noise-free).

    Each sample reports the mean power of the interval since the previous sample (a coulomb
    counting fuel gauge), so V*I*dt summed over the samples is exactly the energy used.
    """
    energy = timeline.energy_at(t)
    power = np.empty(len(t))
    power[0] = timeline.power_w[0]
    if len(t) > 1:
        power[1:] = np.diff(energy) / np.diff(t)
    soc = robot.battery.soc0 - energy / joules_per_soc(robot.energy)
    ocv = open_circuit_voltage_v(model, soc)
    current = terminal_current_a(model, ocv, power)
    return _BatteryTrace(t, power, ocv - current * model.r_internal_ohm, current, soc)


def _battery_stream(
    ros: _Ros,
    trace: _BatteryTrace,
    robot: RobotParams,
    model: BatteryModel,
    start_ns: int,
    noise: NoiseParams,
    rng: Any,
) -> _Stream:
    n = len(trace.t_s)
    volts = trace.voltage_v + rng.normal(0.0, noise.voltage_std_v, n)
    # ROS convention: negative current while discharging.
    amps = -(trace.current_a + rng.normal(0.0, noise.current_std_a, n))
    soc = np.clip(trace.soc, 0.0, 1.0)
    cap_ah = model.capacity_ah(robot.energy.battery_capacity_wh)
    stamps = _stamps(start_ns, trace.t_s)
    Battery = ros.t(BATTERY_T)
    no_temps = np.zeros(0, dtype=np.float32)
    cells = model.n_cells_series

    def payloads() -> Iterator[bytes]:
        for k, (stamp, v, i, s) in enumerate(_rows(stamps, volts, amps, soc)):
            msg = Battery(
                header=ros.header(stamp, "base_link", k),
                voltage=v,
                temperature=model.temperature_c,
                current=i,
                charge=s * cap_ah,
                capacity=cap_ah,
                design_capacity=cap_ah,
                percentage=s,
                power_supply_status=Battery.POWER_SUPPLY_STATUS_DISCHARGING,
                power_supply_health=Battery.POWER_SUPPLY_HEALTH_GOOD,
                power_supply_technology=Battery.POWER_SUPPLY_TECHNOLOGY_LION,
                present=True,
                cell_voltage=np.full(cells, v / cells, dtype=np.float32),
                cell_temperature=no_temps,
                location="main",
                serial_number="agpipe-sim",
            )
            yield ros.serialize(msg, BATTERY_T)

    return _Stream("/battery", BATTERY_T, stamps, payloads())


def _fix_stream(
    ros: _Ros,
    kin: Kinematics,
    t: FloatArray,
    crs_wkt: str,
    start_ns: int,
    noise: NoiseParams,
    rng: Any,
) -> _Stream:
    from agpipe.terrain.crs import transform_points

    n = len(t)
    pos = _interp(t, kin.t_s, kin.position_m)
    xy = pos[:, :2] + rng.normal(0.0, noise.gnss_horizontal_std_m, (n, 2))
    alt = pos[:, 2] + rng.normal(0.0, noise.gnss_vertical_std_m, n)
    lon, lat = transform_points(crs_wkt, "EPSG:4326", xy[:, 0], xy[:, 1])
    stamps = _stamps(start_ns, t)
    Fix, Status = ros.t(FIX_T), ros.t("sensor_msgs/msg/NavSatStatus")
    h2, v2 = noise.gnss_horizontal_std_m**2, noise.gnss_vertical_std_m**2
    cov = _diag([h2, h2, v2], 3)

    def payloads() -> Iterator[bytes]:
        for k, (stamp, la, lo, al) in enumerate(_rows(stamps, lat, lon, alt)):
            msg = Fix(
                header=ros.header(stamp, "base_link", k),
                status=Status(status=Status.STATUS_FIX, service=Status.SERVICE_GPS),
                latitude=la,
                longitude=lo,
                altitude=al,
                position_covariance=cov,
                position_covariance_type=Fix.COVARIANCE_TYPE_DIAGONAL_KNOWN,
            )
            yield ros.serialize(msg, FIX_T)

    return _Stream("/fix", FIX_T, stamps, payloads())


def _string_stream(
    ros: _Ros, topic: str, t_s: list[float], texts: list[str], start_ns: int
) -> _Stream:
    String = ros.t(STRING_T)
    stamps = _stamps(start_ns, np.asarray(t_s, dtype=np.float64))
    payloads = (ros.serialize(String(data=s), STRING_T) for s in texts)
    return _Stream(topic, STRING_T, stamps, payloads)


def _mode_changes(timeline: Timeline, end_s: float) -> tuple[list[float], list[str]]:
    """Times (s) and names of the mode at the start and at every change up to ``end_s``."""
    times: list[float] = []
    names: list[str] = []
    for t0, m in zip(timeline.t0_s.tolist(), timeline.mode.tolist(), strict=True):
        if t0 > end_s:
            break
        if not names or names[-1] != MODE_NAMES[m]:
            times.append(t0)
            names.append(MODE_NAMES[m])
    return times, names


def _tagged(index: int, stream: _Stream) -> Iterator[tuple[int, int, bytes]]:
    """(stamp ns, stream index, payload) of every message; sorts by time, then stream."""
    for stamp, payload in zip(stream.stamps.tolist(), stream.payloads, strict=True):
        yield stamp, index, payload


def _write_bag(
    fmt: BagFormat,
    out: Path,
    ros: _Ros,
    streams: list[_Stream],
    custom_data: dict[str, str],
    overwrite: bool,
    compress: bool,
    progress: Callable[[int, int], None] | None,
) -> None:
    """Write the streams merged in time order (ties: stream order) to a temporary bag next to
    ``out``, then rename it into place; nothing is left behind on failure."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag1 import WriterError as WriterError1
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.rosbag2 import WriterError as WriterError2

    total = sum(len(s.stamps) for s in streams)
    merged = heapq.merge(*(_tagged(i, s) for i, s in enumerate(streams)))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    target = tmpdir / out.name
    try:
        writer: Writer1 | Writer2
        if fmt is BagFormat.ROS1:
            writer = Writer1(target)
            if compress:
                writer.set_compression(Writer1.CompressionFormat.LZ4)
        else:
            mcap = fmt is BagFormat.ROS2_MCAP
            plugin = StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3
            writer = Writer2(target, version=8, storage_plugin=plugin)
            if compress:
                # zstd chunks inside the MCAP file; per-message zstd in sqlite3.
                mode = CompressionMode.STORAGE if mcap else CompressionMode.MESSAGE
                writer.set_compression(mode, CompressionFormat.ZSTD)
        with writer:
            conns = [
                writer.add_connection(s.topic, s.msgtype, typestore=ros.store) for s in streams
            ]
            if isinstance(writer, Writer2):
                for key, value in custom_data.items():
                    writer.set_custom_data(key, value)
            for done, (stamp, which, payload) in enumerate(merged, start=1):
                writer.write(conns[which], stamp, payload)
                if progress is not None and (done % 2000 == 0 or done == total):
                    progress(done, total)
        if out.exists() or out.is_symlink():
            if not overwrite:
                raise LogError(f"{out} already exists; not overwriting (use overwrite)")
            os.replace(out, tmpdir / ".previous")
        os.replace(target, out)
    except LogError:
        raise
    except (WriterError1, WriterError2, OSError) as err:
        raise LogError(f"could not write the {fmt.value} bag {out}: {err}") from err
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def simulate_run(
    waypoints: pd.DataFrame | Waypoints | Mapping[str, Any],
    robot: RobotParams,
    *,
    crs_wkt: str | None,
    fmt: BagFormat | str,
    out: str | os.PathLike[str],
    seed: int,
    noise: NoiseParams = NoiseParams(),
    stop_fraction: float = 1.0,
    scenario_id: str = "",
    rates: SensorRates = SensorRates(),
    battery: BatteryModel | None = None,
    motion: MotionParams = MotionParams(),
    terrain: TerrainSampler | None = None,
    start_ns: int | None = None,
    overwrite: bool = False,
    compress: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Execute ``waypoints`` with the true ``robot`` and write the run as a ``fmt`` bag at ``out``.

    ``waypoints`` is a plan's waypoint table (columns x, y, z in metres of the plan CRS, mode
    drive|fly per arriving edge, optional seq and energy_j), a :class:`~agpipe.types.Waypoints`,
    or a mapping of those columns. ``crs_wkt`` is the plan CRS (``None`` or empty: no /fix, with a
    warning). ``stop_fraction`` in (0, 1] ends the run after that fraction of its duration.
    ``start_ns`` defaults to :func:`start_time_ns` of ``seed``; ``battery`` to a 12S
    :class:`~agpipe.logs.battery_model.BatteryModel`. The same inputs and seed give the same
    message payloads byte for byte. ``compress`` writes LZ4 chunks (ROS1), zstd MCAP chunks or
    zstd messages (sqlite3); ``overwrite`` replaces an existing ``out`` once the new bag is
    complete; ``progress(done, total)`` is called as messages are written.
    """
    battery = BatteryModel() if battery is None else battery
    try:
        fmt = BagFormat(fmt)
    except ValueError:
        choices = ", ".join(f.value for f in BagFormat)
        raise ConfigError(f"unknown bag format {fmt!r}: expected one of {choices}") from None
    if not (0.0 < stop_fraction <= 1.0):
        raise ConfigError(f"stop fraction = {stop_fraction}: expected > 0 and <= 1")
    if seed < 0:
        raise ConfigError(f"seed = {seed}: expected >= 0")
    out_path = Path(out)
    if (out_path.exists() or out_path.is_symlink()) and not overwrite:
        raise LogError(f"{out_path} already exists; not overwriting (use overwrite)")
    x, y, z, fly, planned_energy = _path_arrays(waypoints)
    timeline = build_timeline(x, y, z, fly, robot.energy, motion)
    notes: list[str] = []
    end_s = stop_fraction * timeline.duration_s
    available_j = robot.battery.soc0 * joules_per_soc(robot.energy)
    depleted = float(timeline.energy_at(np.array([end_s]))[0]) > available_j
    if depleted:
        seg_end = timeline.energy0_j + timeline.power_w * (timeline.t1_s - timeline.t0_s)
        i = int(np.searchsorted(seg_end, available_j))
        end_s = float(
            timeline.t0_s[i] + (available_j - timeline.energy0_j[i]) / timeline.power_w[i]
        )
        notes.append(f"battery empty after {end_s:.1f} s of {timeline.duration_s:.1f} s")
    t0_ns = start_time_ns(seed) if start_ns is None else start_ns
    ros = _Ros(ros1=fmt is BagFormat.ROS1)
    rng_imu, rng_odom, rng_bat, rng_fix = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)
    )
    base_hz = max(rates.imu_hz, rates.odom_hz, rates.battery_hz, rates.gnss_hz)
    kin = sample_kinematics(timeline, robot.energy, base_hz, end_s, motion, terrain)

    def grid(rate_hz: float) -> FloatArray:
        return np.arange(math.floor(end_s * rate_hz + 1e-9) + 1, dtype=np.float64) / rate_hz

    trace = _battery_trace(timeline, robot, battery, grid(rates.battery_hz))
    meta = {
        "simulated": True,
        "robot": robot.name,
        "scenario": scenario_id,
        "seed": seed,
        "format": fmt.value,
        "start_ns": t0_ns,
        "stop_fraction": stop_fraction,
        "true_params": robot_to_dict(robot),
        "battery_model": dataclasses.asdict(battery),
        "noise": dataclasses.asdict(noise),
        "rates": dataclasses.asdict(rates),
        "motion": dataclasses.asdict(motion),
    }
    mode_t, mode_names = _mode_changes(timeline, end_s)
    meta_json = json.dumps(meta, default=str)
    streams = [
        _string_stream(ros, "/agpipe/meta", [0.0], [meta_json], t0_ns),
        _battery_stream(ros, trace, robot, battery, t0_ns, noise, rng_bat),
        _odom_stream(ros, kin, grid(rates.odom_hz), t0_ns, noise, rng_odom),
        _imu_stream(ros, kin, grid(rates.imu_hz), t0_ns, noise, rng_imu),
        _string_stream(ros, "/mode", mode_t, mode_names, t0_ns),
    ]
    if crs_wkt:
        streams.append(_fix_stream(ros, kin, grid(rates.gnss_hz), crs_wkt, t0_ns, noise, rng_fix))
    else:
        notes.append("the plan has no CRS: /fix (NavSatFix) was not written")
    custom = {
        "agpipe.simulated": "true",
        "agpipe.robot": robot.name,
        "agpipe.scenario": scenario_id,
        "agpipe.seed": str(seed),
    }
    _write_bag(fmt, out_path, ros, streams, custom, overwrite, compress, progress)
    for note in notes:
        warnings.warn(f"simulate {out_path}: {note}", stacklevel=2)
    all_stamps = np.concatenate([s.stamps for s in streams])
    return SimulationResult(
        path=out_path,
        format=fmt,
        message_counts={s.topic: len(s.stamps) for s in streams},
        start_ns=int(all_stamps.min()),
        end_ns=int(all_stamps.max()),
        duration_s=end_s,
        energy_j=float(timeline.energy_at(np.array([end_s]))[0]),
        model_energy_j=timeline.total_energy_j,
        planned_energy_j=planned_energy,
        soc_final=float(
            robot.battery.soc0
            - timeline.energy_at(np.array([end_s]))[0] / joules_per_soc(robot.energy)
        ),
        stopped_early=stop_fraction < 1.0 or depleted,
        battery_depleted=depleted,
        n_switches=int(np.count_nonzero(timeline.mode[timeline.t0_s <= end_s] == TRANSITION)),
        warnings=tuple(notes),
    )


class PlannedRun(NamedTuple):
    """One scenario of a plan folder: its waypoint table and where it lies."""

    scenario_id: str
    waypoints: pd.DataFrame
    crs_wkt: str | None
    cell_size_m: float
    dem: str


def read_plan(plan_dir: str | os.PathLike[str], scenario_id: str) -> PlannedRun:
    """Read scenario ``scenario_id`` of a plan folder (``summary.parquet`` and
    ``waypoints/scenario_id=ID/part-0.parquet``). Only plans with status ok can be run."""
    root = Path(plan_dir)
    if not root.is_dir():
        raise LogError(f"plan folder {root} does not exist")
    summary_path = root / "summary.parquet"
    if not summary_path.is_file():
        raise LogError(f"plan folder {root} has no summary.parquet")
    try:
        summary = pq.read_table(summary_path).to_pandas()
    except (OSError, pa.ArrowException) as err:
        raise LogError(f"could not read {summary_path}: {err}") from err
    if "scenario_id" not in summary.columns:
        raise LogError(f"{summary_path} has no scenario_id column")
    rows = summary[summary["scenario_id"].astype(str) == scenario_id]
    if rows.empty:
        known = ", ".join(map(str, summary["scenario_id"].tolist()[:10])) or "none"
        raise ScenarioError(f"scenario {scenario_id!r} is not in {summary_path} (has: {known})")
    row = rows.iloc[0]
    status = str(row.get("status", "ok"))
    if status != "ok":
        reason = str(row.get("reason", "") or "no reason given")
        raise ScenarioError(
            f"scenario {scenario_id!r} in {summary_path} has status {status} ({reason}); "
            "only ok plans can be simulated"
        )
    if Path(scenario_id).name != scenario_id or scenario_id in ("", ".", ".."):
        raise ScenarioError(f"scenario id {scenario_id!r} is not a plain file name")
    part_dir = root / "waypoints" / f"scenario_id={scenario_id}"
    wp_path = part_dir / "part-0.parquet"
    if not wp_path.is_file():
        raise LogError(
            f"plan folder {root} has no waypoints for scenario {scenario_id!r} (expected {wp_path})"
        )
    try:
        table = pq.ParquetFile(wp_path).read()
    except (OSError, pa.ArrowException) as err:
        raise LogError(f"could not read {wp_path}: {err}") from err
    missing = [c for c in ("x", "y", "z", "mode") if c not in table.column_names]
    if missing:
        raise LogError(f"{wp_path} lacks the column(s) {', '.join(missing)}")
    crs = str(row.get("crs_wkt", "") or "")
    return PlannedRun(
        scenario_id,
        table.to_pandas(),
        crs or None,
        float(row.get("cell_size_m", math.nan)),
        str(row.get("dem", "")),
    )


def terrain_sampler(terrain: Terrain, crs_wkt: str | None) -> TerrainSampler:
    """Bilinear ground elevation (metres) of ``terrain`` at points in the plan CRS ``crs_wkt``.

    Points are moved into the terrain's CRS when the two differ; nodata and points outside the
    grid give NaN. Load the DEM with :func:`agpipe.terrain.load_dem` (as the planner does).
    """
    from scipy.ndimage import map_coordinates

    from agpipe.terrain.crs import parse_crs, transform_points
    from agpipe.terrain.grid import fractional_rowcol

    grid, band = terrain.grid, terrain.elevation_m
    move: tuple[str, str] | None = None
    if crs_wkt and grid.crs is not None and parse_crs(crs_wkt) != parse_crs(grid.crs):
        move = (crs_wkt, grid.crs)

    def sample(x: FloatArray, y: FloatArray) -> FloatArray:
        xs, ys = (x, y) if move is None else transform_points(move[0], move[1], x, y)
        rows, cols = fractional_rowcol(grid, xs, ys)
        coords = np.vstack([np.ravel(rows) - 0.5, np.ravel(cols) - 0.5])
        values = map_coordinates(band, coords, order=1, mode="constant", cval=np.nan)
        return np.asarray(values, np.float64).reshape(np.shape(rows))

    return sample
