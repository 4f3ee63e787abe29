"""Simulated sensors: noise and rates, and the ROS messages of every topic the simulator
writes (/battery, /odom, /imu/data, /fix, /mode), built lazily from the kinematics.

See ``docs/simulate.md`` for every modelling choice.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from agpipe.config import RobotParams
from agpipe.energy.model import (
    joules_per_soc,
)
from agpipe.errors import ConfigError
from agpipe.simulate.battery import BatteryModel, open_circuit_voltage_v, terminal_current_a
from agpipe.simulate.kinematics import (
    Kinematics,
    Timeline,
    check_nonneg,
)
from agpipe.types import FloatArray, Mode

__all__ = [
    "BATTERY_T",
    "FIX_T",
    "IMU_T",
    "ODOM_T",
    "STRING_T",
    "NoiseParams",
    "RosTypes",
    "SensorRates",
    "Stream",
    "battery_stream",
    "battery_trace",
    "fix_stream",
    "imu_stream",
    "mode_changes",
    "odom_stream",
    "string_stream",
]

IntArray = npt.NDArray[np.int64]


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


class RosTypes:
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


class Stream(NamedTuple):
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


def imu_stream(
    ros: RosTypes, kin: Kinematics, t: FloatArray, start_ns: int, noise: NoiseParams, rng: Any
) -> Stream:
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

    return Stream("/imu/data", IMU_T, stamps, payloads())


def odom_stream(
    ros: RosTypes, kin: Kinematics, t: FloatArray, start_ns: int, noise: NoiseParams, rng: Any
) -> Stream:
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

    return Stream("/odom", ODOM_T, stamps, payloads())


class _BatteryTrace(NamedTuple):
    t_s: FloatArray
    power_w: FloatArray
    voltage_v: FloatArray
    current_a: FloatArray  # positive = discharging
    soc: FloatArray


def battery_trace(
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


def battery_stream(
    ros: RosTypes,
    trace: _BatteryTrace,
    robot: RobotParams,
    model: BatteryModel,
    start_ns: int,
    noise: NoiseParams,
    rng: Any,
) -> Stream:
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

    return Stream("/battery", BATTERY_T, stamps, payloads())


def fix_stream(
    ros: RosTypes,
    kin: Kinematics,
    t: FloatArray,
    crs_wkt: str,
    start_ns: int,
    noise: NoiseParams,
    rng: Any,
) -> Stream:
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

    return Stream("/fix", FIX_T, stamps, payloads())


def string_stream(
    ros: RosTypes, topic: str, t_s: list[float], texts: list[str], start_ns: int
) -> Stream:
    String = ros.t(STRING_T)
    stamps = _stamps(start_ns, np.asarray(t_s, dtype=np.float64))
    payloads = (ros.serialize(String(data=s), STRING_T) for s in texts)
    return Stream(topic, STRING_T, stamps, payloads)


def mode_changes(timeline: Timeline, end_s: float) -> tuple[list[float], list[str]]:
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
