"""Bag writers of the simulator: time-merged streams into a ROS1 bag, a ROS2 sqlite3 bag or a
ROS2 MCAP bag, written to a temporary name and renamed into place.
"""

from __future__ import annotations

import heapq
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from enum import StrEnum
from pathlib import Path

from agpipe.errors import LogError
from agpipe.files import publish_dir
from agpipe.simulate.sensors import RosTypes, Stream

__all__ = ["BagFormat", "write_bag"]


class BagFormat(StrEnum):
    """Bag formats the simulator writes."""

    ROS1 = "ros1"
    ROS2_SQLITE = "ros2-sqlite"
    ROS2_MCAP = "ros2-mcap"


def _tagged(index: int, stream: Stream) -> Iterator[tuple[int, int, bytes]]:
    """(stamp ns, stream index, payload) of every message; sorts by time, then stream."""
    for stamp, payload in zip(stream.stamps.tolist(), stream.payloads, strict=True):
        yield stamp, index, payload


def write_bag(
    fmt: BagFormat,
    out: Path,
    ros: RosTypes,
    streams: list[Stream],
    custom_data: dict[str, str],
    overwrite: bool,
    compress: bool,
    progress: Callable[[int, int], None] | None,
) -> None:
    """Write the streams merged in time order (ties: stream order) to a temporary bag next to
    ``out``, then rename it into place; nothing is left behind on failure."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag1 import WriterError as WriterError1
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.rosbag2 import WriterError as WriterError2

    total = sum(len(s.stamps) for s in streams)
    merged = heapq.merge(*(_tagged(i, s) for i, s in enumerate(streams)))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmpdir = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    target = tmpdir / out.name
    try:
        writer: Writer1 | Writer2
        if fmt is BagFormat.ROS1:
            writer = Writer1(target)
            if compress:
                writer.set_compression(Writer1.CompressionFormat.LZ4)
        else:
            mcap = fmt is BagFormat.ROS2_MCAP
            plugin = StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3
            writer = Writer2(target, version=8, storage_plugin=plugin)
            if compress:
                # zstd chunks inside the MCAP file; per-message zstd in sqlite3.
                mode = CompressionMode.STORAGE if mcap else CompressionMode.MESSAGE
                writer.set_compression(mode, CompressionFormat.ZSTD)
        with writer:
            conns = [
                writer.add_connection(s.topic, s.msgtype, typestore=ros.store) for s in streams
            ]
            if isinstance(writer, Writer2):
                for key, value in custom_data.items():
                    writer.set_custom_data(key, value)
            for done, (stamp, which, payload) in enumerate(merged, start=1):
                writer.write(conns[which], stamp, payload)
                if progress is not None and (done % 2000 == 0 or done == total):
                    progress(done, total)
        if (out.exists() or out.is_symlink()) and not overwrite:
            raise LogError(f"{out} already exists; not overwriting (use overwrite)")
        publish_dir(target, out)  # a bag file (ROS1) or a bag folder (ROS2)
    except LogError:
        raise
    except (WriterError1, WriterError2, OSError) as err:
        reason = os.strerror(err.errno) if isinstance(err, OSError) and err.errno else err
        raise LogError(f"could not write the {fmt.value} bag {out}: {reason}") from err
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
