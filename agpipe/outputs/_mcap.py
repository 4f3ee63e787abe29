"""MCAP files written in bulk: whole timelines as numpy rows, one chunk per slice of samples.

Foxglove's SDK and mcap's ``Writer`` take one message per call (about 2-20 us each here), and a
plan's timeline has hundreds of thousands of messages. :class:`McapTarget` writes every record
with the mcap library's record classes (:mod:`mcap.records`: header, schemas, channels,
chunks, chunk and metadata indexes, statistics, summary offsets, footer) except the two that
hold one entry per message: the Message records inside a chunk and the MessageIndex records
after it, built here as numpy arrays with the layout of the MCAP specification. A batch of
series sharing their log times (:meth:`McapTarget.log_rows`) becomes chunks of consecutive
samples, each holding every series' messages of those samples in time order.

Chunks are compressed with :func:`chunk_compression` of the timeline's size (zstd for small
timelines, lz4 above :data:`LZ4_ABOVE_BYTES`; docs/outputs.md has the measurements), in the
writing thread (batch workers already use every core). Chunk CRCs are not written (0, "not
computed", as the specification allows); the summary section's CRC is.
"""

from __future__ import annotations

import contextlib
import json
import struct
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import IO, Any

import lz4.frame  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

from agpipe import __version__
from agpipe.outputs._files import atomic_path
from agpipe.outputs._wire import Layout, Segment, layout_width, pack

__all__ = [
    "CHUNK_BYTES",
    "LZ4_ABOVE_BYTES",
    "ChunkCompression",
    "McapSchema",
    "McapTarget",
    "chunk_compression",
    "open_mcap_atomic",
]

CHUNK_BYTES = 1 << 20
"""Target uncompressed size of a timeline chunk (bytes): what mcap and Foxglove's SDK use."""

LZ4_ABOVE_BYTES = 4 << 20
"""Timelines of more uncompressed bytes than this are lz4-compressed, smaller ones zstd."""

_MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8  # opcode, record length, channel, sequence, 2 times


class ChunkCompression(StrEnum):
    """The compression of a chunk, as MCAP names it (``""``: none)."""

    ZSTD = "zstd"
    LZ4 = "lz4"
    NONE = ""


def chunk_compression(timeline_bytes: int) -> ChunkCompression:
    """The compression of a timeline of ``timeline_bytes`` uncompressed bytes: zstd (level 1)
    up to :data:`LZ4_ABOVE_BYTES`, where it costs a few ms a file, lz4 above (measured on
    these records, ``benchmarks/bench_viewer_files.py``: zstd 15-35% more CPU than lz4 for
    files 20-25% smaller; no compression 20% less CPU than lz4 for files three times as large,
    so never chosen)."""
    return ChunkCompression.ZSTD if timeline_bytes <= LZ4_ABOVE_BYTES else ChunkCompression.LZ4


def _compress(
    data: bytes | memoryview, compression: ChunkCompression, zstd: zstandard.ZstdCompressor
) -> bytes:
    if compression is ChunkCompression.ZSTD:
        return zstd.compress(data)
    if compression is ChunkCompression.LZ4:
        compressed: bytes = lz4.frame.compress(data, compression_level=0, content_checksum=False)
        return compressed
    return bytes(data)


def _ended(builder: RecordBuilder) -> bytes:
    """The bytes of the records written to ``builder`` (mcap's ``end`` is untyped)."""
    data: bytes = builder.end()  # type: ignore[no-untyped-call]
    return data


@dataclass(frozen=True)
class McapSchema:
    """A channel schema: ``name``, ``encoding`` (``protobuf``, ``jsonschema``) and ``data``."""

    name: str
    encoding: str
    data: bytes

    @classmethod
    def of(cls, schema: Any) -> McapSchema:
        """From a JSON schema (a dict with a ``title``) or anything with ``name``,
        ``encoding`` and ``data`` (a ``foxglove.Schema``, e.g. ``foxglove.messages.Grid
        .get_schema()``)."""
        if isinstance(schema, Mapping):
            return cls(str(schema["title"]), "jsonschema", json.dumps(schema).encode())
        return cls(str(schema.name), str(schema.encoding), bytes(schema.data))


@dataclass
class _Stats:
    messages: int = 0
    start_ns: int = 0
    end_ns: int = 0
    per_channel: dict[int, int] = field(default_factory=dict)

    def add(self, channel_id: int, count: int, start_ns: int, end_ns: int) -> None:
        if count == 0:
            return
        self.start_ns = start_ns if self.messages == 0 else min(self.start_ns, start_ns)
        self.end_ns = end_ns if self.messages == 0 else max(self.end_ns, end_ns)
        self.messages += count
        self.per_channel[channel_id] = self.per_channel.get(channel_id, 0) + count


