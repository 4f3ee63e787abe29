"""MAVLink telemetry logs (``.tlog``), framed by agpipe and decoded by pymavlink.

A tlog is what a ground station (Mission Planner, QGroundControl, MAVProxy) records: each
MAVLink 1 or 2 packet it received, after the big-endian 64-bit UTC time (us) it received it.
The file is walked once by its packet headers (marker, payload length, sender, message id),
which indexes every packet without decoding it; then only the packets of the message types
asked for (and ``HEARTBEAT``, ``PARAM_VALUE``, ``STATUSTEXT`` for the vehicle facts) are
decoded by pymavlink's ``ardupilotmega`` dialect, which checks each one's CRC. Values are
converted from the units of the MAVLink definition (``fieldunits_by_name``: mV, cA, degE7, mm,
cm/s, mG...) to agpipe's, and MAVLink's "unknown" values (current -1, voltage UINT16_MAX) become
NaN.

Only the vehicle's own packets are read: the autopilot is the sender of most ``HEARTBEAT``\\ s
that are not a ground station's. Times are the receive times, UTC by the ground station's clock.
A packet that runs past the end of the file (a cut log), bytes that are no packet (damage) and
packets whose CRC fails are counted, with where they are, in the read's warnings.
"""

from __future__ import annotations

import json
import mmap
import struct
from collections import Counter
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as dialect

from agpipe.errors import LogError
from agpipe.logs.ardupilot_units import convert_unit, input_unit, vehicle_facts
from agpipe.logs.formats import LogPath
from agpipe.logs.topics import FloatArray, RawTopic, ReadResult, TopicInfo, TopicRequest
from agpipe.logs.ulog import MAV_TYPE_KINDS, VEHICLE_NOTE

__all__ = ["TlogSource"]

_STAMP = struct.Struct(">Q")
_V1, _V2 = 0xFE, 0xFD
_SIGNED = 0x01  # MAVLink 2 incompat flag: a 13-byte signature follows the CRC
# a receive time outside 2000-2100 (us since 1970) is no packet start: random bytes rarely are
_EARLIEST_US, _LATEST_US = 946_684_800_000_000, 4_102_444_800_000_000
_GCS_TYPES = frozenset({6, 18, 26, 27})  # GCS, onboard controller, gimbal, ADS-B: not vehicles
_AUTOPILOT_INVALID = 8
_FACT_TYPES = ("HEARTBEAT", "PARAM_VALUE", "STATUSTEXT")
# (message, field) -> the raw value MAVLink defines as "unknown"
_UNKNOWN = {
    ("SYS_STATUS", "voltage_battery"): 0xFFFF,
    ("SYS_STATUS", "current_battery"): -1,
    ("SYS_STATUS", "battery_remaining"): -1,
    ("BATTERY_STATUS", "current_battery"): -1,
    ("BATTERY_STATUS", "battery_remaining"): -1,
    ("BATTERY_STATUS", "temperature"): 0x7FFF,
}
_UNUSED_CELL = 0xFFFF  # BATTERY_STATUS.voltages entries without a cell
# EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE) -> landed; 0 (undefined) says nothing
_LANDED = {1: 1.0, 2: 0.0, 3: 0.0, 4: 0.0}
_ARMED_FLAG = 0x80  # HEARTBEAT.base_mode MAV_MODE_FLAG_SAFETY_ARMED


_MESSAGE_IDS = {cls.msgname: msgid for msgid, cls in dialect.mavlink_map.items()}


class _Packet(NamedTuple):
    offset: int  # of the time stamp
    length: int  # time stamp and packet
    msgid: int
    sender: tuple[int, int]  # system, component


class _Index(NamedTuple):
    packets: list[_Packet]
    skipped: int  # bytes that start no packet
    first_skip: int  # offset of the first of them (-1: none)
    cut: str  # where a last packet runs past the end ("" if none)


