"""Read what is readable from a truncated or damaged bag, and say how much was lost.

rosbags refuses a ROS1 bag whose index is gone, an MCAP without its footer, and a sqlite3 file
cut short. These scanners walk the file from the start instead, record by record, and stop at the
first record that is incomplete or unreadable:

- ROS1: chunk by chunk (connection and message records inside each chunk); the bag header's
  chunk count says how many chunks were lost.
- MCAP: record by record with :class:`mcap.stream_reader.StreamReader`; a ROS2 bag's
  ``metadata.yaml`` gives the exact number lost, a bare file only the size of the cut record.
- ROS2 sqlite3: the topics through SQLite (on a copy padded to its promised size), the rows
  of the messages table straight from the surviving leaf pages
  (:mod:`agpipe.logs.sqlite_pages`); ``metadata.yaml`` gives the exact number lost.

Each scan runs twice: once for the topics and counts, once for the requested messages.
"""

from __future__ import annotations

import bz2
import functools
import mmap
import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Collection, Iterator
from contextlib import suppress
from pathlib import Path
from typing import BinaryIO, NamedTuple

from lz4.frame import decompress as lz4_decompress  # type: ignore[import-untyped]
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.msg import normalize_msgtype
from rosbags.typesys.store import Typestore

from agpipe.errors import LogError
from agpipe.logs.formats import LogFormat
from agpipe.logs.sqlite_pages import LeafCell, SqlitePages, Value
from agpipe.logs.topics import TopicInfo

__all__ = ["SalvageConnection", "SalvagedLog"]

_IDL_SEP = "=" * 80 + "\n"


class SalvageConnection(NamedTuple):
    """A connection (ROS1), channel (MCAP) or topic row (sqlite3) found while scanning."""

    cid: int
    topic: str
    msgtype: str
    msgdef: str
    encoding: str  # "msg", "idl" or "" (no definition stored)


class _Msg(NamedTuple):
    cid: int
    log_ns: int
    raw: bytes


class _End(NamedTuple):
    """How a scan ended: ``complete`` when the file ended where its format says it should."""

    complete: bool
    detail: str
    lost_estimate: int  # messages, -1 when unknown
    chunks_read: int = 0
    chunks_total: int = 0


_Event = SalvageConnection | _Msg | _End | tuple[str, dict[str, str]]


class _TruncatedError(Exception):
    """A record runs past the end of the data."""


def _take(buf: bytes | memoryview, pos: int, size: int) -> memoryview:
    if pos + size > len(buf):
        raise _TruncatedError
    return memoryview(buf)[pos : pos + size]


def _ros1_header(raw: memoryview) -> dict[str, bytes]:
    fields: dict[str, bytes] = {}
    pos = 0
    while pos < len(raw):
        (size,) = struct.unpack_from("<I", raw, pos)
        field = bytes(_take(raw, pos + 4, size))
        name, _, value = field.partition(b"=")
        fields[name.decode("ascii", "replace")] = value
        pos += 4 + size
    return fields


def _ros1_record(buf: bytes | memoryview, pos: int) -> tuple[dict[str, bytes], memoryview, int]:
    (hlen,) = struct.unpack_from("<I", _take(buf, pos, 4))
    header = _ros1_header(_take(buf, pos + 4, hlen))
    (dlen,) = struct.unpack_from("<I", _take(buf, pos + 4 + hlen, 4))
    data = _take(buf, pos + 8 + hlen, dlen)
    return header, data, pos + 8 + hlen + dlen


def _ros1_file_record(fh: BinaryIO, size: int) -> tuple[dict[str, bytes], bytes] | None:
    head = fh.read(4)
    if not head:
        return None
    if len(head) < 4:
        raise _TruncatedError
    (hlen,) = struct.unpack("<I", head)
    header_raw = fh.read(hlen)
    dlen_raw = fh.read(4)
    if len(header_raw) < hlen or len(dlen_raw) < 4:
        raise _TruncatedError
    (dlen,) = struct.unpack("<I", dlen_raw)
    if dlen > size:
        raise _TruncatedError
    data = fh.read(dlen)
    if len(data) < dlen:
        raise _TruncatedError
    return _ros1_header(memoryview(header_raw)), data


def _ros1_connection(header: dict[str, bytes], data: memoryview) -> SalvageConnection:
    info = _ros1_header(data)
    topic = header["topic"].decode()
    return SalvageConnection(
        struct.unpack("<I", header["conn"])[0],
        f"{'/' * topic.startswith('/')}{'/'.join(x for x in topic.split('/') if x)}",
        normalize_msgtype(info["type"].decode()),
        info.get("message_definition", b"").decode(),
        "msg",
    )


