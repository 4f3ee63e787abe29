"""Run simulator: execute a planned path with a "true" robot and write it as a real ROS bag.

The path is re-timed at the true robot's speeds, the electrical power is the true robot's energy
model (:mod:`agpipe.energy.model`) turned into an instantaneous power, and the run is written with
the ``ros`` profile's topics (/battery, /odom, /imu/data, /fix, /mode) plus /agpipe/meta, which
says the run is simulated. See ``docs/simulate.md`` for every modelling choice.

Layers: :func:`build_timeline` and :func:`sample_kinematics` (in :mod:`agpipe.simulate.motion`,
re-exported here) are pure (arrays in, records out);
:func:`simulate_run` adds noise, serialises messages with rosbags and writes the bag atomically;
:func:`read_planned_run` reads one scenario of a plan folder.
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
from scipy.spatial.transform import Rotation

from agpipe.config import RobotParams, robot_to_dict
from agpipe.energy.model import (
    joules_per_soc,
)
from agpipe.errors import ConfigError, LogError
from agpipe.files import publish_dir
from agpipe.logs.battery_model import BatteryModel, open_circuit_voltage_v, terminal_current_a
from agpipe.simulate.motion import (
    Kinematics,
    MotionParams,
    TerrainSampler,
    Timeline,
    build_timeline,
    check_nonneg,
    path_arrays,
    sample_kinematics,
)
from agpipe.types import FloatArray, Mode, Terrain, Waypoints

__all__ = [
    "BagFormat",
    "NoiseParams",
    "PlannedRun",
    "SensorRates",
    "SimulationResult",
    "read_planned_run",
    "simulate_run",
    "start_time_ns",
    "terrain_sampler",
]

IntArray = npt.NDArray[np.int64]
_BASE_EPOCH_S = 1_717_243_200  # 2024-06-01T12:00:00Z


class BagFormat(StrEnum):
    """Bag formats the simulator writes."""

    ROS1 = "ros1"
    ROS2_SQLITE = "ros2-sqlite"
    ROS2_MCAP = "ros2-mcap"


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
        check_nonneg(self)

    def scaled(self, factor: float) -> NoiseParams:
        """Every standard deviation multiplied by ``factor`` (0 gives a noise-free run)."""
        if not (math.isfinite(factor) and factor >= 0.0):
            raise ConfigError(f"noise scale = {factor}: expected a finite number >= 0")
        values = {f.name: getattr(self, f.name) * factor for f in dataclasses.fields(self)}
        return NoiseParams(**values)


@dataclass(frozen=True)
class SensorRates:
    """Publishing rates in hertz; ``mode_hz`` 0 publishes /mode at the start and at every
    change, a positive rate repeats the current mode at that rate (as a robot that publishes
    its mode as a std_msgs/String at 1 Hz does)."""

    imu_hz: float = 100.0
    odom_hz: float = 50.0
    battery_hz: float = 10.0
    gnss_hz: float = 5.0
    mode_hz: float = 0.0

    def __post_init__(self) -> None:
        # mode_hz 0 means "on change"; every other rate must be positive.
        check_nonneg(
            self, positive=[f.name for f in dataclasses.fields(self) if f.name != "mode_hz"]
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


def _noisy(
    kin: Kinematics, t: FloatArray, values: FloatArray, std: float, rng: np.random.Generator
) -> FloatArray:
    """The kinematic series ``values`` at times ``t`` (s) plus zero-mean Gaussian noise of
    standard deviation ``std`` (the series' unit) on every component."""
    sampled = _interp(t, kin.t_s, values)
    return sampled + rng.normal(0.0, std, sampled.shape)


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
    # The noise is drawn in this order (orientation, gyro, accel): a seed's bytes depend on it.
    q = _noisy_quats(kin, t, noise.orientation_std_rad, rng)
    gyro = _noisy(kin, t, kin.angular_velocity_radps, noise.gyro_std_radps, rng)
    accel = _noisy(kin, t, kin.specific_force_mps2, noise.accel_std_mps2, rng)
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
    # The noise is drawn in this order (position, orientation, velocity, rates), as above.
    pos = _noisy(kin, t, kin.position_m, noise.position_std_m, rng)
    q = _noisy_quats(kin, t, noise.orientation_std_rad, rng)
    lin = _noisy(kin, t, kin.body_velocity_mps, noise.velocity_std_mps, rng)
    omega = _noisy(kin, t, kin.angular_velocity_radps, noise.gyro_std_radps, rng)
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
        if not names or names[-1] != Mode.from_code(m).value:
            times.append(t0)
            names.append(Mode.from_code(m).value)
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
        if (out.exists() or out.is_symlink()) and not overwrite:
            raise LogError(f"{out} already exists; not overwriting (use overwrite)")
        publish_dir(target, out)  # a bag file (ROS1) or a bag folder (ROS2)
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
    x, y, z, fly, planned_energy = path_arrays(waypoints)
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
    if rates.mode_hz > 0.0:
        at = grid(rates.mode_hz)
        codes = timeline.mode[timeline.segment_at(at)]
        mode_t, mode_names = at.tolist(), [Mode.from_code(int(c)).value for c in codes]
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
        n_switches=int(
            np.count_nonzero(timeline.mode[timeline.t0_s <= end_s] == Mode.TRANSITION.code)
        ),
        warnings=tuple(notes),
    )


class PlannedRun(NamedTuple):
    """One scenario of a plan folder: its waypoints (what :func:`simulate_run` executes) and
    where it lies."""

    scenario_id: str
    waypoints: Waypoints
    crs_wkt: str | None
    cell_size_m: float
    dem: str


def read_planned_run(plan_dir: str | os.PathLike[str], scenario_id: str) -> PlannedRun:
    """Scenario ``scenario_id`` of a plan folder, read with :func:`agpipe.outputs.read_plan`
    (every problem is one ScenarioError naming the file). Only plans with status ok can be
    run."""
    from agpipe.outputs.parquet import read_ok_plan

    plan, wp = read_ok_plan(plan_dir, scenario_id, "simulated")
    meta = plan.metadata
    return PlannedRun(
        scenario_id, wp, meta["crs_wkt"], float(meta["cell_size_m"]), str(meta["dem"])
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
