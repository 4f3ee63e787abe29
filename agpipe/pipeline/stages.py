"""The steps a pipeline can run: plain functions with named inputs and outputs.

Each stage kind (``ingest``, ``calibrate``, ``plan-batch``, ``compare``, ``export``) is a
:class:`StageKind`: the names of its inputs and outputs, a frozen parameter dataclass, and a step
function called as ``step(params, context, **inputs, **outputs)`` with paths. A step calls the
Python API of the matching command (never a subprocess), writes only its outputs, and raises an
:class:`~agpipe.errors.AgpipeError` when it fails; it returns a one-line summary. Which stage
runs when, and whether it runs at all, is the runner's business (:mod:`agpipe.pipeline.runner`).
"""

from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agpipe.addresses import check_scheduler_address
from agpipe.csvfile import read_csv_table
from agpipe.errors import PipelineError, ScenarioError
from agpipe.files import atomic_path
from agpipe.ranges import CELL_SIZE_M, DISTANCE_M, PERCENTILE, WORKERS

__all__ = [
    "STAGE_KINDS",
    "CalibrateParams",
    "CompareStageParams",
    "ExportParams",
    "IngestParams",
    "InlinePool",
    "PlanBatchParams",
    "Slot",
    "StageKind",
    "StepContext",
]


@dataclass(frozen=True)
class Slot:
    """A named input or output. ``kind``: ``file``, ``dir`` or ``path`` (either); ``many``: a
    list of paths (inputs only); ``required``: must be given in the pipeline file."""

    name: str
    kind: str
    required: bool = True
    many: bool = False
    help: str = ""


@dataclass(frozen=True)
class StepContext:
    """What the runner tells a step: ``work_dir`` (a private scratch folder of the stage, kept
    between runs) and ``force`` (the user asked to re-run everything)."""

    stage: str
    work_dir: Path
    force: bool = False


@dataclass(frozen=True)
class StageKind:
    """One kind of stage. ``in_place``: the step updates its outputs where they are (it keeps
    its own atomic, resumable files) instead of writing fresh outputs that the runner moves
    into place only when the step succeeds."""

    name: str
    inputs: tuple[Slot, ...]
    outputs: tuple[Slot, ...]
    params: type[Any]
    step: Callable[..., str]
    in_place: bool = False
    help: str = ""


@dataclass(frozen=True)
class IngestParams:
    """``profile``: auto, ros, px4-ros2, ulog, ardupilot or a profile TOML path."""

    profile: str = "auto"


def ingest_step(
    params: IngestParams, context: StepContext, *, logs: tuple[Path, ...], runs: Path
) -> str:
    from agpipe.logs.parallel import ingest_paths

    result = ingest_paths(list(logs), runs, params.profile)
    result.raise_for_failures()
    return f"ingested {len(result.runs)} runs"


@dataclass(frozen=True)
class CalibrateParams:
    """``profile``: ingest profile for logs that are not ingested yet; ``percentile``: of the
    sustained angles that becomes an M-index limit (0: calibrate's default); ``drive_step_m``:
    the planner's grid step (0: the DEM's cell size); ``cell_size_m``: cell of a DEM without a
    CRS (0: none); ``resolution_m``: resample the DEM to this cell (0: as it is)."""

    profile: str = "auto"
    percentile: float = field(default=0.0, metadata={"range": PERCENTILE})
    drive_step_m: float = field(default=0.0, metadata={"range": CELL_SIZE_M, "or_zero": True})
    cell_size_m: float = field(default=0.0, metadata={"range": CELL_SIZE_M, "or_zero": True})
    resolution_m: float = field(default=0.0, metadata={"range": CELL_SIZE_M, "or_zero": True})


def calibrate_step(
    params: CalibrateParams,
    context: StepContext,
    *,
    runs: tuple[Path, ...],
    prior: Path | None,
    dem: Path | None,
    robot: Path,
    report: Path | None,
) -> str:
    from agpipe.calibration import CalibrationOptions, calibrate_paths

    options = CalibrationOptions(drive_step_m=params.drive_step_m or None)
    if params.percentile:
        options = dataclasses.replace(options, limit_percentile=params.percentile)
    output = calibrate_paths(
        list(runs),
        robot,
        prior=prior,
        dem=dem,
        report=report,
        profile=params.profile,
        options=options,
        cell_size_m=params.cell_size_m or None,
        resolution_m=params.resolution_m or None,
    )
    fitted = [e.name for e in output.result.energy.estimates if e.status == "fitted"]
    summary = f"calibrated from {len(output.result.runs)} runs"
    summary += (
        f" (fitted: {', '.join(fitted)})" if fitted else " (every energy parameter at its prior)"
    )
    if output.failures:
        summary += f"; {len(output.failures)} logs unreadable: {'; '.join(output.failures[:3])}"
    return summary


