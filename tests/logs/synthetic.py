"""Generated robot runs for the ingest tests, written with the real writers.

:func:`ground_truth` makes a short air-ground run (drive, take off, fly, land, drive) with known
values; :func:`ros_messages` turns it into ROS messages of a typestore; :func:`write_log` writes
them as a ROS1 bag (rosbags), a ROS2 bag with sqlite3 or mcap storage (rosbags) or a bare MCAP
file (mcap's writer). The PX4 helpers do the same with minimal ``px4_msgs`` definitions.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Nodetype
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

T0_NS = 1_700_000_000_000_000_000
LATENCY_NS = 2_000_000  # log time = header stamp + 2 ms

Message = tuple[str, str, int, Any]  # topic, msgtype, log time (ns), message object

_NUMPY = {
    "bool": np.bool_,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
    "byte": np.uint8,
    "char": np.uint8,
}


def make_msg(ts: Typestore, msgtype: str, **values: Any) -> Any:
    """A message of ``msgtype`` with ``values`` (nested dicts for sub-messages), zeros elsewhere."""
    cls = ts.types[msgtype]
    kwargs: dict[str, Any] = {}
    for name, (nodetype, spec) in ts.fielddefs[msgtype][1]:
        value = values.get(name)
        if nodetype == Nodetype.NAME:
            kwargs[name] = (
                value if not isinstance(value, dict | None) else make_msg(ts, spec, **(value or {}))
            )
        elif nodetype == Nodetype.BASE:
            default: Any = "" if spec[0] == "string" else 0
            kwargs[name] = default if value is None else value
        elif nodetype == Nodetype.ARRAY:
            dtype = _NUMPY[spec[0][1][0]]
            kwargs[name] = np.zeros(spec[1], dtype) if value is None else np.asarray(value, dtype)
        else:
            sub_type, sub_spec = spec[0]
            if sub_type == Nodetype.BASE and sub_spec[0] != "string":
                dtype = _NUMPY[sub_spec[0]]
                kwargs[name] = np.asarray(value if value is not None else [], dtype)
            else:
                kwargs[name] = list(value or [])
    fields = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in kwargs.items() if k in fields})


@dataclass(frozen=True)
class Truth:
    """What a generated run holds, per stream (times in ns, SI units, ENU/FLU frames)."""

    battery_t: npt.NDArray[np.int64]
    voltage_v: npt.NDArray[np.float64]
    current_a: npt.NDArray[np.float64]  # positive while discharging
    soc: npt.NDArray[np.float64]  # 0-1
    pose_t: npt.NDArray[np.int64]
    x_m: npt.NDArray[np.float64]
    y_m: npt.NDArray[np.float64]
    z_m: npt.NDArray[np.float64]
    yaw_rad: npt.NDArray[np.float64]
    speed_mps: npt.NDArray[np.float64]  # forward, body x
    imu_t: npt.NDArray[np.int64]
    gyro_z: npt.NDArray[np.float64]
    fix_t: npt.NDArray[np.int64]
    lat_deg: npt.NDArray[np.float64]
    lon_deg: npt.NDArray[np.float64]
    mode_t: npt.NDArray[np.int64]
    modes: tuple[str, ...]


def _times(rate_hz: float, seconds: float) -> npt.NDArray[np.int64]:
    n = round(seconds * rate_hz)
    return T0_NS + (np.arange(n) * (1e9 / rate_hz)).astype(np.int64)


def ground_truth(seconds: float = 4.0) -> Truth:
    """Drive 0-1 s, climb to 5 m 1-1.5 s, fly to 3 s, land by 3.5 s, drive to the end."""
    bt, pt, it, ft = (
        _times(10, seconds),
        _times(50, seconds),
        _times(100, seconds),
        _times(5, seconds),
    )

    def z_at(t: npt.NDArray[np.int64]) -> npt.NDArray[np.float64]:
        s = (t - T0_NS) / 1e9
        return np.interp(s, [0, 1, 1.5, 3, 3.5, seconds], [0, 0, 5, 5, 0, 0])

    sp = (pt - T0_NS) / 1e9
    current = 8.0 + 4.0 * np.sin((bt - T0_NS) / 1e9)
    return Truth(
        battery_t=bt,
        voltage_v=np.round(24.0 - 0.1 * (bt - T0_NS) / 1e9, 3),
        current_a=np.round(current, 3),
        soc=np.round(0.9 - 0.01 * (bt - T0_NS) / 1e9, 4),
        pose_t=pt,
        x_m=np.cos(sp),
        y_m=np.sin(sp),
        z_m=z_at(pt),
        yaw_rad=0.3 * sp - 0.5,
        speed_mps=np.full(pt.size, 1.5),
        imu_t=it,
        gyro_z=np.full(it.size, 0.3),
        fix_t=ft,
        lat_deg=47.0 + 1e-5 * np.arange(ft.size),
        lon_deg=np.full(ft.size, 8.0),
        mode_t=np.array([T0_NS, T0_NS + 1_000_000_000, T0_NS + 3_500_000_000], dtype=np.int64),
        modes=("drive", "fly", "drive"),
    )


def _stamp(t: int) -> dict[str, int]:
    return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}


def ros_messages(
    truth: Truth,
    ts: Typestore,
    *,
    current_sign: float = -1.0,
    percent: bool = False,
    with_mode: bool = True,
    stamp: Callable[[str, int, int], int] | None = None,
) -> list[Message]:
    """The run as ROS messages of ``ts``: /battery, /odom, /imu/data, /fix and /mode.

    ``current_sign`` -1 writes the ROS convention (negative while discharging); ``percent``
    writes percentage 0-100. ``stamp(topic, index, t)`` may change a header stamp.
    """
    out: list[Message] = []

    def header(topic: str, i: int, t: int, frame: str) -> dict[str, Any]:
        st = stamp(topic, i, t) if stamp else t
        return {"stamp": _stamp(st), "frame_id": frame}

    for i, t in enumerate(truth.battery_t):
        pct = truth.soc[i] * (100 if percent else 1)
        msg = make_msg(
            ts,
            "sensor_msgs/msg/BatteryState",
            header=header("/battery", i, int(t), "base_link"),
            voltage=float(truth.voltage_v[i]),
            current=float(current_sign * truth.current_a[i]),
            percentage=float(pct),
            power_supply_status=2,
            temperature=25.0,
        )
        out.append(("/battery", "sensor_msgs/msg/BatteryState", int(t) + LATENCY_NS, msg))
    for i, t in enumerate(truth.pose_t):
        yaw = truth.yaw_rad[i]
        q = {"x": 0.0, "y": 0.0, "z": float(np.sin(yaw / 2)), "w": float(np.cos(yaw / 2))}
        pos = {"x": float(truth.x_m[i]), "y": float(truth.y_m[i]), "z": float(truth.z_m[i])}
        msg = make_msg(
            ts,
            "nav_msgs/msg/Odometry",
            header=header("/odom", i, int(t), "map"),
            child_frame_id="base_link",
            pose={"pose": {"position": pos, "orientation": q}},
            twist={"twist": {"linear": {"x": float(truth.speed_mps[i])}}},
        )
        out.append(("/odom", "nav_msgs/msg/Odometry", int(t) + LATENCY_NS, msg))
    for i, t in enumerate(truth.imu_t):
        msg = make_msg(
            ts,
            "sensor_msgs/msg/Imu",
            header=header("/imu/data", i, int(t), "imu_link"),
            orientation={"w": 1.0},
            angular_velocity={"z": float(truth.gyro_z[i])},
            linear_acceleration={"z": 9.81},
        )
        out.append(("/imu/data", "sensor_msgs/msg/Imu", int(t) + LATENCY_NS, msg))
    for i, t in enumerate(truth.fix_t):
        msg = make_msg(
            ts,
            "sensor_msgs/msg/NavSatFix",
            header=header("/fix", i, int(t), "gps"),
            status={"status": 0, "service": 1},
            latitude=float(truth.lat_deg[i]),
            longitude=float(truth.lon_deg[i]),
            altitude=400.0,
        )
        out.append(("/fix", "sensor_msgs/msg/NavSatFix", int(t) + LATENCY_NS, msg))
    if with_mode:
        for t, mode in zip(truth.mode_t, truth.modes, strict=True):
            msg = make_msg(ts, "std_msgs/msg/String", data=mode)
            out.append(("/mode", "std_msgs/msg/String", int(t) + LATENCY_NS, msg))
    out.sort(key=lambda m: m[2])
    return out


def ros1_store() -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC)


def ros2_store() -> Typestore:
    return get_typestore(Stores.LATEST)


def write_log(
    path: Path,
    fmt: str,
    messages: Sequence[Message],
    ts: Typestore,
    *,
    simulated: bool = False,
    chunk_bytes: int = 1 << 20,
) -> Path:
    """Write ``messages`` as ``fmt`` (ros1, ros2-sqlite3, ros2-mcap or mcap) at ``path``.

    ``simulated`` adds the agpipe simulator's marker of that format; ``chunk_bytes`` is the
    chunk size of ROS1 bags and bare MCAP files (rosbags' ROS2 mcap storage uses 1 MiB).
    """
    if fmt == "ros1":
        w1 = Ros1Writer(path)
        w1.chunk_threshold = chunk_bytes
        with w1:
            conns: dict[str, Any] = {}
            all_messages = list(messages)
            if simulated:
                meta = make_msg(ts, "std_msgs/msg/String", data=json.dumps({"simulated": True}))
                all_messages.insert(0, ("/agpipe/meta", "std_msgs/msg/String", T0_NS, meta))
            for topic, msgtype, t, msg in all_messages:
                if topic not in conns:
                    conns[topic] = w1.add_connection(topic, msgtype, typestore=ts)
                w1.write(conns[topic], t, ts.serialize_ros1(msg, msgtype))
        return path
    if fmt in ("ros2-sqlite3", "ros2-mcap"):
        plugin = StoragePlugin.SQLITE3 if fmt == "ros2-sqlite3" else StoragePlugin.MCAP
        with Ros2Writer(path, version=9, storage_plugin=plugin) as w2:
            if simulated:
                w2.set_custom_data("agpipe.simulated", "true")
            conns = {}
            for topic, msgtype, t, msg in messages:
                if topic not in conns:
                    conns[topic] = w2.add_connection(topic, msgtype, typestore=ts)
                w2.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))
        return path
    assert fmt == "mcap", fmt
    with path.open("wb") as fh:
        writer = McapWriter(fh, chunk_size=chunk_bytes)
        writer.start(profile="ros2", library="agpipe-tests")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, msgtype, t, msg in messages:
            if msgtype not in schemas:
                text = ts.generate_msgdef(msgtype, ros_version=2)[0]
                schemas[msgtype] = writer.register_schema(msgtype, "ros2msg", text.encode())
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "cdr", schemas[msgtype])
            data = ts.serialize_cdr(msg, msgtype)
            writer.add_message(channels[topic], log_time=t, data=bytes(data), publish_time=t)
        if simulated:
            writer.add_metadata("agpipe", {"simulated": "true"})
        writer.finish()
    return path


PX4_DEFINITIONS = {
    "px4_msgs/msg/BatteryStatus": "uint64 timestamp\nfloat32 voltage_v\nfloat32 current_a\n"
    "float32 remaining\nfloat32 temperature\n",
    "px4_msgs/msg/VehicleLocalPosition": "uint64 timestamp\nfloat32 x\nfloat32 y\nfloat32 z\n"
    "float32 vx\nfloat32 vy\nfloat32 vz\nfloat32 heading\n",
    "px4_msgs/msg/VehicleAttitude": "uint64 timestamp\nfloat32[4] q\n",
    "px4_msgs/msg/SensorCombined": "uint64 timestamp\nfloat32[3] gyro_rad\n"
    "float32[3] accelerometer_m_s2\n",
    "px4_msgs/msg/VehicleLandDetected": "uint64 timestamp\nbool landed\n",
    "px4_msgs/msg/SensorGps": "uint64 timestamp\nfloat64 latitude_deg\nfloat64 longitude_deg\n"
    "float64 altitude_ellipsoid_m\nuint8 fix_type\n",
}


def px4_store() -> Typestore:
    """The ROS2 typestore with the minimal px4_msgs above."""
    ts = get_typestore(Stores.LATEST)
    for name, text in PX4_DEFINITIONS.items():
        ts.register(get_types_from_msg(text, name))
    return ts


def px4_messages(ts: Typestore, seconds: float = 2.0) -> list[Message]:
    """A PX4-over-ROS2 hover: NED position 2 m up, heading 30 degrees east of north.

    Landed, airborne from 0.5 s, landed from 1.5 s; battery current -1 (not measured) in the
    first half, 10 A after.
    """
    out: list[Message] = []
    base = "/fmu/out/"

    def add(
        topic: str, msgtype: str, times: Iterable[int], build: Callable[[int], dict[str, Any]]
    ) -> None:
        for i, t in enumerate(times):
            msg = make_msg(ts, f"px4_msgs/msg/{msgtype}", timestamp=1000 + i, **build(i))
            out.append((base + topic, f"px4_msgs/msg/{msgtype}", int(t), msg))

    bt = _times(10, seconds)
    add(
        "battery_status",
        "BatteryStatus",
        bt,
        lambda i: {
            "voltage_v": 16.0,
            "current_a": -1.0 if i < bt.size // 2 else 10.0,
            "remaining": 0.8,
        },
    )
    yaw_ned = np.pi / 6  # 30 degrees east of north: ENU yaw 60 degrees
    q = [np.cos(yaw_ned / 2), 0.0, 0.0, np.sin(yaw_ned / 2)]
    add(
        "vehicle_local_position",
        "VehicleLocalPosition",
        _times(50, seconds),
        lambda i: {
            "x": 1.0,
            "y": 2.0,
            "z": -2.0,
            "vx": 0.5,
            "vy": 0.0,
            "vz": -0.1,
            "heading": yaw_ned,
        },
    )
    add("vehicle_attitude", "VehicleAttitude", _times(50, seconds), lambda i: {"q": q})
    add(
        "sensor_combined",
        "SensorCombined",
        _times(100, seconds),
        lambda i: {
            "gyro_rad": [0.1, 0.2, 0.3],
            "accelerometer_m_s2": [0.0, 0.0, -9.81],
        },
    )
    lt = np.array([T0_NS, T0_NS + 500_000_000, T0_NS + 1_500_000_000], dtype=np.int64)
    landed = [True, False, True]
    add("vehicle_land_detected", "VehicleLandDetected", lt, lambda i: {"landed": landed[i]})
    add(
        "sensor_gps",
        "SensorGps",
        _times(5, seconds),
        lambda i: {
            "latitude_deg": 47.0,
            "longitude_deg": 8.0,
            "altitude_ellipsoid_m": 500.0,
            "fix_type": 3,
        },
    )
    out.sort(key=lambda m: m[2])
    return out
