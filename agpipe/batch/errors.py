"""Errors of the batch layer."""

from __future__ import annotations

from agpipe.errors import AgpipeError

__all__ = ["SchedulerError", "SchedulerLostError", "WorkerCrashError"]


class SchedulerError(AgpipeError, ConnectionError):
    """The Dask scheduler given with ``--scheduler`` cannot be reached."""


class SchedulerLostError(SchedulerError):
    """The connection to the Dask scheduler was lost in the middle of a batch (the scheduler
    died, or the network went down): the finished scenarios are kept, ``--resume`` finishes."""


class WorkerCrashError(AgpipeError, RuntimeError):
    """Scenario after scenario killed its worker process: the batch stops, keeping the results."""
