"""The log source protocol, and :func:`open_log`, which picks the reader for a log's format."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from typing import Protocol

from agpipe.errors import LogError
from agpipe.logs.dataflash import DataFlashSource
from agpipe.logs.formats import LogFormat, LogPath
from agpipe.logs.mavlink import TlogSource
from agpipe.logs.profiles import Profile
from agpipe.logs.rosbag import BagSource
from agpipe.logs.tables import TableSource
from agpipe.logs.topics import ReadResult, TopicInfo, TopicRequest
from agpipe.logs.ulog import ULogSource

__all__ = ["LogSource", "open_log"]


class LogSource(Protocol):
    """An open robot log: its topics, its metadata, and a columnar read of some topics."""

    @property
    def log(self) -> LogPath:
        """The log this source reads."""
        ...

    def topics(self) -> list[TopicInfo]:
        """The topics of the log (for ULog: the logged messages of interest, instance 0)."""
        ...

    def simulated(self) -> bool:
        """True when the log's metadata says it was written by a simulator."""
        ...

    def read(self, requests: Sequence[TopicRequest]) -> ReadResult:
        """Read the requested topics only, in one pass over the log."""
        ...

    def close(self) -> None:
        """Release the files."""
        ...


def open_log(
    log: LogPath, interest: Collection[str] | None = None, profile: Profile | None = None
) -> LogSource:
    """Open ``log`` with the reader of its format (rosbags for bags and MCAP, pyulog for ULog,
    pymavlink for ArduPilot DataFlash and MAVLink tlogs,
    :class:`~agpipe.logs.tables.TableSource` for CSV and Parquet telemetry).

    ``interest`` names the ULog messages worth parsing (``None``: all); bags list every topic
    from their index, and DataFlash and tlog readers decode only what :meth:`LogSource.read`
    asks for, so it does not apply to them. A table is read through ``profile`` (a
    table profile: its columns and time). Raises :class:`~agpipe.errors.LogError` naming the
    file when it cannot be read at all.
    """
    if log.format.is_bag:
        return BagSource(log)
    if log.format.is_table:
        if profile is None or profile.table is None:
            raise LogError(f"{log.path}: a telemetry table needs a table profile (base = table)")
        return TableSource(log, profile)
    if log.format is LogFormat.DATAFLASH:
        return DataFlashSource(log)
    if log.format is LogFormat.TLOG:
        return TlogSource(log)
    return ULogSource(log, interest)