def _scan_ros1(path: Path) -> Iterator[_Event]:
    size = path.stat().st_size
    chunks = messages = 0
    with path.open("rb") as fh:
        fh.readline()
        try:
            first = _ros1_file_record(fh, size)
        except _TruncatedError:
            first = None
        if first is None:
            yield _End(False, "the bag header is cut off", -1)
            return
        header, _ = first
        total = struct.unpack("<I", header["chunk_count"])[0] if "chunk_count" in header else 0
        indexed = struct.unpack("<Q", header.get("index_pos", b"\0" * 8))[0] > 0
        while True:
            pos = fh.tell()
            try:
                record = _ros1_file_record(fh, size)
            except _TruncatedError:
                where = f"the file ends inside a record at byte {pos}"
                if total and chunks >= total:  # only the index after the chunks is gone
                    yield _End(True, f"{where}, after all {total} chunks", 0, chunks, total)
                    return
                lost = round(messages / chunks * (total - chunks)) if chunks and total else -1
                yield _End(False, where, lost, chunks, total)
                return
            if record is None:
                state = "" if indexed else " (the bag was never indexed)"
                yield _End(chunks >= total, f"the file ends at byte {pos}{state}", 0, chunks, total)
                return
            header, data = record
            op = header.get("op", b"\0")[0]
            if op == 0x07:
                yield _ros1_connection(header, memoryview(data))
            elif op == 0x05:
                compression = header.get("compression", b"none").decode()
                try:
                    if compression == "bz2":
                        data = bz2.decompress(data)
                    elif compression == "lz4":
                        data = lz4_decompress(data)
                except (OSError, ValueError, RuntimeError) as err:
                    yield _End(False, f"chunk at byte {pos} does not decompress: {err}", -1)
                    return
                inner = 0
                try:
                    while inner < len(data):
                        sub, body, inner = _ros1_record(data, inner)
                        sub_op = sub.get("op", b"\0")[0]
                        if sub_op == 0x07:
                            yield _ros1_connection(sub, body)
                        elif sub_op == 0x02:
                            sec, nsec = struct.unpack("<II", sub["time"])
                            cid = struct.unpack("<I", sub["conn"])[0]
                            messages += 1
                            yield _Msg(cid, sec * 1_000_000_000 + nsec, bytes(body))
                except (_TruncatedError, KeyError, struct.error):
                    yield _End(False, f"chunk at byte {pos} is damaged", -1, chunks, total)
                    return
                chunks += 1


def _scan_mcap(path: Path) -> Iterator[_Event]:
    size = path.stat().st_size
    messages = 0
    with path.open("rb") as fh:
        last_end = 8
        records = StreamReader(fh).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                yield _End(True, "the file ends with its footer", 0)
                return
            except Exception as err:  # any parser failure on damaged bytes ends the scan
                lost = -1
                with suppress(OSError, struct.error):
                    fh.seek(last_end)
                    (length,) = struct.unpack("<Q", fh.read(9)[1:])
                    if messages and last_end > 8:
                        lost = max(1, round(length * messages / (last_end - 8)))
                why = "the file ends inside a record" if last_end < size else str(err)
                yield _End(False, f"{why} at byte {last_end}", lost)
                return
            last_end = fh.tell()
            if isinstance(record, Schema):
                encoding = "idl" if record.encoding == "ros2idl" else "msg"
                text = record.data.decode("utf-8", errors="replace")  # damage shows when parsed
                yield SalvageConnection(-record.id, record.name, record.name, text, encoding)
            elif isinstance(record, Channel):
                yield SalvageConnection(record.id, record.topic, str(record.schema_id), "", "")
            elif isinstance(record, Message):
                messages += 1
                yield _Msg(record.channel_id, record.log_time, record.data)
            elif isinstance(record, Metadata):
                yield (record.name, dict(record.metadata))
            elif isinstance(record, Footer):
                yield _End(True, "the file ends with its footer", 0)
                return