def _walk(data: bytes | mmap.mmap) -> _Index:
    """Every packet of a tlog by its header; bytes that are not a packet start (a marker after
    a receive time in 2000-2100) are skipped one by one and counted."""
    size = len(data)
    packets: list[_Packet] = []
    ofs, skipped, first_skip = 0, 0, -1
    cut = ""
    while ofs + 8 + 6 <= size:
        marker = data[ofs + 8]
        plausible = _EARLIEST_US <= _STAMP.unpack_from(data, ofs)[0] <= _LATEST_US
        if marker == _V1 and plausible:
            length = 8 + 6 + data[ofs + 9] + 2
            msgid, sender = data[ofs + 13], (data[ofs + 11], data[ofs + 12])
        elif marker == _V2 and plausible:
            if ofs + 8 + 10 > size:
                cut = f"a packet header at byte {ofs} of {size}"
                break
            length = 8 + 10 + data[ofs + 9] + 2 + (13 if data[ofs + 10] & _SIGNED else 0)
            msgid = data[ofs + 15] | data[ofs + 16] << 8 | data[ofs + 17] << 16
            sender = (data[ofs + 13], data[ofs + 14])
        else:
            if first_skip < 0:
                first_skip = ofs
            skipped += 1
            ofs += 1
            continue
        if ofs + length > size:
            cut = f"a {length}-byte packet at byte {ofs} of {size}"
            break
        packets.append(_Packet(ofs, length, msgid, sender))
        ofs += length
    if not cut and ofs < size and packets:
        cut = f"a packet header at byte {ofs} of {size}"
    return _Index(packets, skipped, first_skip, cut)


def _value(msg: Any, name: str, path: str) -> float:
    """One number of a decoded message: a field, ``field[i]``, or an array field's sum of its
    used entries (``BATTERY_STATUS.voltages``: the cells); NaN for MAVLink's unknown value."""
    field, _, index = path.partition("[")
    raw = getattr(msg, field)
    if index:
        raw = raw[int(index.rstrip("]"))]
    if isinstance(raw, list | tuple):
        used = [v for v in raw if v != _UNUSED_CELL]
        return float(sum(used)) if used else float("nan")
    if _UNKNOWN.get((name, field)) == raw:
        return float("nan")
    return float(raw)


