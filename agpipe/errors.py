"""One error tree for agpipe.

Every error names the file, row, key or topic it is about. Each class also inherits the built-in
exception that fits, so callers that only know the standard library can still catch it.
"""

from __future__ import annotations

__all__ = [
    "AgpipeError",
    "CalibrationError",
    "ConfigError",
    "DemError",
    "LogError",
    "PipelineError",
    "PlanningError",
    "ScenarioError",
]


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
