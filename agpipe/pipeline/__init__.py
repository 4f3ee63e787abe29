"""Declarative pipelines (``pipelines/*.toml``): a typed stage graph and a runner that skips
stages whose inputs and parameters have not changed."""

from agpipe.pipeline.runner import (
    STATE_NAME,
    PipelineReport,
    StageOutcome,
    StageStatus,
    hash_path,
    run_pipeline,
    stage_fingerprint,
)
from agpipe.pipeline.spec import (
    InputItem,
    PipelineSpec,
    StageSpec,
    load_pipeline,
    params_from_dict,
    pipeline_from_dict,
)
from agpipe.pipeline.stages import STAGE_KINDS, Slot, StageKind, StepContext

__all__ = [
    "STAGE_KINDS",
    "STATE_NAME",
    "InputItem",
    "PipelineReport",
    "PipelineSpec",
    "Slot",
    "StageKind",
    "StageOutcome",
    "StageSpec",
    "StageStatus",
    "StepContext",
    "hash_path",
    "load_pipeline",
    "params_from_dict",
    "pipeline_from_dict",
    "run_pipeline",
    "stage_fingerprint",
]
