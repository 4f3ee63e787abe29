"""ROS1 bags, ROS2 bags (sqlite3, mcap) and bare MCAP files, read with rosbags.

Message definitions come from the log itself (no ROS install). Only the requested topics are
read; per message the loop deserialises with rosbags and calls one compiled getter
(:mod:`agpipe.logs.extract`). A log rosbags refuses (index gone, file cut short) is scanned
instead by :class:`~agpipe.logs.salvage.SalvagedLog`, which reports what was lost.
"""

from __future__ import annotations

import contextlib
import gc
import json
from collections.abc import Collection, Iterator, Sequence
from pathlib import Path
from typing import cast

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2.metadata import Metadata
from rosbags.typesys.store import Typestore

from agpipe.errors import LogError
from agpipe.logs.byte_readers import message_reader
from agpipe.logs.extract import ColumnBuffer, compile_request
from agpipe.logs.formats import LogFormat, LogPath, read_ros2_metadata
from agpipe.logs.salvage import SalvagedLog
from agpipe.logs.topics import RawTopic, ReadResult, TopicInfo, TopicRequest

__all__ = ["META_TOPIC", "BagSource"]

META_TOPIC = "/agpipe/meta"
"""ROS1 bags written by agpipe's simulator hold a std_msgs/String JSON document here."""

# Not only rosbags' own errors: its storage back-ends raise whatever damaged bytes provoke
# (sqlite's CorruptError, zstandard's ZstdError, UnicodeDecodeError in an MCAP schema,
# struct.error, ...). On opening, any of them sends the log to the scanner; while reading, any
# ends the read with a warning that says how many messages were read.
_READ_ERRORS = Exception


def _ros2_metadata(folder: Path) -> Metadata:
    """The ``rosbag2_bagfile_information`` of a ROS2 bag folder (rosbags' TypedDict)."""
    return cast("Metadata", read_ros2_metadata(folder))


def _mcap_metadata(path: Path) -> dict[str, dict[str, str]]:
    found: dict[str, dict[str, str]] = {}
    try:
        with path.open("rb") as fh:
            for record in make_reader(fh).iter_metadata():
                found[record.name] = dict(record.metadata)
    except (McapError, OSError, ValueError, EOFError):
        pass  # a damaged file keeps the metadata read before the damage
    return found


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while rows pile up: its passes over the growing lists
    of tuples cost about a tenth of the read and would free nothing (the rows hold no cycles)."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def _mcap_profile(path: Path) -> str:
    try:
        with path.open("rb") as fh:
            header = next(StreamReader(fh).records)
    except (McapError, OSError, StopIteration, ValueError):
        return "unreadable"
    return str(getattr(header, "profile", "unknown"))


