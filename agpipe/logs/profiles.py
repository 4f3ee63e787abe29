"""Topic profiles: what a log calls its topics, and where each canonical value lives in them.

A :class:`Profile` is a set of slots. A slot names one kind of topic (``battery``, ``pose``, the
PX4 ``attitude``...), the message types it accepts, its preferred topic names, the field paths
of each input value and the conventions the values follow. Three profiles are built in:

- ``ros``: ``sensor_msgs/msg/BatteryState``, ``nav_msgs/msg/Odometry``, ``sensor_msgs/msg/Imu``,
  ``sensor_msgs/msg/NavSatFix`` and a ``std_msgs/msg/String`` mode topic (drive/fly/transition);
- ``px4-ros2``: ``px4_msgs`` under ``/fmu/out`` (NED local frame, FRD body, log-time stamps);
- ``ulog``: the same PX4 messages as logged in a ``.ulg`` file, read with pyulog;
- ``ardupilot``: ArduPilot DataFlash (``.bin``) and MAVLink telemetry (``.tlog``) messages, by
  name (``BAT``/``CURR``, ``EKF1``/``NKF1``/``XKF1``, ``ATT``, ``IMU``, ``GPS``, ``EV``;
  ``SYS_STATUS``, ``LOCAL_POSITION_NED``, ``ATTITUDE``, ``GPS_RAW_INT``...), read with pymavlink;
- ``table``: CSV or Parquet telemetry, one row per sample, one column per value (canonical
  column names by default; a profile file maps a data set's own names, see
  :mod:`agpipe.logs.tables`).

User profiles (TOML, see :mod:`agpipe.logs.profile_file` and ``docs/ingest.md``) start from one of
these and override topics, types, field paths and conventions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any, NamedTuple

from agpipe.errors import ConfigError
from agpipe.logs.formats import LogFormat
from agpipe.logs.table_spec import TableSpec
from agpipe.logs.topics import (
    ACCELERATION,
    ANGULAR_RATE,
    ATTITUDE,
    POSITION,
    VELOCITY,
    FieldSource,
    TopicInfo,
    TopicRequest,
)
from agpipe.types import Mode

__all__ = [
    "BUILTIN_PROFILES",
    "POSITION_UNITS",
    "STREAMS",
    "Family",
    "Profile",
    "Selection",
    "SlotOptions",
    "SlotSpec",
    "builtin_profile",
    "detect_profile",
    "select_topics",
    "with_slots",
]

STREAMS = ("battery", "pose", "imu", "gnss", "wind", "mode")
"""The canonical streams, in the order tables are written and reported."""

POSITION_UNITS = ("auto", "metres", "lonlat")
"""How a pose slot's x_m, y_m, z_m are to be read: ``auto`` (metres unless the values are
degrees, see :mod:`agpipe.logs.geodetic`), ``metres``, or ``lonlat`` (longitude and latitude
in degrees, altitude in metres)."""


class Family(StrEnum):
    """How a profile's slots are combined into streams (ROS messages or PX4 uORB topics)."""

    ROS = "ros"
    PX4 = "px4"
    ARDUPILOT = "ardupilot"
    TABLE = "table"


@dataclass(frozen=True)
class SlotOptions:
    """Conventions of one slot's values.

    ``current_sign``: ``auto`` (decide from the data), ``discharge_positive`` or
    ``discharge_negative`` (the sign the topic uses while discharging). ``soc_scale``: ``auto``,
    ``fraction`` (0-1) or ``percent`` (0-100). ``unmeasured``: a value the driver sends for "not
    measured" in current and SOC (PX4: -1), or ``None``. ``frame``: ``enu`` or ``ned`` for
    positions and velocities, ``flu`` or ``frd`` for IMU axes. ``velocity_frame``: ``body``
    (ROS Odometry twist, in the child frame) or ``world`` (in the pose frame). ``modes``: extra
    labels of a mode topic, label -> drive | fly | transition. ``position``: the unit of a pose
    slot's positions, one of :data:`POSITION_UNITS`. ``direction``: what a wind direction
    (degrees) is, as written to the notes (the values are kept as logged).
    """

    current_sign: str = "auto"
    soc_scale: str = "auto"
    unmeasured: float | None = None
    frame: str = "enu"
    velocity_frame: str = "world"
    modes: Mapping[str, str] = field(default_factory=dict)
    position: str = "auto"
    direction: str = "unknown"