class McapTarget:
    """An MCAP file being written (see :func:`open_mcap_atomic`).

    :meth:`channel` registers a channel and returns its id; :meth:`log` adds one message (for
    the few static ones), :meth:`log_rows` every message of several series that share their
    log times; :meth:`write_metadata` a metadata record. Log times are ns.
    """

    def __init__(
        self,
        stream: IO[bytes],
        *,
        compression: ChunkCompression | None = None,
        chunk_bytes: int = CHUNK_BYTES,
    ) -> None:
        self._stream = stream
        self._compression = compression
        self._zstd = zstandard.ZstdCompressor(level=1)
        self._chunk_bytes = chunk_bytes
        self._schemas: dict[McapSchema, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._stats = _Stats()
        self._chunks = 0
        self._metadata = 0
        self._pending: list[tuple[int, int, bytes]] = []
        self._offset = 0
        self._write(MCAP0_MAGIC)
        self._record(Header(profile="", library=f"agpipe {__version__} (mcap records)"))

    def _write(self, data: bytes | memoryview) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def _record(self, record: Any) -> int:
        """Write one mcap record; returns its length in bytes."""
        builder = RecordBuilder()
        record.write(builder)
        data = _ended(builder)
        self._write(data)
        return len(data)

    def channel(
        self,
        topic: str,
        *,
        schema: Any,
        message_encoding: str | None = None,
        metadata: Mapping[str, str] | None = None,
    ) -> int:
        """Register ``topic`` and return its channel id. ``schema`` is a JSON schema (dict with
        a ``title``; the messages are JSON) or a ``foxglove.Schema`` / :class:`McapSchema`
        with ``message_encoding`` (e.g. ``"protobuf"``)."""
        described = schema if isinstance(schema, McapSchema) else McapSchema.of(schema)
        encoding = message_encoding or ("json" if described.encoding == "jsonschema" else "")
        if not encoding:
            raise ValueError(f"{topic}: a {described.encoding} schema needs a message_encoding")
        record = self._schemas.get(described)
        if record is None:
            record = Schema(
                id=len(self._schemas) + 1,
                name=described.name,
                encoding=described.encoding,
                data=described.data,
            )
            self._schemas[described] = record
            self._record(record)
        channel = Channel(
            id=len(self._channels) + 1,
            topic=topic,
            message_encoding=encoding,
            schema_id=record.id,
            metadata=dict(metadata or {}),
        )
        self._channels[channel.id] = channel
        self._record(channel)
        return channel.id

    def log(self, channel_id: int, data: bytes, log_time_ns: int) -> None:
        """Add one message; it goes into a chunk with the other single messages."""
        self._pending.append((channel_id, int(log_time_ns), data))

    def log_rows(
        self, log_time_ns: npt.NDArray[np.int64], series: Sequence[tuple[int, Layout]]
    ) -> None:
        """Add one message per entry of ``log_time_ns`` to every ``(channel_id, layout)`` of
        ``series`` (:mod:`agpipe.outputs._wire`: constant bytes and one value per message),
        message ``i`` of every series at ``log_time_ns[i]`` (non-decreasing; publish time =
        log time). Samples are split into chunks of about :data:`CHUNK_BYTES`, each with the
        messages of all series in sample order."""
        times = np.ascontiguousarray(log_time_ns, dtype=np.int64)
        n = int(times.shape[0])
        if n == 0 or not series:
            return
        unknown = [cid for cid, _ in series if cid not in self._channels]
        if unknown:
            raise ValueError(f"channels {unknown} were not registered on this file")
        if np.any(np.diff(times) < 0):
            raise ValueError("log_rows needs non-decreasing log times")
        self._flush_pending()
        first_sequence = [self._stats.per_channel.get(c, 0) + 1 for c, _ in series]
        table, offsets = _message_table(times, series, first_sequence)
        width = table.dtype.itemsize
        raw = table.view(np.uint8)
        compression = self._compression
        if compression is None:
            compression = chunk_compression(n * width)
        per_chunk = max(1, self._chunk_bytes // width)
        for first in range(0, n, per_chunk):
            last = min(n, first + per_chunk)
            local = np.arange(last - first, dtype=np.uint64) * np.uint64(width)
            indexes = {
                cid: (times[first:last], local + np.uint64(offset))
                for (cid, _), offset in zip(series, offsets, strict=True)
            }
            body = memoryview(raw[first * width : last * width])  # type: ignore[arg-type]
            self._chunk(body, int(times[first]), int(times[last - 1]), indexes, compression)
        for cid, _ in series:
            self._stats.add(cid, n, int(times[0]), int(times[-1]))

    def _flush_pending(self) -> None:
        """Write the single messages logged so far as one zstd chunk."""
        if not self._pending:
            return
        builder = RecordBuilder()
        index: dict[int, tuple[list[int], list[int]]] = {}
        sequences: dict[int, int] = {}
        for cid, log_ns, data in self._pending:
            times, offsets = index.setdefault(cid, ([], []))
            times.append(log_ns)
            offsets.append(builder.count)
            seq = self._stats.per_channel.get(cid, 0) + sequences.get(cid, 0)
            sequences[cid] = sequences.get(cid, 0) + 1
            Message(
                channel_id=cid, log_time=log_ns, data=data, publish_time=log_ns, sequence=seq
            ).write(builder)
        body = _ended(builder)
        start = min(t for _, t, _ in self._pending)
        end = max(t for _, t, _ in self._pending)
        arrays = {
            cid: (np.asarray(t, np.int64), np.asarray(o, np.uint64))
            for cid, (t, o) in index.items()
        }
        compression = ChunkCompression.ZSTD if self._compression is None else self._compression
        self._chunk(body, start, end, arrays, compression)
        for cid, (times, _) in index.items():
            self._stats.add(cid, len(times), min(times), max(times))
        self._pending.clear()

    def _chunk(
        self,
        body: bytes | memoryview,
        start_ns: int,
        end_ns: int,
        indexes: Mapping[int, tuple[npt.NDArray[np.int64], npt.NDArray[np.uint64]]],
        compression: ChunkCompression,
    ) -> None:
        """Write a Chunk record holding the Message records ``body``, then one MessageIndex
        record per channel (``indexes``: log times and offsets in ``body``)."""
        data = _compress(body, compression, self._zstd)
        chunk_offset = self._offset
        chunk_length = self._record(
            Chunk(
                compression=compression.value,
                data=data,
                message_start_time=start_ns,
                message_end_time=end_ns,
                uncompressed_crc=0,
                uncompressed_size=len(body),
            )
        )
        index_start = self._offset
        index_offsets: dict[int, int] = {}
        for cid, (times, offsets) in indexes.items():
            index_offsets[cid] = self._offset
            entries = np.empty(len(times), dtype=[("t", "<u8"), ("o", "<u8")])
            entries["t"] = times
            entries["o"] = offsets
            payload = entries.tobytes()
            head = struct.pack(
                "<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(payload), cid, len(payload)
            )
            self._write(head + payload)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start_ns,
                message_end_time=end_ns,
                chunk_start_offset=chunk_offset,
                chunk_length=chunk_length,
                message_index_offsets=index_offsets,
                message_index_length=self._offset - index_start,
                compression=compression.value,
                compressed_size=len(data),
                uncompressed_size=len(body),
            )
        )
        self._chunks += 1

    def write_metadata(self, name: str, record: Mapping[str, str]) -> None:
        """Add a metadata record ``name`` (string keys and values)."""
        self._flush_pending()
        offset = self._offset
        length = self._record(Metadata(name=name, metadata=dict(record)))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._metadata += 1

    def finish(self) -> None:
        """Write the pending messages, the data end, the summary section and the footer."""
        self._flush_pending()
        self._record(DataEnd(data_section_crc=0))
        summary_start = self._offset
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []
        stats = self._stats
        groups: list[tuple[Opcode, Sequence[Any]]] = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (
                Opcode.STATISTICS,
                [
                    Statistics(
                        message_count=stats.messages,
                        schema_count=len(self._schemas),
                        channel_count=len(self._channels),
                        attachment_count=0,
                        metadata_count=self._metadata,
                        chunk_count=self._chunks,
                        message_start_time=stats.start_ns,
                        message_end_time=stats.end_ns,
                        channel_message_counts=dict(stats.per_channel),
                    )
                ],
            ),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        for opcode, records in groups:
            group_start = builder.count
            for record in records:
                record.write(builder)
            if records:
                offsets.append(
                    SummaryOffset(
                        group_opcode=opcode,
                        group_start=summary_start + group_start,
                        group_length=builder.count - group_start,
                    )
                )
        offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = _ended(builder)
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(summary)
        self._record(
            Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc)
        )
        self._write(MCAP0_MAGIC)


