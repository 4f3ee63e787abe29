"""One error tree for agpipe.

Every error names the file, row, key or topic it is about. Each class also inherits the built-in
exception that fits, so callers that only know the standard library can still catch it.

Each layer that calls a reader or writer library (rasterio, rosbags, mcap, pyulog, pyarrow,
tomllib) has one boundary that turns whatever that library raises into the error of its layer,
naming the file; anything else that escapes is a bug, which the CLI reports as an internal
error (exit status 3) with the place its traceback was saved.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = [
    "AgpipeError",
    "CalibrationError",
    "ConfigError",
    "DemError",
    "ExitStatus",
    "LogError",
    "OutputError",
    "PipelineError",
    "PlanningError",
    "ScenarioError",
]


class ExitStatus(IntEnum):
    """What the exit status of every ``agpipe`` command means (one meaning each)."""

    OK = 0
    NOT_OK = 1  # a plan is infeasible, or some batch rows / logs / stages are not ok
    BAD_INPUT = 2  # a bad file, option or output path: the ``error:`` line names it
    INTERNAL = 3  # a bug: one line, and the file the traceback was saved to
    INTERRUPTED = 130  # Ctrl-C (SIGINT), as a shell reports 128 + 2


class AgpipeError(Exception):
    """Root of every error agpipe raises on purpose."""


class ConfigError(AgpipeError, ValueError):
    """A robot parameter file, profile or pipeline file has a bad key or value."""


class DemError(AgpipeError, ValueError):
    """A DEM cannot be opened, has no usable CRS, or the requested window holds no valid cell."""


class LogError(AgpipeError, OSError):
    """A robot log cannot be read, or has none of the streams a profile asks for."""


class CalibrationError(AgpipeError, ValueError):
    """Calibration cannot run on the given runs (not: one parameter is unidentifiable)."""


class PlanningError(AgpipeError, ValueError):
    """A planning request is malformed (start outside the DEM, unknown planner, ...)."""


class ScenarioError(AgpipeError, ValueError):
    """A scenario row of a batch CSV is malformed."""


class PipelineError(AgpipeError, RuntimeError):
    """A pipeline definition is malformed or one of its stages failed."""


class OutputError(AgpipeError, OSError):
    """An output path cannot be used (an existing file where a folder is needed, no write
    permission, a read-only or virtual file system), or a write into it failed."""
