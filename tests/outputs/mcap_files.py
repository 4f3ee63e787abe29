"""Reading agpipe's MCAP files back in tests: the mcap library's reader, and a protobuf decoder
driven by the FileDescriptorSet each channel's schema carries (an oracle independent of both
the Foxglove SDK's encoder and agpipe's own, :mod:`agpipe.outputs._wire`)."""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.reader import make_reader


def read_mcap(path: Path) -> dict[str, Any]:
    """Channels, schemas, messages (per topic, as (log_time, data)) and metadata of a file."""
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        channels = {ch.topic: ch for ch in summary.channels.values()}
        schemas = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
        messages: dict[str, list[tuple[int, bytes]]] = {t: [] for t in channels}
        for _, channel, message in reader.iter_messages():
            messages[channel.topic].append((message.log_time, message.data))
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    return {"channels": channels, "schemas": schemas, "messages": messages, "metadata": metadata}


def varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, i


def _wire(buf: bytes) -> Iterator[tuple[int, int, Any]]:
    i = 0
    while i < len(buf):
        key, i = varint(buf, i)
        number, wire_type = key >> 3, key & 7
        value: Any
        if wire_type == 0:
            value, i = varint(buf, i)
        elif wire_type == 1:
            value, i = buf[i : i + 8], i + 8
        elif wire_type == 2:
            length, i = varint(buf, i)
            value, i = buf[i : i + length], i + length
        elif wire_type == 5:
            value, i = buf[i : i + 4], i + 4
        else:
            raise ValueError(f"unsupported wire type {wire_type}")
        yield number, wire_type, value


_FIXED = {1: "<d", 2: "<f", 6: "<Q", 7: "<I", 15: "<i", 16: "<q"}
_VARINT = {3, 4, 5, 8, 13, 14, 17, 18}


class ProtoDecoder:
    """Decodes messages of the types described by a serialised FileDescriptorSet."""

    def __init__(self, descriptor_set: bytes) -> None:
        self.types: dict[str, dict[int, tuple[str, int, str, bool]]] = {}
        for num, _, file_bytes in _wire(descriptor_set):
            if num != 1:
                continue
            fields = list(_wire(file_bytes))
            package = next((v.decode() for n, _, v in fields if n == 2), "")
            for n, _, msg in fields:
                if n == 4:
                    self._add_message(package, msg)

    def _add_message(self, scope: str, desc: bytes) -> None:
        parts = list(_wire(desc))
        name = f"{scope}.{next(v.decode() for n, _, v in parts if n == 1)}".lstrip(".")
        fields: dict[int, tuple[str, int, str, bool]] = {}
        for n, _, v in parts:
            if n == 2:
                f = {k: val for k, _, val in _wire(v)}
                type_name = f.get(6, b"").decode().lstrip(".")
                fields[f[3]] = (f[1].decode(), f[5], type_name, f.get(4) == 3)
            elif n == 3:
                self._add_message(name, v)
        self.types[name] = fields

    def decode(self, type_name: str, buf: bytes) -> dict[str, Any]:
        out: dict[str, Any] = {}
        fields = self.types[type_name]
        for num, wire_type, raw in _wire(buf):
            if num not in fields:
                continue
            name, ftype, sub, repeated = fields[num]
            if ftype == 11:
                values: list[Any] = [self.decode(sub, raw)]
            elif ftype == 9:
                values = [raw.decode("utf-8")]
            elif ftype == 12:
                values = [bytes(raw)]
            elif ftype in _FIXED:
                fmt = _FIXED[ftype]
                values = [v for (v,) in struct.iter_unpack(fmt, raw)]
            elif wire_type == 2:  # packed varints
                values, i = [], 0
                while i < len(raw):
                    v, i = varint(raw, i)
                    values.append(v)
            else:
                values = [raw]
            if repeated:
                out.setdefault(name, []).extend(values)
            else:
                out[name] = values[0]
        return out


def decode(data: dict[str, Any], topic: str) -> list[dict[str, Any]]:
    schema = data["schemas"][topic]
    assert schema.encoding == "protobuf"
    decoder = ProtoDecoder(schema.data)
    return [decoder.decode(schema.name, payload) for _, payload in data["messages"][topic]]


_DEFAULTS = {1: 0.0, 2: 0.0, 8: False, 9: "", 12: b""}


def with_defaults(decoder: ProtoDecoder, type_name: str, message: dict[str, Any]) -> dict[str, Any]:
    """``message`` as a proto3 reader sees it: absent scalars at their defaults (0, "", False,
    []), submessages likewise filled; two encodings of one value compare equal."""
    out: dict[str, Any] = {}
    for name, ftype, sub, repeated in decoder.types[type_name].values():
        value = message.get(name)
        if ftype == 11:
            if repeated:
                out[name] = [with_defaults(decoder, sub, v) for v in value or []]
            elif value is not None:
                out[name] = with_defaults(decoder, sub, value)
        elif repeated:
            out[name] = list(value or [])
        else:
            out[name] = _DEFAULTS.get(ftype, 0) if value is None else value
    return out