OPTION_CHOICES: dict[str, tuple[str, ...]] = {
    "current_sign": ("auto", "discharge_positive", "discharge_negative"),
    "soc_scale": ("auto", "fraction", "percent"),
    "frame": ("enu", "ned", "flu", "frd"),  # enu/ned for pose, flu/frd for imu
    "velocity_frame": ("body", "world"),
    "position": POSITION_UNITS,
    # wind: where the direction points (from/to, clockwise from north or from the body's x axis)
    "direction": ("unknown", "from_north", "to_north", "from_body", "to_body"),
}

MODE_LABELS = tuple(m.value for m in Mode)  # what a mode topic label maps to


@dataclass(frozen=True)
class SlotSpec:
    """One kind of topic a profile reads.

    ``msgtypes`` are the accepted message types, best first (empty: any type, for a slot whose
    topic the user named); ``topics`` the preferred topic names, best first; ``exact`` makes
    only those names match; ``by_name`` makes a topic match only when its name is one of
    ``topics`` or ends in ``/<slot name>`` (for generic types such as ``std_msgs/msg/String``).
    ``values``/``texts`` map input names to field paths (see :class:`TopicRequest`), ``stamp``
    is the header stamp path (``None``: log time only).
    """

    name: str
    stream: str
    msgtypes: tuple[str, ...]
    topics: tuple[str, ...]
    values: Mapping[str, tuple[FieldSource, ...]]
    texts: Mapping[str, tuple[FieldSource, ...]] = field(default_factory=dict)
    stamp: str | None = None
    exact: bool = False
    by_name: bool = False
    options: SlotOptions = SlotOptions()

    def request(self, topic: TopicInfo) -> TopicRequest:
        """The read request of this slot for ``topic``."""
        return TopicRequest(
            self.name, topic.topic, topic.msgtype, self.values, self.texts, self.stamp
        )


@dataclass(frozen=True)
class Profile:
    """A named set of slots for the log formats in ``reads``; ``table`` profiles (with a
    :class:`~agpipe.logs.table_spec.TableSpec`) read CSV and Parquet telemetry.

    ``time`` is the time-stamp policy: ``auto`` (header stamps where set and within
    ``max_stamp_skew_s`` of the log time, else log time), ``header`` (header stamps only; a
    message without one is dropped) or ``log``.
    """

    name: str
    family: Family
    reads: tuple[LogFormat, ...]
    slots: tuple[SlotSpec, ...]
    time: str = "auto"
    max_stamp_skew_s: float = 3600.0
    source: str = ""
    table: TableSpec | None = None

    @property
    def ulog(self) -> bool:
        """True for the profile of PX4 ULog files."""
        return self.reads == (LogFormat.ULOG,)

    @property
    def by_message_name(self) -> bool:
        """True for profiles of logs whose topics are message names, not typed topics (ULog,
        DataFlash, tlog): a slot is matched by name only and has no type or stamp to set."""
        return not any(f.is_bag for f in self.reads)

    def slot(self, name: str) -> SlotSpec | None:
        """The slot called ``name``, if the profile has it."""
        return next((s for s in self.slots if s.name == name), None)


_BAG_FORMATS = tuple(f for f in LogFormat if f.is_bag)
_TABLE_FORMATS = (LogFormat.CSV, LogFormat.PARQUET)


def _f(*paths: str | tuple[str, float]) -> tuple[FieldSource, ...]:
    return tuple(FieldSource(p) if isinstance(p, str) else FieldSource(*p) for p in paths)


def _xyz(
    prefix: str, names: Sequence[str], alt: str | None = None
) -> dict[str, tuple[FieldSource, ...]]:
    out: dict[str, tuple[FieldSource, ...]] = {}
    for axis, name in zip("xyz", names, strict=True):
        out[name] = _f(f"{prefix}.{axis}", *([f"{alt}.{axis}"] if alt else []))
    return out


def _stamped(
    name: str,
    msgtypes: tuple[str, ...],
    topics: tuple[str, ...],
    values: Mapping[str, tuple[FieldSource, ...]],
    *,
    frame: bool = False,
    options: SlotOptions = SlotOptions(),
) -> SlotSpec:
    """A slot of ROS messages with a ``std_msgs/Header``: its stamp times them, and with
    ``frame`` its ``frame_id`` is the table's frame."""
    texts = {"frame_id": _f("header.frame_id")} if frame else {}
    return SlotSpec(
        name, name, msgtypes, topics, values, texts=texts, stamp="header.stamp", options=options
    )