def _sqlite_topics(path: Path) -> tuple[list[SalvageConnection], str]:
    """The topics table (and message definitions) of a cut-short database, read by SQLite from
    a copy padded to the page count its header promises (both tables live in early pages)."""
    with tempfile.TemporaryDirectory(prefix="agpipe-salvage-") as tmp:
        copy = Path(tmp) / path.name
        shutil.copyfile(path, copy)
        with copy.open("r+b") as fh:
            head = fh.read(100)
            page = struct.unpack(">H", head[16:18])[0]
            pages = struct.unpack(">I", head[28:32])[0]
            if pages * (65536 if page == 1 else page) > copy.stat().st_size:
                fh.truncate(pages * (65536 if page == 1 else page))
        con = sqlite3.connect(f"file:{copy}?mode=ro", uri=True)
        try:
            defs: dict[str, tuple[str, str]] = {}
            with suppress(sqlite3.DatabaseError):
                for msgtype, encoding, text in con.execute(
                    "SELECT topic_type, encoding, encoded_message_definition "
                    "FROM message_definitions"
                ):
                    if isinstance(msgtype, str) and isinstance(text, str):
                        defs[msgtype] = (text, "idl" if encoding == "ros2idl" else "msg")
            try:
                rows = con.execute("SELECT id, name, type FROM topics").fetchall()
            except sqlite3.DatabaseError as err:
                return [], f"its topics table is unreadable: {err}"
        finally:
            con.close()
    # A damaged page can hand back any SQLite type in any column: keep only well-formed rows.
    conns = [
        SalvageConnection(cid, t, m, *defs.get(m, ("", "")))
        for cid, t, m in rows
        if isinstance(cid, int) and isinstance(t, str) and isinstance(m, str)
    ]
    return conns, ""


def _is_message_row(row: list[Value] | None, topic_ids: set[int]) -> bool:
    """A row of rosbag2's messages table: id (the rowid, stored NULL), topic_id, time, data."""
    return (
        row is not None
        and len(row) == 4
        and row[0] is None
        and row[1] in topic_ids
        and isinstance(row[2], int)
        and isinstance(row[3], bytes)
    )


