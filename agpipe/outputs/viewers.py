"""One entry point for a plan's viewer file, Foxglove MCAP or Rerun recording, by kind.

``agpipe plan``, ``plan-batch``, ``export-rerun`` and the pipeline's export stage all write a
plan's viewer files; they name the kind (:class:`ViewerKind`) and call
:func:`write_plan_viewer`, so the arguments the two writers share are passed in one place.
The writers are imported on first use: a command that writes no viewer file does not load the
Foxglove or Rerun SDK.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from enum import StrEnum
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from agpipe.outputs._scene import PlanView, plan_view
from agpipe.outputs.timeline import DEFAULT_RATE_HZ
from agpipe.types import Plan

if TYPE_CHECKING:
    from agpipe.outputs.foxglove import TerrainScene
    from agpipe.outputs.rerun import TerrainMeshes
    from agpipe.planning.graph import PlanningGrid

__all__ = ["PlanView", "ViewerKind", "plan_view", "write_plan_viewer"]


class ViewerKind(StrEnum):
    """A plan viewer file: ``mcap`` (Foxglove) or ``rrd`` (Rerun); the value is the suffix."""

    MCAP = "mcap"
    RRD = "rrd"


def write_plan_viewer(
    kind: ViewerKind,
    path: Path,
    plan: Plan,
    grid: PlanningGrid,
    *,
    scenario_id: str,
    metadata: Mapping[str, str],
    rate_hz: float = DEFAULT_RATE_HZ,
    scene: TerrainScene | None = None,
    view: PlanView | None = None,
    meshes: TerrainMeshes | None = None,
) -> Path:
    """Write ``plan`` over the terrain and layers of ``grid`` as the viewer file ``kind`` at
    ``path`` (atomically) and return it: :func:`agpipe.outputs.foxglove.write_plan_mcap` or
    :func:`agpipe.outputs.rerun.write_plan_rrd`, whose docstrings say what each holds.
    ``metadata`` goes into the file's ``agpipe`` record; ``scene`` (the Foxglove terrain
    messages of ``grid``, reused across the plans of one DEM) is used by the MCAP writer only,
    ``meshes`` (its Rerun terrain meshes, likewise) by the .rrd writer only; ``view``
    (:func:`plan_view`, at ``rate_hz``) is the drawn path when both files are written."""
    writer: Callable[..., Path]
    if kind is ViewerKind.MCAP:
        from agpipe.outputs.foxglove import write_plan_mcap

        writer = partial(write_plan_mcap, scene=scene)
    else:
        from agpipe.outputs.rerun import write_plan_rrd

        writer = partial(write_plan_rrd, meshes=meshes)
    return writer(
        path,
        scenario_id=scenario_id,
        plan=plan,
        terrain=grid.terrain,
        layers=grid.layers,
        metadata=metadata,
        rate_hz=rate_hz,
        view=view,
    )