def _ros_profile() -> Profile:
    quat = {f"q{a}": _f(f"pose.pose.orientation.{a}", f"pose.orientation.{a}") for a in "xyzw"}
    slots = (
        _stamped(
            "battery",
            ("sensor_msgs/msg/BatteryState",),
            ("/battery", "/battery_state", "/battery/state", "/bms/state"),
            {
                "voltage_v": _f("voltage"),
                "current_a": _f("current"),
                "soc": _f("percentage"),
                "status": _f("power_supply_status"),
                "temperature_c": _f("temperature"),
            },
        ),
        _stamped(
            "pose",
            (
                "nav_msgs/msg/Odometry",
                "geometry_msgs/msg/PoseWithCovarianceStamped",
                "geometry_msgs/msg/PoseStamped",
            ),
            ("/odom", "/odometry/filtered", "/odometry", "/pose"),
            {
                **_xyz("pose.pose.position", POSITION, "pose.position"),
                **quat,
                **_xyz("twist.twist.linear", VELOCITY),
            },
            frame=True,
            options=SlotOptions(velocity_frame="body"),
        ),
        _stamped(
            "imu",
            ("sensor_msgs/msg/Imu",),
            ("/imu/data", "/imu", "/imu/data_raw"),
            {
                **_xyz("angular_velocity", ANGULAR_RATE),
                **_xyz("linear_acceleration", ACCELERATION),
                **{f"q{a}": _f(f"orientation.{a}") for a in "xyzw"},
                "orientation_cov0": _f("orientation_covariance[0]"),
            },
            frame=True,
            options=SlotOptions(frame="flu"),
        ),
        _stamped(
            "gnss",
            ("sensor_msgs/msg/NavSatFix",),
            ("/fix", "/gps/fix", "/gnss/fix", "/navsat/fix", "/gps"),
            {
                "lat_deg": _f("latitude"),
                "lon_deg": _f("longitude"),
                "alt_m": _f("altitude"),
                "status": _f("status.status"),
            },
        ),
        SlotSpec(
            "mode",
            "mode",
            ("std_msgs/msg/String",),
            ("/mode", "/robot/mode", "/agpipe/mode"),
            {},
            texts={"mode": _f("data")},
            by_name=True,
        ),
        # Anemometers have no standard message (the CMU M100's anemometer/Anemometer: speed,
        # angle): any type on these topic names, read by field name, log time.
        SlotSpec(
            "wind",
            "wind",
            (),
            ("/anemometer", "/wind"),
            {"speed_mps": _f("speed"), "direction_deg": _f("angle", "direction")},
        ),
    )
    return Profile("ros", Family.ROS, _BAG_FORMATS, slots)


def _px4_profile(ulog: bool) -> Profile:
    def names(uorb: str, *more: str) -> tuple[str, ...]:
        return (uorb, *more) if ulog else tuple(f"/fmu/out/{x}" for x in (uorb, *more))

    def types(*msgs: str) -> tuple[str, ...]:
        return () if ulog else tuple(f"px4_msgs/msg/{m}" for m in msgs)

    slots = (
        SlotSpec(
            "battery",
            "battery",
            types("BatteryStatus"),
            names("battery_status"),
            {
                "voltage_v": _f("voltage_v"),
                "current_a": _f("current_a"),
                "soc": _f("remaining"),
                "temperature_c": _f("temperature"),
            },
            options=SlotOptions(
                current_sign="discharge_positive", soc_scale="fraction", unmeasured=-1.0
            ),
        ),
        SlotSpec(
            "pose",
            "pose",
            types("VehicleLocalPosition"),
            names("vehicle_local_position", "vehicle_local_position_v1"),
            {
                **{name: _f(axis) for name, axis in zip(POSITION, "xyz", strict=True)},
                **{name: _f(f"v{axis}") for name, axis in zip(VELOCITY, "xyz", strict=True)},
                "yaw_rad": _f("heading"),
            },
            options=SlotOptions(frame="ned"),
        ),
        SlotSpec(
            "attitude",
            "pose",
            types("VehicleAttitude"),
            names("vehicle_attitude"),
            {"qw": _f("q[0]"), "qx": _f("q[1]"), "qy": _f("q[2]"), "qz": _f("q[3]")},
            options=SlotOptions(frame="ned"),
        ),
        SlotSpec(
            "imu",
            "imu",
            types("SensorCombined"),
            names("sensor_combined"),
            {
                **{name: _f(f"gyro_rad[{i}]") for i, name in enumerate(ANGULAR_RATE)},
                **{name: _f(f"accelerometer_m_s2[{i}]") for i, name in enumerate(ACCELERATION)},
            },
            options=SlotOptions(frame="frd"),
        ),
        SlotSpec(
            "gnss",
            "gnss",
            types("SensorGps", "VehicleGpsPosition"),
            names("vehicle_gps_position", "sensor_gps"),
            {
                "lat_deg": _f("latitude_deg", ("lat", 1e-7)),
                "lon_deg": _f("longitude_deg", ("lon", 1e-7)),
                "alt_m": _f(
                    "altitude_ellipsoid_m", ("alt_ellipsoid", 1e-3), "altitude_msl_m", ("alt", 1e-3)
                ),
                "fix_type": _f("fix_type"),
            },
        ),
        SlotSpec(
            "land_detected",
            "mode",
            types("VehicleLandDetected"),
            names("vehicle_land_detected"),
            {"landed": _f("landed")},
        ),
        SlotSpec(
            "vehicle_status",
            "mode",
            types("VehicleStatus"),
            names("vehicle_status", "vehicle_status_v1"),
            {"arming_state": _f("arming_state"), "nav_state": _f("nav_state")},
        ),
    )
    reads = (LogFormat.ULOG,) if ulog else _BAG_FORMATS
    return Profile("ulog" if ulog else "px4-ros2", Family.PX4, reads, slots)