def _scan_sqlite(path: Path) -> Iterator[_Event]:
    with path.open("rb") as fh:
        head = fh.read(100)
    if len(head) < 100 or not head.startswith(b"SQLite format 3\0"):
        yield _End(False, "the sqlite3 header is damaged", -1)
        return
    conns, problem = _sqlite_topics(path)
    if problem:
        yield _End(False, problem, -1)
        return
    yield from conns
    ids = {c.cid for c in conns}
    with path.open("rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        pages = SqlitePages(buf)  # type: ignore[arg-type]
        found: list[tuple[int, LeafCell]] = []
        for cell in pages.cells():
            if _is_message_row(pages.record(cell), ids):
                found.append((cell.rowid, cell))
        found.sort()
        for _, cell in found:
            row = pages.record(cell)
            assert row is not None and isinstance(row[1], int) and isinstance(row[2], int)
            yield _Msg(row[1], row[2], bytes(row[3]))  # type: ignore[arg-type]
        detail = f"read the rows of {pages.pages} complete pages directly"
    yield _End(False, detail, -1)


@functools.cache
def _latest_types() -> Typestore:
    """rosbags' bundled definitions of the latest ROS 2 release (parsed once: ~0.4 s; only
    read from, never registered into)."""
    return get_typestore(Stores.LATEST)


def _typestore(connections: Collection[SalvageConnection]) -> Typestore:
    types: dict[str, object] = {}
    fallback = _latest_types()
    for conn in connections:
        if conn.encoding == "msg" and conn.msgdef:
            types.update(get_types_from_msg(conn.msgdef, conn.msgtype))
        elif conn.encoding == "idl" and conn.msgdef:
            parts = conn.msgdef.split(_IDL_SEP)[1:] if conn.msgdef.startswith(_IDL_SEP) else []
            for part in parts or [conn.msgdef]:
                types.update(get_types_from_idl(part.split("\n", 1)[1] if parts else part))
        elif conn.msgtype in fallback.fielddefs:
            types.update({k: v for k, v in fallback.fielddefs.items() if k == conn.msgtype})
    store = get_typestore(Stores.EMPTY)
    if not all(conn.msgdef for conn in connections):
        store.register(fallback.fielddefs)  # nested types of the fallback definitions
    store.register(types)  # type: ignore[arg-type]
    return store


class SalvagedLog:
    """A damaged bag read by scanning: its topics, a typestore, and a loss report.

    ``storage`` is the file scanned (for a ROS2 bag, its one storage file); ``expected`` the
    message count per topic that the ROS2 ``metadata.yaml`` promises, when there is one.
    """

    def __init__(
        self,
        storage: Path,
        fmt: LogFormat,
        reason: str,
        expected: dict[str, int] | None = None,
    ) -> None:
        self.storage = storage
        self.format = fmt
        self.reason = reason
        self.expected = expected
        self.ros1 = fmt is LogFormat.ROS1
        self.connections: dict[int, SalvageConnection] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        counts: dict[int, int] = {}
        end = _End(False, "no records", -1)
        for event in self._scan():
            if isinstance(event, _Msg):
                counts[event.cid] = counts.get(event.cid, 0) + 1
            elif isinstance(event, SalvageConnection):
                self.connections.setdefault(event.cid, event)
            elif isinstance(event, _End):
                end = event
            else:
                self.metadata[event[0]] = event[1]
        self.end = end
        self._resolve_mcap()
        self.connections = {
            cid: c for cid, c in self.connections.items() if cid < 0 or "/" in c.msgtype
        }
        self.counts = {
            self.connections[cid].topic: n for cid, n in counts.items() if cid in self.connections
        }
        real = [c for c in self.connections.values() if c.cid >= 0]
        if not real:
            raise LogError(f"{storage}: {reason}; no topic could be recovered ({end.detail})")
        try:
            self.typestore = _typestore(real)
        except Exception as err:  # rosbags' parsers raise several types on bad definitions
            raise LogError(
                f"{storage}: {reason}; its message definitions are unreadable: {err}"
            ) from err

    def _scan(self) -> Iterator[_Event]:
        if self.format is LogFormat.ROS1:
            scan = _scan_ros1(self.storage)
        elif self.format is LogFormat.ROS2_SQLITE3:
            scan = _scan_sqlite(self.storage)
        else:
            scan = _scan_mcap(self.storage)
        try:
            yield from scan
        except OSError as err:
            raise LogError(f"could not read {self.storage}: {err.strerror or err}") from err
        except Exception as err:  # damaged bytes can break any decoder (zstd, lz4, bz2, sqlite)
            yield _End(False, f"stopped at a damaged record ({type(err).__name__}: {err})", -1)

    def _resolve_mcap(self) -> None:
        """MCAP channels point at schemas (stored with negative ids): give them type and text."""
        if self.format not in (LogFormat.MCAP, LogFormat.ROS2_MCAP):
            return
        schemas = {-cid: c for cid, c in self.connections.items() if cid < 0}
        for cid, conn in list(self.connections.items()):
            if cid >= 0 and (schema := schemas.get(int(conn.msgtype))) is not None:
                self.connections[cid] = conn._replace(
                    msgtype=schema.msgtype, msgdef=schema.msgdef, encoding=schema.encoding
                )

    def topics(self) -> list[TopicInfo]:
        """Every recovered topic with the number of messages recovered."""
        seen: dict[str, TopicInfo] = {}
        for conn in self.connections.values():
            if conn.cid >= 0 and conn.topic not in seen:
                count = self.counts.get(conn.topic, 0)
                seen[conn.topic] = TopicInfo(conn.topic, conn.msgtype, count)
        return list(seen.values())

    def messages(self, topics: Collection[str]) -> Iterator[tuple[str, str, int, bytes]]:
        """Topic, message type, log time (ns) and raw bytes of every recovered message."""
        wanted = {cid: c for cid, c in self.connections.items() if c.topic in topics and cid >= 0}
        for event in self._scan():
            if isinstance(event, _Msg) and (conn := wanted.get(event.cid)) is not None:
                yield conn.topic, conn.msgtype, event.log_ns, event.raw

    def loss_warning(self, read: dict[str, int]) -> str:
        """One sentence: why the log was scanned, what was recovered and what was lost."""
        total = sum(self.counts.values())
        text = f"{self.storage.name}: {self.reason}; scanned it instead: {self.end.detail}; "
        text += f"recovered {total} messages"
        if self.expected is not None:
            lost = {t: n - self.counts.get(t, 0) for t, n in self.expected.items()}
            lost = {t: n for t, n in lost.items() if n > 0}
            needed = {t: n for t, n in lost.items() if t in read}
            text += f", lost {sum(lost.values())} of the {sum(self.expected.values())} "
            text += "the bag metadata lists"
            if needed:
                text += " (" + ", ".join(f"{t}: {n}" for t, n in sorted(needed.items())) + ")"
        elif self.end.chunks_total:
            text += f" from {self.end.chunks_read} of {self.end.chunks_total} chunks"
            if self.end.lost_estimate > 0:
                text += f", lost about {self.end.lost_estimate} messages in the missing chunks"
        elif self.end.lost_estimate > 0:
            text += f", lost at least about {self.end.lost_estimate} messages in the cut record"
            text += " (what followed it is unknown)"
        elif not self.end.complete:
            text += ", the number lost is unknown"
        return text + "."
