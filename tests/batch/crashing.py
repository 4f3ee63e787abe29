"""A task function for the crash tests: the worker that gets scenario ``boom`` dies."""

from __future__ import annotations

import os
import signal

from agpipe.batch import ScenarioTask, TaskOutcome, run_scenario_task


def kill_worker_on_boom(task: ScenarioTask) -> TaskOutcome:
    """Like :func:`run_scenario_task`, but SIGKILL the worker process for scenario ``boom``."""
    if task.scenario.scenario_id == "boom":
        os.kill(os.getpid(), signal.SIGKILL)
    return run_scenario_task(task)
