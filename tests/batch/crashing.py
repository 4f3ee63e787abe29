"""A task function for the crash tests: a worker that gets a scenario named ``boom*`` dies."""

from __future__ import annotations

import os
import signal

from agpipe.batch import ScenarioTask, TaskOutcome, run_scenario_task


def kill_worker_on_boom(task: ScenarioTask) -> TaskOutcome:
    """Like :func:`run_scenario_task`, but SIGKILL the worker process for ``boom*`` ids."""
    if task.scenario.scenario_id.startswith("boom"):
        os.kill(os.getpid(), signal.SIGKILL)
    return run_scenario_task(task)
