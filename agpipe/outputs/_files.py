"""Atomic file replacement and the run metadata written into every viewer file."""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from agpipe.files import atomic_path
from agpipe.types import Plan, Terrain

__all__ = ["atomic_path", "json_safe", "package_versions", "run_metadata"]

_VERSIONED = ("agpipe", "numpy", "foxglove-sdk", "mcap", "rerun-sdk", "rasterio")


def package_versions(names: Sequence[str] = _VERSIONED) -> dict[str, str]:
    """Installed versions of the distributions ``names`` (default: agpipe and the libraries
    that shape its outputs); ``not installed`` for a missing one."""
    return {name: _version(name) for name in names}


@functools.cache
def _version(name: str) -> str:
    # Looked up once per process: reading a distribution's metadata takes milliseconds, and
    # every viewer file of a batch records the same versions.
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def json_safe(value: Any) -> Any:
    """``value`` with non-finite floats as ``None`` and unknown objects as ``str``, so that
    ``json.dumps(..., allow_nan=False)`` accepts it."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if hasattr(value, "item"):  # numpy scalar
        return json_safe(value.item())
    return str(value)


def _dumps(value: Any) -> str:
    return json.dumps(json_safe(value), allow_nan=False, sort_keys=True)


def run_metadata(
    *,
    scenario_id: str,
    plan: Plan,
    terrain: Terrain,
    extra: Mapping[str, str],
    facts: Mapping[str, str],
) -> dict[str, str]:
    """The ``agpipe`` metadata record: scenario, plan summary, parameters, terrain, versions.

    ``facts`` are writer-specific entries (time convention, downsampling, ...); ``extra`` are
    the caller's entries. A key of ``extra`` that collides with a reserved key is an error.
    """
    grid = terrain.grid
    wp = plan.waypoints
    record: dict[str, str] = {
        "scenario_id": scenario_id,
        "planner": plan.planner,
        "status": plan.status.value,
        "reason": plan.reason,
        "n_waypoints": str(0 if wp is None else len(wp)),
        "n_switches": str(plan.n_switches),
        "energy_j": repr(plan.energy_j),
        "duration_s": repr(plan.duration_s),
        "soc_final": repr(plan.soc_final),
        "soc_min": repr(plan.soc_min),
        "parameters": _dumps(plan.metadata),
        "stats": _dumps(
            {
                "expansions": plan.stats.expansions,
                "phase_times_s": dict(plan.stats.phase_times_s),
                "n_phases": plan.stats.n_phases,
                "extra": dict(plan.stats.extra),
                "plan_time_s": plan.plan_time_s,
            }
        ),
        "terrain_source": terrain.source,
        "terrain_notes": _dumps(list(terrain.notes)),
        "terrain_shape": f"{grid.rows}x{grid.cols}",
        "cell_size_m": repr(grid.cell_size_m),
        "crs": grid.crs or "",
        "versions": _dumps(package_versions()),
    }
    record.update(facts)
    clash = sorted(set(extra) & set(record))
    if clash:
        raise ValueError(f"metadata keys {clash} are reserved by the agpipe record")
    for key, val in extra.items():
        if not isinstance(key, str) or not isinstance(val, str):
            raise TypeError(f"metadata must map str to str, got {key!r}: {val!r}")
    record.update(extra)
    return record