class TlogSource:
    """A ``.tlog`` file indexed once; :meth:`read` decodes the requested message types."""

    def __init__(self, log: LogPath) -> None:
        self._log = log
        try:
            with log.path.open("rb") as f:
                self._data: bytes = f.read()
        except OSError as err:
            raise LogError(f"{log.path}: could not read the MAVLink log ({err})") from err
        self._index = _walk(self._data)
        if not self._index.packets:
            raise LogError(f"{log.path}: not a readable MAVLink telemetry log (no packet found)")
        self._mav = dialect.MAVLink(None)
        self._bad: Counter[str] = Counter()
        self._by_id: dict[int, list[_Packet]] = {}
        for packet in self._index.packets:
            self._by_id.setdefault(packet.msgid, []).append(packet)
        heartbeats = [
            m
            for _, m in self._decode("HEARTBEAT", any_sender=True)
            if m.type not in _GCS_TYPES and m.autopilot != _AUTOPILOT_INVALID
        ]
        vehicles = Counter((m.get_srcSystem(), m.get_srcComponent()) for m in heartbeats)
        self._said_vehicle = bool(vehicles)
        if not vehicles:  # no autopilot heartbeat: the sender of most packets
            vehicles = Counter(p.sender for p in self._index.packets)
        self._vehicle = vehicles.most_common(1)[0][0]
        types = Counter(
            int(m.type)
            for m in heartbeats
            if (m.get_srcSystem(), m.get_srcComponent()) == self._vehicle
        )
        self._mav_type = types.most_common(1)[0][0] if types else None
        self._params: dict[str, float] = {}
        for _, m in self._decode("PARAM_VALUE"):
            self._params[str(m.param_id)] = float(m.param_value)
        self._texts = [str(m.text) for _, m in self._decode("STATUSTEXT")]

    def _decode(self, name: str, any_sender: bool = False) -> list[tuple[int, Any]]:
        """(receive time us, message) of every packet of ``name`` from the vehicle whose CRC
        holds; the others are counted in ``self._bad``."""
        msgid = _MESSAGE_IDS.get(name)
        out: list[tuple[int, Any]] = []
        for packet in self._by_id.get(msgid, []) if msgid is not None else []:
            if not any_sender and packet.sender != self._vehicle:
                continue
            raw = bytearray(self._data[packet.offset + 8 : packet.offset + packet.length])
            try:
                msg = self._mav.decode(raw)
            except (dialect.MAVError, struct.error, ValueError, IndexError, TypeError):
                self._bad[name] += 1
                continue
            out.append((_STAMP.unpack_from(self._data, packet.offset)[0], msg))
        return out

    @property
    def log(self) -> LogPath:
        return self._log

    def topics(self) -> list[TopicInfo]:
        counts: Counter[str] = Counter()
        for msgid, packets in self._by_id.items():
            cls = dialect.mavlink_map.get(msgid)
            if cls is not None:
                counts[cls.msgname] = sum(p.sender == self._vehicle for p in packets)
        return [TopicInfo(n, n, c) for n, c in sorted(counts.items()) if c]

    def simulated(self) -> bool:
        """ArduPilot SITL has the simulator's ``SIM_`` parameters."""
        return any(name.startswith("SIM_") for name in self._params)

    def vehicle(self) -> dict[str, Any]:
        """The vehicle facts (see :func:`~agpipe.logs.ardupilot_units.vehicle_facts`), with the
        HEARTBEAT's MAV_TYPE."""
        kind = MAV_TYPE_KINDS.get(self._mav_type) if self._mav_type is not None else None
        facts = vehicle_facts(self._params, self._texts, kind)
        if self._mav_type is not None:
            facts["mav_type"] = self._mav_type
        return facts

    def _request(self, request: TopicRequest, notes: list[str]) -> RawTopic:
        name = request.topic
        decoded = self._decode(name)
        log_ns = np.array([t for t, _ in decoded], dtype=np.int64) * 1000
        msgs = [m for _, m in decoded]
        cls = dialect.mavlink_map[_MESSAGE_IDS[name]]
        units: dict[str, str] = dict(getattr(cls, "fieldunits_by_name", {}))
        values: dict[str, FloatArray] = {}
        resolved: dict[str, str] = {}
        used: list[str] = []
        for key, sources in request.values.items():
            values[key], resolved[key] = np.full(log_ns.shape, np.nan), ""
            if key in ("landed", "armed"):
                if name == "EXTENDED_SYS_STATE" and key == "landed":
                    raw = [_LANDED.get(int(m.landed_state), np.nan) for m in msgs]
                    values[key], resolved[key] = np.array(raw), "landed_state (1 = on ground)"
                elif name == "HEARTBEAT" and key == "armed":
                    raw = [float(bool(m.base_mode & _ARMED_FLAG)) for m in msgs]
                    values[key], resolved[key] = np.array(raw), "base_mode & SAFETY_ARMED"
                continue
            for source in sources:
                field = source.path.partition("[")[0]
                if field not in cls.fieldnames:
                    continue
                logged = units.get(field, "")
                factor = convert_unit(logged, input_unit(key))
                if factor is None:
                    continue
                column = np.array([_value(m, name, source.path) for m in msgs], dtype=np.float64)
                values[key] = column * (factor * source.scale)
                resolved[key] = source.path
                if logged:
                    used.append(f"{field} {logged}")
                break
        if used:
            notes.append(f"{name} units (MAVLink definition): {', '.join(used)}; converted to SI")
        return RawTopic(
            request.slot, name, name, log_ns, None, values, {}, resolved, "tlog receive time (UTC)"
        )

    def _damage(self) -> list[str]:
        name, index = self._log.path.name, self._index
        out: list[str] = []
        last = index.packets[-1]
        kept_s = (
            _STAMP.unpack_from(self._data, last.offset)[0]
            - _STAMP.unpack_from(self._data, index.packets[0].offset)[0]
        ) / 1e6
        if index.cut:
            out.append(
                f"{name}: the file ends inside {index.cut}: the log was cut short; kept the "
                f"{kept_s:.1f} s read, whatever was logged after is lost"
            )
        if index.skipped:
            out.append(
                f"{name}: {index.skipped} bytes that start no MAVLink packet were skipped (the "
                f"first at byte {index.first_skip}): damaged data; the packets in them are lost"
            )
        if self._bad:
            listed = ", ".join(f"{k} x{n}" for k, n in sorted(self._bad.items()))
            out.append(f"{name}: packets that failed their CRC were dropped: {listed}")
        if not self._said_vehicle:
            system, component = self._vehicle
            out.append(
                f"{name}: no autopilot HEARTBEAT: read the packets of system {system}, component "
                f"{component}, which sent the most"
            )
        return out

    def read(self, requests: Sequence[TopicRequest]) -> ReadResult:
        notes = ["tlog times are the ground station's receive times (UTC)"]
        system, component = self._vehicle
        notes.append(f"MAVLink vehicle: system {system}, component {component}")
        topics = {r.slot: self._request(r, notes) for r in requests}
        facts = self.vehicle()
        if facts:
            notes.append(VEHICLE_NOTE + json.dumps(facts, sort_keys=True))
        return ReadResult(topics, tuple(self._damage()), tuple(notes), True)

    def close(self) -> None:
        self._data = b""
        self._by_id.clear()