def _table_profile() -> Profile:
    """Telemetry tables with agpipe's own column names (a profile file maps others)."""

    def own(*names: str) -> dict[str, tuple[FieldSource, ...]]:
        return {n: _f(n) for n in names}

    quat = ("qx", "qy", "qz", "qw")

    def slot(name: str, values: dict[str, tuple[FieldSource, ...]], **kw: Any) -> SlotSpec:
        return SlotSpec(name, name, (f"table/{name}",), (), values, **kw)

    slots = (
        slot("battery", own("voltage_v", "current_a", "soc", "temperature_c")),
        slot(
            "pose",
            own(*POSITION, *quat, *ATTITUDE, *VELOCITY),
            texts={"frame_id": _f("frame")},
        ),
        slot(
            "imu",
            own(*ANGULAR_RATE, *ACCELERATION, *quat, *ATTITUDE),
            texts={"frame_id": _f("frame")},
            options=SlotOptions(frame="flu"),
        ),
        slot("gnss", own("lat_deg", "lon_deg", "alt_m", "status")),
        slot("wind", own("speed_mps", "direction_deg")),
        slot("mode", {}, texts={"mode": _f("mode")}),
    )
    return Profile("table", Family.TABLE, _TABLE_FORMATS, slots, time="log", table=TableSpec())


