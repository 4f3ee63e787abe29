"""Which files are robot logs, what format each one is, and the content hash of a log.

A log is one ROS1 ``.bag`` file, one ROS2 bag folder (``metadata.yaml`` beside its sqlite3 or
mcap storage files), one bare ``.mcap`` file, one PX4 ``.ulg`` file, one ArduPilot DataFlash
``.bin`` file or one MAVLink telemetry log (``.tlog``); with a table profile, also
one ``.csv`` or ``.parquet`` telemetry table (a CSV has no magic bytes, so CSV files count as
logs only when the profile reads tables). Folders given on the command line are searched
recursively; a ROS2 bag folder is one log and is not searched further.
"""

from __future__ import annotations

import hashlib
import os
from enum import StrEnum
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from agpipe.errors import LogError

__all__ = [
    "Discovered",
    "LogFormat",
    "LogPath",
    "content_hash",
    "detect_format",
    "discover_logs",
    "log_files",
]

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DATAFLASH_MAGIC = b"\xa3\x95\x80"  # the header of the first FMT record
_MAVLINK_STX = (0xFE, 0xFD)  # MAVLink 1 and 2 start bytes, after a tlog's 8-byte time stamp
_PARQUET_MAGIC = b"PAR1"
_SUFFIXES = (".bag", ".mcap", ".ulg", ".bin", ".tlog")
_TABLE_SUFFIXES = (".csv", ".parquet")
_INGEST_INDEX = "runs.parquet"  # an agpipe ingest output folder: its tables are not telemetry
_EXPECTED = (
    "a ROS1 .bag, a ROS2 bag folder (metadata.yaml), a .mcap, a PX4 .ulg, an ArduPilot "
    "DataFlash .bin or a MAVLink .tlog"
)


class LogFormat(StrEnum):
    """Container format of a log, as written to ``runs.parquet``."""

    ROS1 = "ros1"
    ROS2_SQLITE3 = "ros2-sqlite3"
    ROS2_MCAP = "ros2-mcap"
    MCAP = "mcap"
    ULOG = "ulog"
    DATAFLASH = "dataflash"
    TLOG = "tlog"
    CSV = "csv"
    PARQUET = "parquet"

    @property
    def is_bag(self) -> bool:
        """True for the formats read with rosbags."""
        return self not in (
            LogFormat.ULOG, LogFormat.DATAFLASH, LogFormat.TLOG, LogFormat.CSV, LogFormat.PARQUET
        )  # fmt: skip

    @property
    def is_table(self) -> bool:
        """True for telemetry tables (CSV, Parquet), read through a table profile."""
        return self in (LogFormat.CSV, LogFormat.PARQUET)


class LogPath(NamedTuple):
    """One log: its path (a file, or the folder of a ROS2 bag) and its format."""

    path: Path
    format: LogFormat


def _magic(path: Path, size: int) -> bytes:
    try:
        with path.open("rb") as fh:
            return fh.read(size)
    except OSError as err:
        raise LogError(f"could not read {path}: {err.strerror or err}") from err


_METADATA: dict[tuple[str, int, int], dict[str, Any]] = {}