@dataclass(frozen=True)
class PlanBatchParams:
    """``workers``: local worker processes (0: all cores); ``scheduler``: a Dask scheduler
    address instead; ``in_process``: plan in the pipeline's own process (small batches, no
    start-up cost); ``mcap``/``rrd``: viewer files per scenario; ``allow_failed``: a row that is
    infeasible or an error does not fail the stage; ``risk``: ``agpipe plan-batch --risk`` (0:
    none)."""

    workers: int = field(default=0, metadata={"range": WORKERS, "or_zero": True})
    scheduler: str = field(default="", metadata={"check": check_scheduler_address})
    in_process: bool = False
    mcap: bool = True
    rrd: bool = False
    allow_failed: bool = False
    risk: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.risk < 1.0:
            raise ValueError(f"risk = {self.risk}: expected 0 (none) or a probability below 1")


class InlinePool:
    """A :class:`~agpipe.batch.executor.WorkerPool` that runs each task in this process when it
    is submitted (one at a time; no isolation from a crashing task)."""

    description = "this process"
    capacity = 1

    def submit(self, task: Any) -> cf.Future[Any]:
        from agpipe.batch.tasks import run_scenario_task

        future: cf.Future[Any] = cf.Future()
        try:
            future.set_result(run_scenario_task(task))
        except Exception as err:
            future.set_exception(err)
        return future

    def worker_lost(self, err: BaseException) -> bool:
        return False

    def lost(self) -> str | None:
        return None

    def close(self, *, cancel: bool) -> None:
        return None


def _scenarios_with_robot(scenarios: Path, robot: Path, work: Path) -> Path:
    """A copy of the scenario CSV whose ``robot`` column is ``robot`` on every row and whose
    ``dem`` paths are absolute (so the copy can live elsewhere)."""
    table = read_csv_table(scenarios, "scenario CSV", PipelineError, multiline_cells=True)
    header = list(table.columns)
    bad = [rec.problem for rec in table.records if rec.problem]
    if bad:
        raise PipelineError(f"{scenarios}: {bad[0]}")
    rows = [dict(zip(header, rec.cells, strict=False)) for rec in table.records]
    if not rows:
        raise PipelineError(f"{scenarios}: no scenario rows")
    if "robot" not in header:
        header.append("robot")
    base = scenarios.parent.absolute()
    for row in rows:
        if row.get("dem"):
            row["dem"] = os.path.normpath(base / row["dem"])
        row["robot"] = str(robot.absolute())
    work.mkdir(parents=True, exist_ok=True)
    out = work / "scenarios.csv"
    # A name of its own per writer: two runs sharing a work folder must not collide.
    with atomic_path(out) as tmp, tmp.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=header, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return out


def plan_batch_step(
    params: PlanBatchParams,
    context: StepContext,
    *,
    scenarios: Path,
    robot: Path | None,
    plans: Path,
) -> str:
    from agpipe.batch import BatchOptions, DaskPool, ProcessPool, local_cores, run_batch

    csv_path = scenarios
    if robot is not None:
        csv_path = _scenarios_with_robot(scenarios, robot, context.work_dir)
    factory: Callable[[], Any]
    if params.in_process:
        factory = InlinePool
    elif params.scheduler:
        factory = lambda: DaskPool(params.scheduler)  # noqa: E731
    else:
        factory = lambda: ProcessPool(params.workers or local_cores())  # noqa: E731
    options = BatchOptions(
        resume=not context.force,
        write_mcap=params.mcap,
        write_rrd=params.rrd,
        risk=params.risk or None,
    )
    report = run_batch(csv_path, plans, factory, options)
    counts = ", ".join(f"{v} {k}" for k, v in report.counts().items())
    if report.interrupted:
        raise PipelineError(f"plan-batch was interrupted ({counts}); run again to finish")
    bad = [r for r in report.rows if r.status != "ok"]
    if bad and not params.allow_failed:
        first = "; ".join(f"{r.scenario_id}: {r.status}: {r.reason}" for r in bad[:3])
        raise PipelineError(
            f"{len(bad)} of {report.total} scenarios are not ok ({first}); set "
            "params.allow_failed = true to go on without them"
        )
    return f"{report.total} scenarios: {counts}"


def _check_align(text: str) -> None:
    from agpipe.compare.align import TimeRequest

    TimeRequest.parse(text)


@dataclass(frozen=True)
class CompareStageParams:
    """``align``: auto, start or seconds; ``position``: auto, odometry or gnss;
    ``goal_tolerance_m``: metres from the goal that count as arrived (0: one plan cell);
    ``profile``: ingest profile of runs not found in ``ingested``; ``mcap``/``rrd``: viewer
    files per pair; ``allow_failed``: a pair that cannot be compared does not fail the stage."""

    align: str = field(default="auto", metadata={"check": _check_align})
    position: str = field(default="auto", metadata={"choices": ("auto", "odometry", "gnss")})
    goal_tolerance_m: float = field(default=0.0, metadata={"range": DISTANCE_M})
    profile: str = "auto"
    mcap: bool = True
    rrd: bool = True
    allow_failed: bool = False


