"""Batch planning: a scenario CSV planned on local cores or a Dask cluster, resumable."""

from __future__ import annotations

from agpipe.batch.errors import SchedulerError, SchedulerLostError, WorkerCrashError
from agpipe.batch.executor import DaskPool, ProcessPool, TaskFunction, WorkerPool, local_cores
from agpipe.batch.loop import BatchObserver, BatchOptions, BatchReport, RowOutcome, run_batch
from agpipe.batch.results import InputHasher, ResultStore, StoredResult, mcap_path, rrd_path
from agpipe.batch.scenarios import (
    OPTIONAL_COLUMNS,
    REQUIRED_COLUMNS,
    ScenarioRow,
    read_scenarios,
)
from agpipe.batch.tasks import ScenarioTask, TaskOutcome, TaskTiming, run_scenario_task

__all__ = [
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "BatchObserver",
    "BatchOptions",
    "BatchReport",
    "DaskPool",
    "InputHasher",
    "ProcessPool",
    "ResultStore",
    "RowOutcome",
    "ScenarioRow",
    "ScenarioTask",
    "SchedulerError",
    "SchedulerLostError",
    "StoredResult",
    "TaskFunction",
    "TaskOutcome",
    "TaskTiming",
    "WorkerCrashError",
    "WorkerPool",
    "local_cores",
    "mcap_path",
    "read_scenarios",
    "rrd_path",
    "run_batch",
    "run_scenario_task",
]
