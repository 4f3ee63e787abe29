"""Plans against real runs: time and space alignment, metrics, viewer files and reports."""

from agpipe.compare.align import (
    AlignedRun,
    AlignMode,
    AlignParams,
    PositionSource,
    TimeAlignment,
    TimeRequest,
    align_run,
)
from agpipe.compare.comparison import (
    BatchCompareResult,
    CompareOptions,
    CompareResult,
    PairOutcome,
    RunPair,
    compare_batch,
    compare_pair,
    compare_run,
    read_runs_csv,
)
from agpipe.compare.inputs import PlannedPath, RunStreams, load_run_streams, read_planned_path
from agpipe.compare.metrics import (
    CompareMetrics,
    CompareSeries,
    Comparison,
    MetricParams,
    SwitchEvent,
    SwitchMatch,
    compute_metrics,
)

__all__ = [
    "AlignMode",
    "AlignParams",
    "AlignedRun",
    "BatchCompareResult",
    "CompareMetrics",
    "CompareOptions",
    "CompareResult",
    "CompareSeries",
    "Comparison",
    "MetricParams",
    "PairOutcome",
    "PlannedPath",
    "PositionSource",
    "RunPair",
    "RunStreams",
    "SwitchEvent",
    "SwitchMatch",
    "TimeAlignment",
    "TimeRequest",
    "align_run",
    "compare_batch",
    "compare_pair",
    "compare_run",
    "compute_metrics",
    "load_run_streams",
    "read_planned_path",
    "read_runs_csv",
]