def _ardupilot_profile() -> Profile:
    """DataFlash and MAVLink message names, DataFlash fields first. Units come from the log
    (FMTU, the MAVLink definitions, or the documented units of old firmware), so no scales."""
    axes = tuple(zip(POSITION, ("PN", "PE", "PD"), "xyz", strict=True))
    speeds = tuple(zip(VELOCITY, ("VN", "VE", "VD"), ("vx", "vy", "vz"), strict=True))
    euler = {"roll_rad": _f("Roll", "roll"), "pitch_rad": _f("Pitch", "pitch")}
    euler["yaw_rad"] = _f("Yaw", "yaw")
    named = SlotOptions(current_sign="discharge_positive", soc_scale="percent")
    slots = (
        SlotSpec(
            "battery",
            "battery",
            (),
            ("BAT", "BATT", "CURR", "SYS_STATUS", "BATTERY_STATUS"),
            {
                "voltage_v": _f("Volt", "voltage_battery", "voltages"),
                "current_a": _f("Curr", "current_battery"),
                "soc": _f("RemPct", "battery_remaining"),
                "temperature_c": _f("Temp", "temperature"),
            },
            options=named,
        ),
        SlotSpec(
            "pose",
            "pose",
            (),
            ("XKF1", "NKF1", "EKF1", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
            {
                **{name: _f(df, mav) for name, df, mav in axes[:2]},
                "z_m": _f("PD", "z", ("relative_alt", -1.0)),  # relative_alt is up, not down
                **{name: _f(df, mav) for name, df, mav in speeds},
                **euler,
            },
            options=SlotOptions(frame="ned"),
        ),
        SlotSpec(
            "attitude", "pose", (), ("ATT", "ATTITUDE"), euler, options=SlotOptions(frame="ned")
        ),
        SlotSpec(
            "imu",
            "imu",
            (),
            ("IMU", "HIGHRES_IMU", "SCALED_IMU", "RAW_IMU"),
            {
                **{
                    n: _f(f"Gyr{a.upper()}", f"{a}gyro")
                    for n, a in zip(ANGULAR_RATE, "xyz", strict=True)
                },
                **{
                    n: _f(f"Acc{a.upper()}", f"{a}acc")
                    for n, a in zip(ACCELERATION, "xyz", strict=True)
                },
            },
            options=SlotOptions(frame="frd"),
        ),
        SlotSpec(
            "gnss",
            "gnss",
            (),
            ("GPS", "GPS_RAW_INT", "GLOBAL_POSITION_INT"),
            {
                "lat_deg": _f("Lat", "lat"),
                "lon_deg": _f("Lng", "lon"),
                "alt_m": _f("Alt", "alt"),
                "fix_type": _f("Status", "fix_type"),  # both use MAVLink's GPS_FIX_TYPE codes
            },
        ),
        # the readers derive landed and armed (1/0, NaN: not said) from the log's own codes
        SlotSpec(
            "land_detected", "mode", (), ("EV", "EXTENDED_SYS_STATE"), {"landed": _f("landed")}
        ),
        SlotSpec("vehicle_status", "mode", (), ("HEARTBEAT",), {"armed": _f("armed")}),
    )
    return Profile("ardupilot", Family.ARDUPILOT, (LogFormat.DATAFLASH, LogFormat.TLOG), slots)


BUILTIN_PROFILES: Mapping[str, Profile] = {
    p.name: p
    for p in (
        _ros_profile(),
        _px4_profile(False),
        _px4_profile(True),
        _ardupilot_profile(),
        _table_profile(),
    )
}


def builtin_profile(name: str) -> Profile:
    """The built-in profile ``name`` (``ros``, ``px4-ros2``, ``ulog``, ``ardupilot`` or
    ``table``)."""
    try:
        return BUILTIN_PROFILES[name]
    except KeyError:
        valid = ", ".join(BUILTIN_PROFILES)
        raise ConfigError(f"unknown profile {name!r} (built in: {valid}, or a TOML file)") from None


class Selection(NamedTuple):
    """The topic chosen for each slot, and what the choice was based on."""

    chosen: dict[str, TopicInfo]
    notes: list[str]
    unused: list[TopicInfo]


def _matches(slot: SlotSpec, topic: TopicInfo) -> bool:
    if slot.msgtypes and topic.msgtype not in slot.msgtypes:
        return False
    if slot.exact or not slot.msgtypes:
        return topic.topic in slot.topics
    if slot.by_name:
        return topic.topic in slot.topics or topic.topic.endswith(f"/{slot.name}")
    return True


def select_topics(profile: Profile, topics: Sequence[TopicInfo]) -> Selection:
    """Pick one topic per slot of ``profile`` among ``topics``.

    Ranking: a preferred name first (in the profile's order), then the preferred message
    type, then the topic with most messages. When several topics match, a note names them and
    says which was chosen and why.
    """
    chosen: dict[str, TopicInfo] = {}
    notes: list[str] = []
    for slot in profile.slots:
        candidates = [t for t in topics if _matches(slot, t) and t not in chosen.values()]
        if not candidates:
            continue

        def rank(t: TopicInfo, slot: SlotSpec = slot) -> tuple[int, int, int, str]:
            name = slot.topics.index(t.topic) if t.topic in slot.topics else len(slot.topics)
            kind = slot.msgtypes.index(t.msgtype) if t.msgtype in slot.msgtypes else 0
            return (name, kind, -t.messages, t.topic)

        candidates.sort(key=rank)
        best = candidates[0]
        chosen[slot.name] = best
        if len(candidates) > 1:
            why = "preferred name" if best.topic in slot.topics else "most messages"
            others = ", ".join(t.topic for t in candidates[1:])
            notes.append(f"{slot.name}: chose {best.topic} ({why}) over {others}")
    used = {t.topic for t in chosen.values()}
    unused = [t for t in topics if t.topic not in used]
    return Selection(chosen, notes, unused)


def detect_profile(fmt: LogFormat, topics: Sequence[TopicInfo]) -> Profile:
    """The built-in profile that fits a log of format ``fmt``: ``ulog`` for ULog, ``ardupilot``
    for DataFlash and tlog, else ``ros`` or ``px4-ros2``.

    For bags, the profile whose slots match more topics wins (``ros`` on a tie).
    """
    if not fmt.is_bag:
        return next(p for p in BUILTIN_PROFILES.values() if fmt in p.reads)
    ros, px4 = BUILTIN_PROFILES["ros"], BUILTIN_PROFILES["px4-ros2"]
    n_ros = len(select_topics(ros, topics).chosen)
    n_px4 = len(select_topics(px4, topics).chosen)
    return px4 if n_px4 > n_ros else ros


def with_slots(profile: Profile, slots: Sequence[SlotSpec], **changes: object) -> Profile:
    """A copy of ``profile`` with other slots (and other top-level fields)."""
    return replace(profile, slots=tuple(slots), **changes)  # type: ignore[arg-type]
