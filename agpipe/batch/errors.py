"""Errors of the batch layer."""

from __future__ import annotations

from agpipe.errors import AgpipeError

__all__ = ["SchedulerError", "WorkerCrashError"]


class SchedulerError(AgpipeError, ConnectionError):
    """The Dask scheduler given with ``--scheduler`` cannot be reached."""


class WorkerCrashError(AgpipeError, RuntimeError):
    """Scenario after scenario killed its worker process: the batch stops, keeping the results."""
