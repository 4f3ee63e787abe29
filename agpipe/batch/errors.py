"""Errors of the batch layer."""

from __future__ import annotations

from agpipe.errors import AgpipeError

__all__ = ["SchedulerError"]


class SchedulerError(AgpipeError, ConnectionError):
    """The Dask scheduler given with ``--scheduler`` cannot be reached."""