def read_ros2_metadata(folder: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a ROS2 bag folder's ``metadata.yaml``,
    parsed once per file version (path, size, mtime) with PyYAML's C loader: format detection
    and the reader both need it, and rosbags' pure-Python YAML parse costs a tenth of a
    second a bag. A problem is one LogError line naming the file."""
    meta = folder / "metadata.yaml"
    try:
        st = meta.stat()
        key = (str(meta.resolve()), st.st_size, st.st_mtime_ns)
        if key not in _METADATA:
            loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
            data = yaml.load(meta.read_bytes(), Loader=loader)
            info = data["rosbag2_bagfile_information"]
            if not isinstance(info, dict):
                raise TypeError("rosbag2_bagfile_information is not a mapping")
            if len(_METADATA) > 64:
                _METADATA.clear()
            _METADATA[key] = info
    except (OSError, yaml.YAMLError, KeyError, TypeError, UnicodeDecodeError) as err:
        text = " ".join(str(err).split())  # YAML errors span lines: one line for the terminal
        raise LogError(f"{meta}: not a readable ROS2 bag metadata file ({text})") from err
    return _METADATA[key]


def _ros2_storage(folder: Path) -> LogFormat:
    storage = read_ros2_metadata(folder).get("storage_identifier")
    if storage == "sqlite3":
        return LogFormat.ROS2_SQLITE3
    if storage == "mcap":
        return LogFormat.ROS2_MCAP
    raise LogError(
        f"{folder}: ROS2 storage {storage!r} is not supported (expected sqlite3 or mcap)"
    )


def _table_format(path: Path, tables: bool) -> LogFormat:
    if not tables:
        raise LogError(
            f"{path}: a telemetry table is read through a table profile (--profile FILE with "
            'base = "table", see docs/ingest.md)'
        )
    head = _magic(path, len(_PARQUET_MAGIC))
    if not head:
        raise LogError(f"{path}: the file is empty, not a telemetry table")
    if path.suffix.lower() == ".csv":
        return LogFormat.CSV
    if head != _PARQUET_MAGIC:
        raise LogError(f"{path}: not a Parquet file (its first bytes are {head!r})")
    return LogFormat.PARQUET


def detect_format(path: Path, tables: bool = False) -> LogFormat:
    """The format of the log at ``path``, checked against the file's magic bytes.

    ``tables``: the profile reads telemetry tables, so ``.csv`` and ``.parquet`` files are logs.
    Raises :class:`LogError` naming the file when it is not one of the supported formats.
    """
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            return _ros2_storage(path)
        raise LogError(f"{path}: a folder without metadata.yaml is not a ROS2 bag")
    if not path.exists():
        raise LogError(f"{path}: no such file or folder")
    suffix = path.suffix.lower()
    if suffix in _TABLE_SUFFIXES:
        return _table_format(path, tables)
    checks = {
        ".bag": (_ROS1_MAGIC, LogFormat.ROS1, "ROS1 bag"),
        ".mcap": (_MCAP_MAGIC, LogFormat.MCAP, "MCAP file"),
        ".ulg": (_ULOG_MAGIC, LogFormat.ULOG, "PX4 ULog"),
        ".bin": (_DATAFLASH_MAGIC, LogFormat.DATAFLASH, "ArduPilot DataFlash log"),
    }
    if suffix == ".tlog":
        head = _magic(path, 9)
        if not head:
            raise LogError(f"{path}: the file is empty, not a MAVLink telemetry log")
        if len(head) < 9 or head[8] not in _MAVLINK_STX:
            raise LogError(
                f"{path}: not a MAVLink telemetry log (no MAVLink start byte after its first "
                f"8-byte time stamp: {head[:9]!r})"
            )
        return LogFormat.TLOG
    if suffix not in checks:
        kind = suffix or "(no suffix)"
        raise LogError(f"{path}: unknown log format {kind!r}; expected {_EXPECTED}")
    magic, fmt, what = checks[suffix]
    head = _magic(path, len(magic))
    if not head:
        raise LogError(f"{path}: the file is empty, not a {what}")
    if head != magic:
        raise LogError(f"{path}: not a {what} (its first bytes are {head[:8]!r})")
    return fmt


def _walk(folder: Path, found: list[Path], tables: bool) -> None:
    if (folder / "metadata.yaml").exists():
        found.append(folder)
        return
    if tables and (folder / _INGEST_INDEX).is_file():
        return
    try:
        entries = sorted(folder.iterdir())
    except OSError as err:
        raise LogError(f"could not list {folder}: {err.strerror or err}") from err
    for entry in entries:
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            _walk(entry, found, tables)
        elif entry.suffix.lower() in _SUFFIXES or (
            tables and entry.suffix.lower() in _TABLE_SUFFIXES
        ):
            found.append(entry)


class Discovered(NamedTuple):
    """The logs found, and the files inside searched folders that looked like logs but are not."""

    logs: list[LogPath]
    rejected: list[tuple[Path, LogError]]


def discover_logs(paths: list[Path], tables: bool = False) -> Discovered:
    """Every log named by ``paths`` (files, ROS2 bag folders, or folders searched recursively);
    with ``tables`` (a table profile) also ``.csv`` and ``.parquet`` telemetry files, outside
    folders that ``agpipe ingest`` wrote.

    A file or bag folder named explicitly must be a supported log, else :class:`LogError`.
    Inside searched folders only files with a log suffix and folders with ``metadata.yaml`` are
    considered; one of those that is not a readable log (empty, bad magic) is listed in
    ``rejected`` so that the other logs can still be ingested. A path that does not exist, or a
    folder with no log at all, is a :class:`LogError`.
    """
    if not paths:
        raise LogError(f"no input paths given; expected {_EXPECTED}")
    found = Discovered([], [])
    seen: set[Path] = set()
    for path in paths:
        try:
            os.stat(path)
        except FileNotFoundError:
            raise LogError(f"{path}: no such file or folder") from None
        except OSError as err:  # a name too long, a symlink loop, no permission
            raise LogError(f"{path}: {err.strerror or err}") from err
        explicit = not path.is_dir() or (path / "metadata.yaml").exists()
        candidates = [path]
        if not explicit:
            candidates = []
            _walk(path, candidates, tables)
            if not candidates:
                expected = f"{_EXPECTED}, or .csv/.parquet tables" if tables else _EXPECTED
                raise LogError(f"{path}: no robot logs found in this folder; expected {expected}")
        for candidate in candidates:
            try:
                key = candidate.resolve()
            except (OSError, RuntimeError) as err:  # RuntimeError: a loop (Python < 3.13)
                loop = LogError(f"{candidate}: cannot be resolved ({err})")
                if explicit:
                    raise loop from err
                found.rejected.append((candidate, loop))
                continue
            if key in seen:
                continue
            seen.add(key)
            try:
                found.logs.append(LogPath(candidate, detect_format(candidate, tables)))
            except LogError as err:
                if explicit:
                    raise
                found.rejected.append((candidate, err))
    return found


def log_files(log: LogPath) -> list[Path]:
    """The files that make up ``log`` (for a ROS2 bag: metadata.yaml and its storage files)."""
    if log.path.is_dir():
        return sorted(p for p in log.path.iterdir() if p.is_file() and not p.name.startswith("."))
    return [log.path]


def content_hash(log: LogPath) -> str:
    """SHA-256 (hex) over the bytes of the log's files, each prefixed by its name."""
    digest = hashlib.sha256()
    for file in log_files(log):
        if log.path.is_dir():
            digest.update(file.name.encode() + b"\0")
        try:
            with file.open("rb") as fh:
                while block := fh.read(1 << 20):
                    digest.update(block)
        except OSError as err:
            raise LogError(f"could not read {file}: {err.strerror or err}") from err
    return digest.hexdigest()
