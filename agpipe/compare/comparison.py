"""Compare one plan/run pair, or every pair of a runs CSV, and write the outputs.

:func:`compare_run` is ``agpipe compare --plan DIR --scenario ID --run PATH --out OUTDIR``:
``OUTDIR/metrics.parquet``, ``metrics.json``, ``compare.mcap``, ``compare.rrd``, ``report.md``
and its PNG plots. :func:`compare_batch` is ``agpipe compare --batch DIR --runs RUNS.csv``:
one folder per pair (``OUTDIR/<scenario_id>/``, the same files), and ``OUTDIR/metrics.parquet``,
``metrics.json`` and ``report.md`` over all pairs; a pair that fails is a row with status
``error`` and its reason, and the other pairs go on.

The runs CSV has the columns ``scenario_id`` and ``run`` (a recorded run or ingested run folder,
relative to the CSV), optionally ``align`` (auto | start | seconds) and ``dem`` (relative to the
CSV), and the informational ``format`` and ``duration_s`` (not used); any other column is an
error that lists the valid ones.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agpipe.compare.align import AlignedRun, AlignParams, TimeRequest, align_run
from agpipe.compare.inputs import PlannedPath, load_run_streams, read_planned_path
from agpipe.compare.metrics import CompareMetrics, Comparison, MetricParams, compute_metrics
from agpipe.compare.overlap import Overlap, check_overlap
from agpipe.compare.replay import write_compare_viewer
from agpipe.compare.report import (
    error_row,
    metrics_row,
    mismatch_row,
    write_batch_report,
    write_metrics,
    write_mismatch_report,
    write_report,
)
from agpipe.csvfile import read_csv_table
from agpipe.errors import AgpipeError, DemError, ScenarioError
from agpipe.outputs.parquet import safe_scenario_dir
from agpipe.outputs.timeline import DEFAULT_RATE_HZ
from agpipe.outputs.viewers import ViewerKind
from agpipe.types import Terrain

__all__ = [
    "RUNS_OPTIONAL_COLUMNS",
    "RUNS_REQUIRED_COLUMNS",
    "BatchCompareResult",
    "CompareOptions",
    "CompareResult",
    "PairOutcome",
    "RunPair",
    "compare_batch",
    "compare_pair",
    "compare_run",
    "read_runs_csv",
]

RUNS_REQUIRED_COLUMNS = ("scenario_id", "run")
RUNS_OPTIONAL_COLUMNS = ("align", "dem", "format", "duration_s")


@dataclass(frozen=True)
class CompareOptions:
    """How to compare: alignment and metric settings, the ingest profile of recorded runs,
    which files to write, and the playback rate (Hz) of the viewer files: the plan and the run
    are both sampled on one grid at ``rate_hz``."""

    align: TimeRequest = field(default_factory=TimeRequest)
    align_params: AlignParams = field(default_factory=AlignParams)
    metric_params: MetricParams = field(default_factory=MetricParams)
    profile: str = "auto"
    write_mcap: bool = True
    write_rrd: bool = True
    write_report: bool = True
    rate_hz: float = DEFAULT_RATE_HZ


@dataclass(frozen=True, eq=False)
class PairOutcome:
    """A compared pair in memory (nothing written): the plan, the aligned run, its overlap
    with the plan, the metrics (``None`` for a mismatch: a run that is not a run of this plan
    gets no metrics) and the terrain for the viewers (``None`` when no DEM could be read,
    with a note, or for a mismatch)."""

    plan: PlannedPath
    run: AlignedRun
    overlap: Overlap
    comparison: Comparison | None
    terrain: Terrain | None

    @property
    def status(self) -> str:
        """``ok`` or ``mismatch``."""
        return "ok" if self.comparison is not None else "mismatch"


@dataclass(frozen=True)
class CompareResult:
    """What :func:`compare_run` wrote: the metrics row and the files, in ``out_dir``.
    ``metrics`` is ``None`` for a mismatch (``status`` ``mismatch``, ``reason`` says why)."""

    scenario_id: str
    run: str
    out_dir: Path
    metrics: CompareMetrics | None
    row: dict[str, Any]
    files: tuple[Path, ...]

    @property
    def status(self) -> str:
        return str(self.row["status"])

    @property
    def reason(self) -> str:
        return str(self.row["reason"])


def _load_terrain(
    plan: PlannedPath, run: AlignedRun, dem: Path | None, plan_dir: Path
) -> tuple[Terrain | None, str]:
    from agpipe.terrain.dem import load_dem

    explicit = dem is not None
    path = dem if dem is not None else Path(plan.dem) if plan.dem else None
    if path is not None and not path.is_absolute() and not path.exists():
        path = plan_dir / path
    if path is None:
        return None, "no DEM given and the plan names none: the viewer files have no terrain"
    xs = [float(plan.x.min()), float(plan.x.max()), float(run.x.min()), float(run.x.max())]
    ys = [float(plan.y.min()), float(plan.y.max()), float(run.y.min()), float(run.y.max())]
    cell = plan.cell_size_m if math.isfinite(plan.cell_size_m) else 10.0
    try:
        terrain = load_dem(
            path,
            cell_size_m=cell if plan.crs_wkt is None else None,
            bounds=(min(xs), min(ys), max(xs), max(ys)),
            bounds_crs=plan.crs_wkt,
            margin_m=10.0 * cell,
        )
    except DemError as err:
        if explicit:
            raise
        return None, f"the plan's DEM could not be read ({err}): the viewer files have no terrain"
    return terrain, ""


def compare_pair(
    plan_dir: Path,
    scenario_id: str,
    run_path: Path,
    *,
    dem: Path | None = None,
    options: CompareOptions = CompareOptions(),
    ingested: Path | None = None,
) -> PairOutcome:
    """Read, align and compare one pair without writing anything; a run that does not
    overlap the plan (:mod:`agpipe.compare.overlap`) gets no metrics."""
    plan = read_planned_path(plan_dir, scenario_id)
    streams = load_run_streams(run_path, profile=options.profile, ingested=ingested)
    run = align_run(plan, streams, options.align, options.align_params)
    overlap = check_overlap(plan, run, options.metric_params.overlap_m(plan.cell_size_m))
    if not overlap.ok:
        return PairOutcome(plan, run, overlap, None, None)
    comparison = compute_metrics(plan, run, options.metric_params)
    terrain, note = _load_terrain(plan, run, dem, plan_dir)
    if note:
        m = comparison.metrics
        metrics = dataclasses.replace(m, notes=(*m.notes, note))
        comparison = dataclasses.replace(comparison, metrics=metrics)
    return PairOutcome(plan, run, overlap, comparison, terrain)


def _write_mismatch(
    out_dir: Path, pair: PairOutcome, run_label: str, options: CompareOptions
) -> tuple[dict[str, Any], list[Path]]:
    row = mismatch_row(pair.plan.scenario_id, run_label, pair.plan, pair.run, pair.overlap)
    files = list(write_metrics(out_dir, [row], [()], {"alignment": str(options.align)}))
    if options.write_report:
        names = [f.name for f in files]
        files.append(
            write_mismatch_report(
                out_dir, pair.plan, pair.run, pair.overlap, run_label=run_label, files=names
            )
        )
    return row, files


def _write_pair(
    out_dir: Path, pair: PairOutcome, run_label: str, options: CompareOptions
) -> tuple[dict[str, Any], list[Path]]:
    if pair.comparison is None:
        return _write_mismatch(out_dir, pair, run_label, options)
    comparison = pair.comparison
    files: list[Path] = []
    meta = {"run": run_label}
    rate = options.rate_hz
    for wanted, kind in (
        (options.write_mcap, ViewerKind.MCAP),
        (options.write_rrd, ViewerKind.RRD),
    ):
        if wanted:
            files.append(
                write_compare_viewer(
                    kind,
                    out_dir / f"compare.{kind.value}",
                    plan=pair.plan,
                    run=pair.run,
                    comparison=comparison,
                    terrain=pair.terrain,
                    metadata=meta,
                    rate_hz=rate,
                )
            )
    row = metrics_row(pair.plan.scenario_id, run_label, pair.plan, pair.run, comparison.metrics)
    files += write_metrics(
        out_dir, [row], [comparison.metrics.switches], {"alignment": str(options.align)}
    )
    if options.write_report:
        names = [f.name for f in files]
        files.append(
            write_report(out_dir, pair.plan, pair.run, comparison, run_label=run_label, files=names)
        )
    return row, files


def compare_run(
    plan_dir: Path,
    scenario_id: str,
    run_path: Path,
    out_dir: Path,
    *,
    dem: Path | None = None,
    options: CompareOptions = CompareOptions(),
    ingested: Path | None = None,
    run_label: str | None = None,
) -> CompareResult:
    """Compare scenario ``scenario_id`` of ``plan_dir`` with the run at ``run_path`` and write
    the outputs into ``out_dir`` (see the module docstring)."""
    pair = compare_pair(
        plan_dir, scenario_id, run_path, dem=dem, options=options, ingested=ingested
    )
    label = run_label or str(run_path)
    out_dir.mkdir(parents=True, exist_ok=True)
    row, files = _write_pair(out_dir, pair, label, options)
    metrics = pair.comparison.metrics if pair.comparison is not None else None
    return CompareResult(scenario_id, label, out_dir, metrics, row, tuple(files))


@dataclass(frozen=True)
class RunPair:
    """One row of a runs CSV (``line`` 1-based, the header is line 1); ``error`` is set for a
    row that cannot be compared."""

    line: int
    scenario_id: str
    run: Path
    run_label: str
    align: TimeRequest | None = None
    dem: Path | None = None
    error: str = ""


def read_runs_csv(path: Path) -> list[RunPair]:
    """The pairs of a runs CSV. A file-level problem (unreadable, no header, unknown or missing
    column, no rows) raises one :class:`ScenarioError` naming the file."""
    table = read_csv_table(path, "runs CSV", ScenarioError)
    header = table.columns
    if not any(header):
        raise ScenarioError(f"{path}: empty file (expected a header with scenario_id, run)")
    valid = RUNS_REQUIRED_COLUMNS + RUNS_OPTIONAL_COLUMNS
    unknown = [c for c in header if c not in valid]
    if unknown:
        raise ScenarioError(
            f"{path}: unknown column(s) {', '.join(unknown)}; valid columns: {', '.join(valid)}"
        )
    missing = [c for c in RUNS_REQUIRED_COLUMNS if c not in header]
    if missing:
        raise ScenarioError(f"{path}: missing column(s) {', '.join(missing)}")
    base = path.parent
    pairs: list[RunPair] = []
    for line, cells, problem in table.records:
        if not problem and not any(c.strip() for c in cells):
            continue
        if problem:
            pairs.append(RunPair(line, "", Path(), "", error=problem))
            continue
        if len(cells) != len(header):
            pairs.append(
                RunPair(
                    line,
                    cells[0].strip() if cells else "",
                    Path(),
                    "",
                    error=f"line {line}: {len(cells)} cells, header has {len(header)}",
                )
            )
            continue
        values = {h: c.strip() for h, c in zip(header, cells, strict=True)}
        sid, run_text = values["scenario_id"], values["run"]
        problems = []
        if not sid:
            problems.append("scenario_id is empty")
        if not run_text:
            problems.append("run is empty")
        align = None
        if values.get("align"):
            try:
                align = TimeRequest.parse(values["align"])
            except AgpipeError as err:
                problems.append(str(err))
        dem = Path(os.path.normpath(base / values["dem"])) if values.get("dem") else None
        run = Path(os.path.normpath(base / run_text)) if run_text else Path()
        error = f"line {line}: {'; '.join(problems)}" if problems else ""
        pairs.append(RunPair(line, sid, run, run_text, align, dem, error))
    if not pairs:
        raise ScenarioError(f"{path}: no data rows")
    return pairs


@dataclass(frozen=True)
class BatchCompareResult:
    """The rows of ``OUTDIR/metrics.parquet`` in CSV order and each pair's folder ('' for a
    pair that failed before writing anything)."""

    out_dir: Path
    rows: tuple[dict[str, Any], ...]
    folders: tuple[str, ...]
    files: tuple[Path, ...] = field(default=())

    @property
    def n_failed(self) -> int:
        return sum(r["status"] != "ok" for r in self.rows)


def _folder_name(out_dir: Path, sid: str, used: set[str]) -> str:
    safe_scenario_dir(out_dir, sid)
    name, k = sid, 2
    while name in used:
        name, k = f"{sid}-{k}", k + 1
    used.add(name)
    return name


def compare_batch(
    plan_dir: Path,
    runs_csv: Path,
    out_dir: Path,
    *,
    options: CompareOptions = CompareOptions(),
    ingested: Path | None = None,
    on_pair: Callable[[RunPair, dict[str, Any]], None] | None = None,
) -> BatchCompareResult:
    """Compare every pair of ``runs_csv`` against the plan folder ``plan_dir`` (see the module
    docstring); the tables are rewritten after each pair, so an interrupted batch keeps the
    pairs it finished."""
    pairs = read_runs_csv(runs_csv)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    switches = []
    folders: list[str] = []
    used: set[str] = set()
    for pair in pairs:
        folder = ""
        sw: tuple[Any, ...] = ()
        if pair.error:
            row = error_row(pair.scenario_id, pair.run_label, pair.error)
        else:
            try:
                folder = _folder_name(out_dir, pair.scenario_id, used)
                pair_options = options
                if pair.align is not None:
                    pair_options = dataclasses.replace(options, align=pair.align)
                result = compare_run(
                    plan_dir,
                    pair.scenario_id,
                    pair.run,
                    out_dir / folder,
                    dem=pair.dem,
                    options=pair_options,
                    ingested=ingested,
                    run_label=pair.run_label,
                )
                row = result.row
                sw = result.metrics.switches if result.metrics is not None else ()
            except AgpipeError as err:
                row = error_row(pair.scenario_id, pair.run_label, f"line {pair.line}: {err}")
        rows.append(row)
        switches.append(sw)
        folders.append(folder)
        write_metrics(out_dir, rows, switches, {"runs_csv": str(runs_csv)})
        if on_pair is not None:
            on_pair(pair, row)
    files = list(write_metrics(out_dir, rows, switches, {"runs_csv": str(runs_csv)}))
    files.append(write_batch_report(out_dir, rows, folders))
    return BatchCompareResult(out_dir, tuple(rows), tuple(folders), tuple(files))
