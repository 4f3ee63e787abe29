"""Robot log ingest: ROS1, ROS2 (sqlite3, mcap), MCAP, PX4 ULog, ArduPilot DataFlash and MAVLink
telemetry logs into canonical Parquet."""

from agpipe.logs.formats import Discovered, LogFormat, LogPath, detect_format, discover_logs
from agpipe.logs.ingest import IngestFailure, RunRecord, ingest_log, resolve_profile
from agpipe.logs.ingested import read_run, read_runs
from agpipe.logs.modes import ModeInference
from agpipe.logs.parallel import IngestResult, ingest_paths
from agpipe.logs.profile_file import ProfileDocument, load_profile, profile_from_dict
from agpipe.logs.profiles import (
    BUILTIN_PROFILES,
    STREAMS,
    Profile,
    SlotOptions,
    SlotSpec,
    builtin_profile,
)
from agpipe.logs.sources import LogSource, open_log
from agpipe.logs.topics import FieldSource, RawTopic, ReadResult, TopicInfo, TopicRequest

__all__ = [
    "BUILTIN_PROFILES",
    "STREAMS",
    "Discovered",
    "FieldSource",
    "IngestFailure",
    "IngestResult",
    "LogFormat",
    "LogPath",
    "LogSource",
    "ModeInference",
    "Profile",
    "ProfileDocument",
    "RawTopic",
    "ReadResult",
    "RunRecord",
    "SlotOptions",
    "SlotSpec",
    "TopicInfo",
    "TopicRequest",
    "builtin_profile",
    "detect_format",
    "discover_logs",
    "ingest_log",
    "ingest_paths",
    "load_profile",
    "open_log",
    "profile_from_dict",
    "read_run",
    "read_runs",
    "resolve_profile",
]