class BagSource:
    """A bag or MCAP file opened with rosbags (or scanned, when rosbags cannot open it).

    ``batch_messages``: how many messages are collected as Python tuples before they are turned
    into numpy columns (memory against a little time).
    """

    def __init__(self, log: LogPath, batch_messages: int = 16384) -> None:
        self._log = log
        self._batch_messages = batch_messages
        self._reader: AnyReader | None = None
        self._salvage: SalvagedLog | None = None
        self._ros2: Metadata | None = None
        if log.path.is_dir():
            self._ros2 = _ros2_metadata(log.path)
        try:
            reader = AnyReader([log.path])
            reader.open()
            self._reader = reader
        except FileNotFoundError as err:
            raise LogError(f"{log.path}: {err}") from err
        except LogError:
            raise
        except _READ_ERRORS as err:
            if "Profile is not ros2" in str(err):
                raise LogError(
                    f"{log.path}: an MCAP file of profile {_mcap_profile(log.path)!r}; only ROS 2 "
                    "MCAP files (profile ros2, CDR messages) can be ingested"
                ) from err
            self._salvage = self._scan(str(err) or type(err).__name__)

    @property
    def log(self) -> LogPath:
        return self._log

    def _storage_file(self) -> Path:
        if not self._log.path.is_dir():
            return self._log.path
        listed = self._ros2.get("relative_file_paths", []) if self._ros2 else []
        files = [Path(p).name for p in listed]
        if len(files) != 1:
            raise LogError(
                f"{self._log.path}: rosbags cannot open the bag and a bag of {len(files)} "
                "storage files cannot be scanned"
            )
        return self._log.path / files[0]

    def _scan(self, reason: str) -> SalvagedLog:
        expected = None
        if self._ros2 is not None:
            expected = {
                t["topic_metadata"]["name"]: int(t["message_count"])
                for t in self._ros2.get("topics_with_message_count", [])
            }
        fmt = LogFormat.MCAP if self._log.format is LogFormat.ROS2_MCAP else self._log.format
        return SalvagedLog(self._storage_file(), fmt, f"unreadable by rosbags ({reason})", expected)

    def topics(self) -> list[TopicInfo]:
        if self._salvage is not None:
            return self._salvage.topics()
        assert self._reader is not None
        return [
            TopicInfo(name, info.msgtype or "", info.msgcount)
            for name, info in sorted(self._reader.topics.items())
        ]

    def simulated(self) -> bool:
        custom = (self._ros2.get("custom_data") if self._ros2 else None) or {}
        if str(custom.get("agpipe.simulated", "")).lower() == "true":
            return True
        if self._log.format in (LogFormat.MCAP, LogFormat.ROS2_MCAP):
            meta = self._salvage.metadata if self._salvage else _mcap_metadata(self._storage_file())
            if str(meta.get("agpipe", {}).get("simulated", "")).lower() == "true":
                return True
        return self._meta_topic_simulated()

    def _meta_topic_simulated(self) -> bool:
        meta = next((t for t in self.topics() if t.topic == META_TOPIC), None)
        if meta is None:
            return False
        store, ros1 = self._typestore()
        if meta.msgtype not in store.fielddefs:
            return False
        deserialize = store.deserialize_ros1 if ros1 else store.deserialize_cdr
        for _, _, raw in self._messages({META_TOPIC}):
            try:
                doc = json.loads(str(getattr(deserialize(raw, meta.msgtype), "data", "")))
            except Exception:  # a damaged metadata message says nothing
                continue
            if isinstance(doc, dict) and doc.get("simulated") in (True, "true"):
                return True
        return False

    def _typestore(self) -> tuple[Typestore, bool]:
        if self._salvage is not None:
            return self._salvage.typestore, self._salvage.ros1
        assert self._reader is not None
        return self._reader.typestore, not self._reader.is2

    def _messages(self, topics: Collection[str]) -> Iterator[tuple[str, int, bytes]]:
        """Topic, log time (ns) and raw bytes of the messages of ``topics``, in log order."""
        if self._salvage is not None:
            for topic, _, log_ns, raw in self._salvage.messages(topics):
                yield topic, log_ns, raw
            return
        assert self._reader is not None
        conns = [c for c in self._reader.connections if c.topic in topics]
        for conn, log_ns, raw in self._reader.messages(connections=conns):
            yield conn.topic, log_ns, raw

    def read(self, requests: Sequence[TopicRequest]) -> ReadResult:
        """One pass over the requested topics; problems become warnings, never exceptions."""
        store, _ = self._typestore()
        warnings: list[str] = []
        buffers: dict[str, ColumnBuffer] = {}
        for request in requests:
            if request.msgtype not in store.fielddefs:
                warnings.append(
                    f"{request.topic}: no message definition for {request.msgtype}; skipped"
                )
                continue
            buffers[request.topic] = ColumnBuffer(compile_request(request, store.fielddefs))
        try:
            with _gc_paused():
                self._loop(buffers)
        except LogError:
            raise
        except _READ_ERRORS as err:
            got = sum(len(b) for b in buffers.values())
            warnings.append(
                f"{self._log.path.name}: reading stopped after {got} messages, the rest of the "
                f"log is lost ({type(err).__name__}: {err})"
            )
        for topic, buffer in buffers.items():
            if buffer.failed:
                warnings.append(
                    f"{topic}: {buffer.failed} messages could not be deserialised; dropped"
                )
        if self._salvage is not None:
            counts = {t: len(b) for t, b in buffers.items()}
            warnings.append(self._salvage.loss_warning(counts))
        topics: dict[str, RawTopic] = {}
        for topic, buffer in buffers.items():
            request = buffer.compiled.request
            times, values, texts, stamp = buffer.finish()
            clock = "log time" if stamp is not None else "log time (no header stamp)"
            topics[request.slot] = RawTopic(
                request.slot,
                topic,
                request.msgtype,
                times,
                stamp,
                values,
                texts,
                buffer.compiled.resolved,
                clock,
            )
        return ReadResult(topics, tuple(warnings))

    def _loop(self, buffers: dict[str, ColumnBuffer]) -> None:
        """The hot loop: deserialise, call the compiled getter, append. Every
        ``batch_messages`` messages the rows become numpy columns, which bounds memory."""
        store, ros1 = self._typestore()
        # Messages are read from their bytes, only the requested fields (byte_readers.py).
        sinks = {
            t: (message_reader(b.compiled, store, ros1), b.times.append, b.rows.append, b)
            for t, b in buffers.items()
        }
        batch = self._batch_messages
        count = 0
        for topic, log_ns, raw in self._messages(sinks):
            read, add_time, add_row, buffer = sinks[topic]
            try:
                row = read(raw)
            except Exception:  # a corrupt message must not end the read
                buffer.failed += 1
                continue
            add_time(log_ns)
            add_row(row)
            count += 1
            if count == batch:
                count = 0
                for each in buffers.values():
                    each.flush()

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None
