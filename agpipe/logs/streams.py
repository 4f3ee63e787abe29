"""Canonical stream tables (battery, pose, imu, gnss, wind, mode) from the raw topics of a profile.

Each builder takes the :class:`RawTopic` of its slots, picks the time of every message, sorts
and de-duplicates, applies the slot's conventions, and returns the columns in the order of
``schemas/<stream>.json`` with notes saying what it did. World frames come out ENU (x east,
y north, z up) and body frames FLU (x forward, y left, z up), as in ROS REP 103.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from agpipe.energy.measured import battery_power_w
from agpipe.logs.conventions import (
    choose_time,
    interp_angle,
    ned_to_enu_attitude,
    normalise_current,
    normalise_soc,
    order_by_time,
    quat_to_euler,
    rotate_by_quat,
)
from agpipe.logs.geodetic import lonlat_to_utm, position_units
from agpipe.logs.modes import (
    ModeInference,
    ModeTrace,
    mode_from_armed,
    mode_from_labels,
    mode_from_landed,
    mode_from_motion,
    off_the_ground,
    still_rotors,
)
from agpipe.logs.profiles import STREAMS, Profile
from agpipe.logs.topics import (
    ACCELERATION,
    ANGULAR_RATE,
    ATTITUDE,
    POSITION,
    VELOCITY,
    FloatArray,
    Int64Array,
    RawTopic,
)

__all__ = ["StreamTable", "build_streams"]

_MAX_PLAUSIBLE_V = 250.0  # a 60S pack is 250 V full; beyond it a voltage is mV, not V
_MAX_PLAUSIBLE_A = 2000.0
# PX4 GPS fix_type -> sensor_msgs/NavSatStatus status (-1 none, 0 fix, 1 SBAS/DGPS, 2 RTK)
_PX4_FIX = np.array([-1, -1, 0, 0, 1, 2, 2, 2, 2], dtype=np.int8)
_PX4_ARMED = 2  # vehicle_status ARMING_STATE_ARMED


class StreamTable(NamedTuple):
    """The columns of one canonical table, the topics it came from, and what was done."""

    stream: str
    columns: dict[str, Any]
    topics: tuple[str, ...]
    time_source: str
    notes: list[str]
    warnings: list[str]
    inferred: bool = False
    notice: str = ""  # a conversion worth the terminal line (also in notes)

    def __len__(self) -> int:
        return len(self.columns["t_ns"])


class _Timed(NamedTuple):
    raw: RawTopic
    t_ns: Int64Array
    rows: npt.NDArray[np.intp]
    note: str
    warnings: list[str]

    def value(self, name: str) -> FloatArray:
        return self.raw.values[name][self.rows]

    def has(self, name: str) -> bool:
        return bool(self.raw.resolved.get(name))

    def text(self, name: str, default: str) -> list[str]:
        values = self.raw.texts.get(name, ())
        if not self.raw.resolved.get(name) or not values:
            return [default] * self.rows.size
        return [values[i] or default for i in self.rows]


def _timed(raw: RawTopic, profile: Profile, stream: str) -> _Timed:
    skew_ns = int(profile.max_stamp_skew_s * 1e9)
    t, note = choose_time(raw.log_ns, raw.stamp_ns, profile.time, skew_ns, raw.clock)
    order = order_by_time(t)
    return _Timed(raw, t[order.rows], order.rows, note, order.warnings(f"{stream} ({raw.topic})"))


def _battery(b: _Timed, profile: Profile) -> StreamTable:
    slot = profile.slot("battery")
    assert slot is not None
    opts = slot.options
    notes: list[str] = []
    voltage = b.value("voltage_v")
    if not b.has("voltage_v"):
        notes.append(f"{b.raw.msgtype} has no voltage field: voltage_v is NaN")
    elif voltage.size and not np.isfinite(voltage).any():
        notes.append("voltage not reported (NaN) throughout")
    status = b.value("status") if b.has("status") else None
    current, more = normalise_current(
        b.value("current_a"), opts.current_sign, status, opts.unmeasured
    )
    notes += more
    soc, more = normalise_soc(b.value("soc"), opts.soc_scale, opts.unmeasured)
    notes += more
    columns = {
        "t_ns": b.t_ns,
        "voltage_v": voltage,
        "current_a": current,
        "soc": soc,
        "power_w": battery_power_w(voltage, current),
        "temperature_c": b.value("temperature_c"),
    }
    notes = [f"battery: {n}" for n in notes]
    warnings = [*b.warnings, *_implausible_units(b.raw.topic, voltage, current)]
    return StreamTable("battery", columns, (b.raw.topic,), b.note, notes, warnings)


def _implausible_units(topic: str, voltage: FloatArray, current: FloatArray) -> list[str]:
    """A warning per battery value whose median no robot battery has (a unit off by 1000)."""
    out = []
    for name, values, limit, unit in (
        ("voltage", voltage, _MAX_PLAUSIBLE_V, "V"),
        ("current", current, _MAX_PLAUSIBLE_A, "A"),
    ):
        finite = np.abs(values[np.isfinite(values)])
        if finite.size and float(np.median(finite)) > limit:
            out.append(
                f"battery ({topic}): median {name} {float(np.median(finite)):.6g} {unit} is "
                f"beyond any robot battery: is it in milli{'volts' if unit == 'V' else 'amperes'}"
                " (a scale of 0.001 in the profile)?"
            )
    return out


def _orientation(t: _Timed) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """Roll, pitch, yaw of a topic in its own frames: from its quaternion, else from its Euler
    angles (ArduPilot logs Euler angles), ``None`` when it has neither."""
    if all(t.has(f"q{a}") for a in "wxyz"):
        return quat_to_euler(*(t.value(f"q{a}") for a in "wxyz"))
    if all(t.has(name) for name in ATTITUDE):
        r, p, y = (t.value(name) for name in ATTITUDE)
        return r, p, y
    return None


def _attitude(
    own: _Timed, other: _Timed | None, ned: bool, other_ned: bool
) -> tuple[tuple[FloatArray, FloatArray, FloatArray], str]:
    """Roll, pitch, yaw (ENU/FLU) at ``own``'s times: from its quaternion or Euler angles,
    else from the attitude topic ``other`` interpolated, else from its yaw alone."""
    nan = np.full(own.t_ns.shape, np.nan)
    if (rpy := _orientation(own)) is not None:
        what = "orientation" if own.has("qw") else "roll, pitch, yaw"
        return (ned_to_enu_attitude(*rpy) if ned else rpy), f"{what} from the same messages"
    if other is not None and (rpy := _orientation(other)) is not None:
        r, p, y = rpy
        if other_ned:
            r, p, y = ned_to_enu_attitude(r, p, y)
        out = (
            interp_angle(other.t_ns, r, own.t_ns, False),
            interp_angle(other.t_ns, p, own.t_ns, False),
            interp_angle(other.t_ns, y, own.t_ns, True),
        )
        return out, f"orientation interpolated from {other.raw.topic}"
    if own.has("yaw_rad"):
        yaw = own.value("yaw_rad")
        if ned:
            yaw = ned_to_enu_attitude(nan, nan, yaw)[2]
        return (nan, nan, yaw), "yaw from the heading, no roll or pitch"
    return (nan, nan.copy(), nan.copy()), "no orientation"


def _oriented(
    stream: str,
    own: _Timed,
    att: _Timed | None,
    columns: dict[str, Any],
    rpy: tuple[FloatArray, FloatArray, FloatArray],
    frame: Any,
    how: str,
    notes: list[str],
) -> StreamTable:
    """The table of a stream with an attitude: ``t_ns``, ``columns``, roll/pitch/yaw and the
    frame; the attitude topic is one of its sources when its orientation was interpolated
    from there (``how`` says so, see :func:`_attitude`)."""
    attitude = dict(zip(ATTITUDE, rpy, strict=True))
    table = {"t_ns": own.t_ns, **columns, **attitude, "frame": frame}
    topics = (own.raw.topic,) + ((att.raw.topic,) if att is not None and "interp" in how else ())
    return StreamTable(
        stream, table, topics, own.note, [f"{stream}: {n}" for n in notes], own.warnings
    )


def _pose(p: _Timed, att: _Timed | None, profile: Profile) -> StreamTable:
    slot = profile.slot("pose")
    att_slot = profile.slot("attitude")
    assert slot is not None
    ned = slot.options.frame == "ned"
    notes: list[str] = []
    x, y, z = (p.value(k) for k in POSITION)
    v = tuple(p.value(k) for k in VELOCITY)
    if slot.options.velocity_frame == "body" and all(p.has(f"q{a}") for a in "wxyz"):
        q = (p.value("qw"), p.value("qx"), p.value("qy"), p.value("qz"))
        v = rotate_by_quat(q, (v[0], v[1], v[2]))
        notes.append("velocities rotated from the child (body) frame into the pose frame")
    rpy, how = _attitude(p, att, ned, att_slot is not None and att_slot.options.frame == "ned")
    notes.append(how)
    frame = p.text("frame_id", "local")
    verdict = position_units(p.t_ns, x, y, v[0], v[1], slot.options.position)
    warnings: list[str] = [verdict.warning] if verdict.warning else []
    notice = ""
    if verdict.degrees:
        x, y, crs = lonlat_to_utm(x, y)
        frame = [crs] * len(frame)
        notice = f"positions were lon/lat degrees ({verdict.note}): converted to UTM metres, {crs}"
        notes.append(notice)
    elif ned:
        x, y, z = y, x, -z
        v = (v[1], v[0], -v[2])
        frame = [f"{f}_enu" for f in frame]
        notes.append("positions and velocities converted from NED to ENU")
    columns = {
        **dict(zip(POSITION, (x, y, z), strict=True)),
        **dict(zip(VELOCITY, v, strict=True)),
    }
    t = _oriented("pose", p, att, columns, rpy, frame, how, notes)
    # not NamedTuple._replace: StreamTable's __len__ counts rows, which _replace relies on
    return StreamTable(
        t.stream,
        t.columns,
        t.topics,
        t.time_source,
        t.notes,
        [*t.warnings, *warnings],
        t.inferred,
        notice,
    )


def _imu(m: _Timed, att: _Timed | None, profile: Profile) -> StreamTable:
    slot = profile.slot("imu")
    att_slot = profile.slot("attitude")
    assert slot is not None
    notes: list[str] = []
    w = [m.value(k) for k in ANGULAR_RATE]
    acc = [m.value(k) for k in ACCELERATION]
    frame = m.text("frame_id", "body")
    if slot.options.frame == "frd":
        w = [w[0], -w[1], -w[2]]
        acc = [acc[0], -acc[1], -acc[2]]
        frame = [f"{f}_flu" for f in frame]
        notes.append("axes converted from FRD to FLU")
    rpy, how = _attitude(m, att, False, att_slot is not None and att_slot.options.frame == "ned")
    if m.has("orientation_cov0") and "same" in how:
        absent = m.value("orientation_cov0") == -1  # sensor_msgs/Imu: no orientation estimate
        if absent.any():
            rpy = tuple(np.where(absent, np.nan, a) for a in rpy)  # type: ignore[assignment]
            notes.append(f"{int(absent.sum())} samples flag no orientation (covariance -1): NaN")
    notes.append(how)
    columns = {
        **dict(zip(ANGULAR_RATE, w, strict=True)),
        **dict(zip(ACCELERATION, acc, strict=True)),
    }
    return _oriented("imu", m, att, columns, rpy, frame, how, notes)


def _gnss(g: _Timed) -> StreamTable:
    notes: list[str] = []
    if g.has("fix_type"):
        fix = np.nan_to_num(g.value("fix_type"), nan=0).astype(np.int64).clip(0, _PX4_FIX.size - 1)
        status = _PX4_FIX[fix]
        notes.append("status from PX4 fix_type (<2 no fix, 2-3 fix, 4 DGPS, 5+ RTK)")
    elif g.has("status"):
        status = np.nan_to_num(g.value("status"), nan=-1).clip(-1, 2).astype(np.int8)
    else:
        status = np.zeros(g.t_ns.shape, dtype=np.int8)
        notes.append("no fix status field: every sample taken as a fix")
    lat, lon, alt = g.value("lat_deg"), g.value("lon_deg"), g.value("alt_m")
    nofix = status < 0
    if nofix.any():
        lat, lon, alt = (np.where(nofix, np.nan, a) for a in (lat, lon, alt))
        notes.append(f"{int(nofix.sum())} samples without a fix: lat/lon/alt NaN")
    columns = {"t_ns": g.t_ns, "lat_deg": lat, "lon_deg": lon, "alt_m": alt, "status": status}
    return StreamTable(
        "gnss", columns, (g.raw.topic,), g.note, [f"gnss: {n}" for n in notes], g.warnings
    )


def _wind(w: _Timed, profile: Profile) -> StreamTable:
    slot = profile.slot("wind")
    direction = slot.options.direction if slot is not None else "unknown"
    speed = w.value("speed_mps")
    notes = [f"wind: direction_deg as logged (direction convention: {direction})"]
    negative = speed < 0
    if negative.any():
        notes.append(f"wind: {int(negative.sum())} negative speeds kept as logged")
    columns = {"t_ns": w.t_ns, "speed_mps": speed, "direction_deg": w.value("direction_deg")}
    return StreamTable("wind", columns, (w.raw.topic,), w.note, notes, w.warnings)


def _says(t: _Timed, name: str) -> bool:
    """True when topic ``t`` has a finite ``name`` value in some message."""
    return len(t.rows) > 0 and t.has(name) and bool(np.isfinite(t.value(name)).any())


def _from_motion(
    pose: StreamTable, imu: StreamTable | None, params: ModeInference
) -> tuple[ModeTrace, int | None]:
    """The motion rule's trace, and the first pose time at which the IMU said the rotors were
    still (``None``: never, or no usable IMU)."""
    t = pose.columns["t_ns"]
    if imu is not None and len(imu):
        accel = np.sqrt(
            sum(np.asarray(imu.columns[k], dtype=np.float64) ** 2 for k in ACCELERATION)
        )
        still, imu_note = still_rotors(t, imu.columns["t_ns"], accel, params)
    else:
        still, imu_note = np.zeros(t.shape, dtype=bool), "no IMU"
    trace = mode_from_motion(
        t, pose.columns["z_m"], pose.columns["vz_mps"], still, params, imu_note
    )
    return trace, (int(t[still][0]) if still.any() else None)


def _mode(
    timed: Mapping[str, _Timed],
    pose: StreamTable | None,
    imu: StreamTable | None,
    profile: Profile,
    inference: ModeInference,
) -> StreamTable | None:
    warnings: list[str] = []
    source: _Timed | None = None
    trace: ModeTrace | None = None
    if (m := timed.get("mode")) is not None and len(m.rows):
        slot = profile.slot("mode")
        extra = dict(slot.options.modes) if slot is not None else {}
        trace, unknown = mode_from_labels(m.t_ns, m.text("mode", ""), extra)
        if unknown:
            listed = ", ".join(f"{k!r} x{n}" for k, n in sorted(unknown.items()))
            warnings.append(f"mode ({m.raw.topic}): labels not understood, rows dropped: {listed}")
        source = m
    elif (m := timed.get("land_detected")) is not None and _says(m, "landed"):
        trace, source = mode_from_landed(m.t_ns, m.value("landed"), m.raw.resolved["landed"]), m
    elif (m := timed.get("vehicle_status")) is not None and len(m.rows):
        if m.has("arming_state"):
            armed = np.where(np.isfinite(s := m.value("arming_state")), s == _PX4_ARMED, np.nan)
        else:
            armed = m.value("armed")
        trace, source = (
            mode_from_armed(
                m.t_ns, armed, m.raw.resolved.get("arming_state") or m.raw.resolved["armed"]
            ),
            m,
        )
    elif pose is not None and len(pose):
        trace = _from_motion(pose, imu, inference)[0]
    if trace is None or not len(trace.modes):
        return None
    notes = [f"mode: {trace.note}"]
    if source is not None and source.raw.slot != "mode" and pose is not None and len(pose):
        trace, dropped = off_the_ground(trace, *_from_motion(pose, imu, inference))
        if dropped:
            notes.append(
                f"mode: {len(dropped)} flight(s) of {source.raw.topic} taken as ground time: "
                f"the motion never had the robot airborne in them ({', '.join(dropped)})"
            )
    inferred = source is None or source.raw.slot != "mode"
    columns = {
        "t_ns": trace.t_ns,
        "mode": list(trace.modes),
        "inferred": np.full(len(trace.modes), inferred),
    }
    topics: tuple[str, ...]
    if source is not None:
        topics, time_note = (source.raw.topic,), source.note
    else:
        assert pose is not None
        topics, time_note = pose.topics, f"pose times ({pose.time_source})"
    warnings += source.warnings if source is not None else []
    return StreamTable("mode", columns, topics, time_note, notes, warnings, inferred)


def build_streams(
    profile: Profile, raw: Mapping[str, RawTopic], inference: ModeInference
) -> dict[str, StreamTable]:
    """Every canonical table the raw topics allow, keyed by stream, in :data:`STREAMS` order.

    A stream whose slot has no topic, or whose topic has no message, is left out; the mode is
    inferred (``inferred`` True) when the log has no mode topic but a land detector, arming
    state or pose (with the IMU, see :func:`~agpipe.logs.modes.mode_from_motion`).
    """
    stream_of = {s.name: s.stream for s in profile.slots}
    timed = {slot: _timed(r, profile, stream_of[slot]) for slot, r in raw.items()}
    tables: dict[str, StreamTable] = {}
    attitude = timed.get("attitude")
    if (b := timed.get("battery")) is not None and len(b.rows):
        tables["battery"] = _battery(b, profile)
    if (p := timed.get("pose")) is not None and len(p.rows):
        tables["pose"] = _pose(p, attitude, profile)
    if (m := timed.get("imu")) is not None and len(m.rows):
        tables["imu"] = _imu(m, attitude, profile)
    if (g := timed.get("gnss")) is not None and len(g.rows):
        tables["gnss"] = _gnss(g)
    if (w := timed.get("wind")) is not None and len(w.rows):
        tables["wind"] = _wind(w, profile)
    mode = _mode(timed, tables.get("pose"), tables.get("imu"), profile, inference)
    if mode is not None:
        tables["mode"] = mode
    return {s: tables[s] for s in STREAMS if s in tables}
