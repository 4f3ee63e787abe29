"""An MCAP file written atomically through the Foxglove SDK, on its own ``foxglove.Context``."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import foxglove
import foxglove.channel as foxglove_channel
from foxglove.mcap import MCAPWriteOptions, MCAPWriter

from agpipe.outputs._files import atomic_path

__all__ = ["McapTarget", "open_mcap_atomic"]


class McapTarget:
    """An MCAP file being written (see :func:`open_mcap_atomic`).

    Create typed channels on ``context``; create JSON or pre-encoded channels with
    :meth:`channel`, which the target releases when the file closes; write metadata with
    ``writer.write_metadata``.
    """

    def __init__(self, context: foxglove.Context, writer: MCAPWriter) -> None:
        self.context = context
        self.writer = writer
        self._channels: list[foxglove.Channel] = []

    def channel(
        self,
        topic: str,
        *,
        schema: dict[str, Any] | foxglove.Schema,
        message_encoding: str | None = None,
    ) -> foxglove.Channel:
        """A channel on this file: a JSON schema (dict) gives a JSON channel; a
        ``foxglove.Schema`` needs ``message_encoding`` (e.g. ``"protobuf"``)."""
        channel = foxglove.Channel(
            topic, schema=schema, message_encoding=message_encoding, context=self.context
        )
        self._channels.append(channel)
        return channel

    def release(self) -> None:
        """Close this file's generic channels and drop them from the SDK's process-wide
        registry, which would otherwise keep every channel of every file alive."""
        registry = getattr(foxglove_channel, "_channels_by_id", None)
        for channel in self._channels:
            channel.close()
            if isinstance(registry, dict):
                registry.pop(channel.id(), None)
        self._channels.clear()


@contextlib.contextmanager
def open_mcap_atomic(path: Path) -> Iterator[McapTarget]:
    """Open an MCAP writer on a fresh ``foxglove.Context`` that writes into memory; the bytes
    replace ``path`` (atomically) only when the body finishes. If the body raises, nothing is
    left at ``path`` beyond what was there before. agpipe writes the file, not the SDK, so a
    full disk or a name too long is one OSError naming the file (the SDK would print an error
    line per message and fail later with a message that names no file)."""
    buffer = io.BytesIO()
    ctx = foxglove.Context()
    # One compression thread per file: batch workers already run in parallel.
    options = MCAPWriteOptions(compression_threads=0)
    try:
        writer = foxglove.open_mcap(buffer, context=ctx, writer_options=options)
    except Exception as err:
        raise OSError(f"Could not open an MCAP writer for {path}: {err}.") from err
    target = McapTarget(context=ctx, writer=writer)
    try:
        yield target
    except BaseException:
        writer.close()
        target.release()
        raise
    try:
        writer.close()
    except Exception as err:
        raise OSError(f"Could not finish MCAP {path}: {err}.") from err
    finally:
        target.release()
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getbuffer())
