"""``agpipe calibrate`` as one call: logs or ingested folders in, robot file and report out.

:func:`calibrate_paths` does the I/O around :func:`~agpipe.calibration.calibrate_runs`: it
ingests the logs that are not ingested yet (into a temporary folder), loads the DEM, writes the
robot TOML atomically with :func:`agpipe.config.save_robot` and, when asked, the report folder.
The CLI and the pipeline's calibrate stage both use it.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agpipe.calibration.calibrate import CalibrationResult, calibrate_runs
from agpipe.calibration.dataset import collect_runs
from agpipe.calibration.records import CalibrationOptions
from agpipe.calibration.report import write_report
from agpipe.config import load_robot, save_robot
from agpipe.logs import IngestFailure, LogPath, RunRecord
from agpipe.terrain import load_dem

__all__ = ["CalibrationOutput", "calibrate_paths"]


@dataclass(frozen=True, eq=False)
class CalibrationOutput:
    """What :func:`calibrate_paths` wrote, the result, and the logs that could not be read."""

    robot_path: Path
    report_path: Path | None
    result: CalibrationResult
    failures: tuple[str, ...]


def calibrate_paths(
    paths: Sequence[Path],
    out: Path,
    *,
    prior: Path | None = None,
    dem: Path | None = None,
    report: Path | None = None,
    profile: str = "auto",
    options: CalibrationOptions | None = None,
    cell_size_m: float | None = None,
    resolution_m: float | None = None,
    on_log: Callable[[LogPath, RunRecord | IngestFailure], None] | None = None,
    on_stage: Callable[[str], None] | None = None,
    pool: Callable[[], Any] | None = None,
) -> CalibrationOutput:
    """Calibrate from ``paths`` (logs, folders of logs, or ingest output folders) and write the
    robot TOML ``out`` and, with ``report``, the report folder.

    Raises :class:`~agpipe.errors.ConfigError` for a bad prior,
    :class:`~agpipe.errors.DemError` for a bad DEM and
    :class:`~agpipe.errors.CalibrationError` when no run could be read; a log that cannot be
    read is listed in ``failures`` and the others are used.
    """
    stage = on_stage or (lambda _text: None)
    prior_robot = load_robot(prior)
    terrain = None
    if dem is not None:
        stage(f"loading {dem.name}")
        terrain = load_dem(dem, cell_size_m=cell_size_m, resolution_m=resolution_m)
    with tempfile.TemporaryDirectory(prefix="agpipe-calibrate-") as work:
        stage("reading logs")
        runs, failures = collect_runs(paths, Path(work), profile, on_log=on_log, pool=pool)
        stage(f"fitting {len(runs)} runs")
        result = calibrate_runs(
            runs,
            prior_robot,
            options,
            terrain=terrain,
            prior_source=str(prior) if prior is not None else "",
        )
    written = save_robot(result.robot, out)
    report_path = None
    if report is not None:
        stage("writing the report")
        report_path = write_report(result, report, str(written))
    return CalibrationOutput(written, report_path, result, tuple(failures))
