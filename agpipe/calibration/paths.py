"""``agpipe calibrate`` as one call: logs or ingested folders in, robot file and report out.

:func:`calibrate_paths` does the I/O around :func:`~agpipe.calibration.calibrate_runs`: it
ingests the logs that are not ingested yet (into a temporary folder), loads the DEM, writes the
robot TOML atomically with :func:`agpipe.config.save_robot` and, when asked, the report folder.
The CLI and the pipeline's calibrate stage both use it.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agpipe.calibration.calibrate import CalibrationResult, calibrate_runs
from agpipe.calibration.dataset import collect_runs
from agpipe.calibration.fleet.configurations import read_runs_csv
from agpipe.calibration.records import CalibrationOptions, RunStreams
from agpipe.calibration.report.markdown import write_report
from agpipe.calibration.report.results_json import write_calibration_json
from agpipe.config import load_robot, save_robot
from agpipe.logs import IngestFailure, LogPath, RunRecord, resolve_profile
from agpipe.run_facts import RunsMap
from agpipe.terrain import load_dem

__all__ = ["CalibrationOutput", "calibrate_paths"]


@dataclass(frozen=True, eq=False)
class CalibrationOutput:
    """What :func:`calibrate_paths` wrote, the result, and the logs that could not be read."""

    robot_path: Path
    report_path: Path | None
    result: CalibrationResult
    failures: tuple[str, ...]
    warnings: tuple[str, ...] = ()  # e.g. runs the runs CSV has no row for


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
    holdout: Sequence[Path] = (),
    runs_csv: Path | None = None,
    runs_map: RunsMap | None = None,
    pool: Callable[[], Any] | None = None,
) -> CalibrationOutput:
    """Calibrate from ``paths`` (logs, folders of logs, or ingest output folders) and write the
    robot TOML ``out`` and, with ``report``, the report folder.

    ``holdout`` logs are screened and predicted with the fit, never fitted on; ``runs_csv``
    gives per-run facts (``run_id``, ``mass_kg`` or ``payload_kg``), read through ``runs_map``
    (default: a table profile's ``[runs]`` map when ``profile`` is one, else agpipe's columns).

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
    if runs_map is None and runs_csv is not None:
        runs_map = _profile_runs_map(profile)
    masses = read_runs_csv(runs_csv, prior_robot, runs_map) if runs_csv is not None else None
    with tempfile.TemporaryDirectory(prefix="agpipe-calibrate-") as work:
        stage("reading logs")
        runs, failures = collect_runs(paths, Path(work) / "fit", profile, on_log=on_log, pool=pool)
        held: list[RunStreams] = []
        if holdout:
            held, more = collect_runs(
                holdout, Path(work) / "holdout", profile, on_log=on_log, pool=pool
            )
            failures += more
        (runs, unmatched), (held, more_unmatched) = (
            _with_masses(runs, masses),
            _with_masses(held, masses),
        )
        stage(f"fitting {len(runs)} runs")
        result = calibrate_runs(
            runs,
            prior_robot,
            options,
            terrain=terrain,
            prior_source=str(prior) if prior is not None else "",
            holdout=held,
        )
    written = save_robot(result.robot, out)
    report_path = None
    if report is not None:
        stage("writing the report")
        report_path = write_report(result, report, str(written))
        write_calibration_json(result, report)
    warnings: list[str] = []
    if unmatched or more_unmatched:
        names = [*unmatched, *more_unmatched]
        listed = ", ".join(names[:10]) + (f" and {len(names) - 10} more" if len(names) > 10 else "")
        warnings.append(
            f"{runs_csv}: no row for {len(names)} runs, which keep the prior's mass: {listed}"
        )
    return CalibrationOutput(written, report_path, result, tuple(failures), tuple(warnings))


def _profile_runs_map(profile: str) -> RunsMap | None:
    """The ``[runs]`` map of a table profile file, if ``profile`` names one."""
    chosen = resolve_profile(profile)
    if chosen is None or chosen.table is None or chosen.table.runs is None:
        return None
    return chosen.table.runs


def _with_masses(
    runs: list[RunStreams], masses: dict[str, float] | None
) -> tuple[list[RunStreams], list[str]]:
    """Each run with its mass from the runs CSV (matched by run id, log file name or stem), and
    the ids of the runs it has no row for (``masses`` None: no runs CSV)."""
    if masses is None:
        return runs, []
    out, unmatched = [], []
    for run in runs:
        name = Path(run.source).name if run.source else ""
        for key in (run.run_id, name, Path(name).stem if name else ""):
            if key and key in masses:
                run = dataclasses.replace(run, mass_kg=masses[key])
                break
        else:
            unmatched.append(run.run_id)
        out.append(run)
    return out, unmatched