def _message_table(
    times: npt.NDArray[np.int64],
    series: Sequence[tuple[int, Layout]],
    first_sequence: Sequence[int],
) -> tuple[npt.NDArray[np.void], list[int]]:
    """One packed row per sample holding the Message record of every series for that sample
    (opcode, record length, channel id, sequence, log time, publish time, data), and the offset
    of each series' record within a row."""
    n = int(times.shape[0])
    log = times.astype("<u8")
    counter = np.arange(n, dtype="<u4")
    segments: list[Segment] = []
    offsets: list[int] = []
    for (cid, layout), seq0 in zip(series, first_sequence, strict=True):
        offsets.append(layout_width(segments))
        length = _MESSAGE_HEADER - 9 + layout_width(layout)
        head = struct.pack("<BQH", Opcode.MESSAGE, length, cid)
        segments += [head, counter + np.uint32(seq0), log, log, *layout]
    return pack(n, segments), offsets


@contextlib.contextmanager
def open_mcap_atomic(
    path: Path, *, compression: ChunkCompression | None = None
) -> Iterator[McapTarget]:
    """An MCAP file written to a temporary file that replaces ``path`` only when the body
    finishes. If the body raises, nothing is left at ``path`` beyond what was there before.
    ``compression`` of every chunk (None: :func:`chunk_compression` of the timeline's size)."""
    with atomic_path(path) as tmp:
        try:
            stream = tmp.open("wb")
        except OSError as err:
            raise OSError(f"Could not open MCAP {path} for writing: {err}.") from err
        with stream:
            target = McapTarget(stream, compression=compression)
            yield target
            try:
                target.finish()
            except OSError as err:
                raise OSError(f"Could not finish MCAP {path}: {err}.") from err