def compare_step(
    params: CompareStageParams,
    context: StepContext,
    *,
    plans: Path,
    runs: Path,
    ingested: Path | None,
    compare: Path,
) -> str:
    from agpipe.compare.align import AlignParams, TimeRequest
    from agpipe.compare.comparison import CompareOptions, compare_batch
    from agpipe.compare.metrics import MetricParams

    options = CompareOptions(
        align=TimeRequest.parse(params.align),
        align_params=AlignParams(position=params.position),
        metric_params=MetricParams(goal_tolerance_m=params.goal_tolerance_m or None),
        profile=params.profile,
        write_mcap=params.mcap,
        write_rrd=params.rrd,
    )
    result = compare_batch(plans, runs, compare, options=options, ingested=ingested)
    failed = [r for r in result.rows if r["status"] != "ok"]
    if failed and not params.allow_failed:
        first = "; ".join(f"{r['scenario_id']}: {r['reason']}" for r in failed[:3])
        raise PipelineError(f"{len(failed)} of {len(result.rows)} pairs failed: {first}")
    return f"compared {len(result.rows) - len(failed)} of {len(result.rows)} pairs"


@dataclass(frozen=True)
class ExportParams:
    """Which viewer files to write per ok or infeasible scenario: ``rrd`` and/or ``mcap``."""

    rrd: bool = True
    mcap: bool = False


def export_step(params: ExportParams, context: StepContext, *, plans: Path, viewers: Path) -> str:
    from agpipe.batch.export import write_stored_viewers
    from agpipe.outputs.parquet import read_summary, safe_scenario_dir
    from agpipe.outputs.viewers import ViewerKind
    from agpipe.scenario import TerrainCache

    try:
        summary = read_summary(plans)
    except ScenarioError as err:
        raise PipelineError(str(err)) from err
    cache = TerrainCache()
    written = 0
    viewers.mkdir(parents=True, exist_ok=True)
    kinds = [
        k for k, wanted in ((ViewerKind.RRD, params.rrd), (ViewerKind.MCAP, params.mcap)) if wanted
    ]
    for row in summary:
        sid = str(row["scenario_id"])
        if row["status"] == "error":
            continue
        safe_scenario_dir(viewers, sid)
        write_stored_viewers(plans, sid, {k: viewers / f"{sid}.{k.value}" for k in kinds}, cache)
        written += 1
    return f"wrote viewer files for {written} scenarios"


def _slots(*slots: Slot) -> tuple[Slot, ...]:
    return slots


STAGE_KINDS: Mapping[str, StageKind] = {
    kind.name: kind
    for kind in (
        StageKind(
            "ingest",
            _slots(Slot("logs", "path", many=True, help="logs or folders of logs")),
            _slots(Slot("runs", "dir", help="ingest output folder")),
            IngestParams,
            ingest_step,
            help="agpipe ingest",
        ),
        StageKind(
            "calibrate",
            _slots(
                Slot("runs", "path", many=True, help="ingested folders or logs"),
                Slot("prior", "file", required=False, help="prior robot TOML"),
                Slot("dem", "file", required=False, help="DEM under the tracks"),
            ),
            _slots(
                Slot("robot", "file", help="calibrated robot TOML"),
                Slot("report", "dir", required=False, help="report folder"),
            ),
            CalibrateParams,
            calibrate_step,
            help="agpipe calibrate",
        ),
        StageKind(
            "plan-batch",
            _slots(
                Slot("scenarios", "file", help="scenario CSV"),
                Slot("robot", "file", required=False, help="robot TOML for every row"),
            ),
            _slots(Slot("plans", "dir", help="plan folder")),
            PlanBatchParams,
            plan_batch_step,
            in_place=True,
            help="agpipe plan-batch",
        ),
        StageKind(
            "compare",
            _slots(
                Slot("plans", "dir", help="plan folder"),
                Slot("runs", "file", help="runs CSV: scenario_id, run"),
                Slot("ingested", "dir", required=False, help="ingest output with the runs"),
            ),
            _slots(Slot("compare", "dir", help="comparison folder")),
            CompareStageParams,
            compare_step,
            help="agpipe compare --batch",
        ),
        StageKind(
            "export",
            _slots(Slot("plans", "dir", help="plan folder")),
            _slots(Slot("viewers", "dir", help="folder of .rrd / .mcap files")),
            ExportParams,
            export_step,
            help="agpipe export-rerun",
        ),
    )
}
