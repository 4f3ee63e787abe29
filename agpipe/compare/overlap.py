"""Is a run a run of this plan at all? The overlap check before any metric (pure).

A comparison only means something when the run was where and when the plan is. After the
alignment (:mod:`agpipe.compare.align`: positions in the plan's CRS, plan ``t_s = 0`` on the
run's clock), a pair is a **mismatch** when

* **time**: fewer than 2 of the run's position samples lie between plan time 0 and the run's
  end (the run ended before the plan starts, or ``--align`` put the plan after the run), or
* **space**: the run's first compared position is farther than ``tolerance_m`` from the plan
  at that time, or less than half of its compared track lies within ``tolerance_m`` of the
  planned path (horizontal distance to the polyline).

The run's last position is measured too (distance to the path); a run that starts on the plan
and follows it but ends away from it is not a mismatch but an incomplete run. Every distance is
in metres in the plan's CRS, horizontal; ``tolerance_m`` defaults to the progress-matching
window (:meth:`~agpipe.compare.metrics.MetricParams.window_m`: five plan cells, at least
20 m), because a run farther than that from the path cannot be matched to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agpipe.compare.align import AlignedRun
from agpipe.compare.inputs import PlannedPath
from agpipe.types import FloatArray

__all__ = ["Overlap", "check_overlap", "distance_to_path_m"]

_MAX_TRACK_SAMPLES = 2000  # the track share is judged on at most this many samples
_MIN_TRACK_SHARE = 0.5


@dataclass(frozen=True)
class Overlap:
    """The overlap of a run with its plan. ``ok`` False is a mismatch, ``reason`` says why
    (``kind`` ``time`` or ``space``). Distances in metres (NaN when not measured),
    ``track_share`` the fraction of the compared track within ``tolerance_m`` of the path."""

    ok: bool
    kind: str
    reason: str
    tolerance_m: float
    start_distance_m: float = math.nan
    end_distance_m: float = math.nan
    track_share: float = math.nan


def distance_to_path_m(plan: PlannedPath, x: FloatArray, y: FloatArray) -> FloatArray:
    """Horizontal distance (m) from each point to the planned polyline (any segment)."""
    a = np.column_stack([plan.x[:-1], plan.y[:-1]])
    d = np.column_stack([plan.x[1:], plan.y[1:]]) - a
    len2 = np.einsum("ij,ij->i", d, d)
    out = np.empty(len(x))
    pts = np.column_stack([x, y])
    for start in range(0, len(pts), 512):
        p = pts[start : start + 512]
        rel = p[:, None, :] - a[None, :, :]
        u = np.divide(
            np.einsum("nmk,mk->nm", rel, d),
            len2[None, :],
            out=np.zeros((len(p), len(a))),
            where=len2[None, :] > 0.0,
        )
        u = np.clip(u, 0.0, 1.0)
        diff = rel - u[:, :, None] * d[None, :, :]
        out[start : start + 512] = np.sqrt(np.einsum("nmk,nmk->nm", diff, diff)).min(axis=1)
    return out


def _km(value: float) -> str:
    return f"{value / 1000.0:,.1f} km" if value >= 10_000.0 else f"{value:,.0f} m"


def check_overlap(plan: PlannedPath, run: AlignedRun, tolerance_m: float) -> Overlap:
    """The overlap of the aligned ``run`` with ``plan`` (see the module docstring)."""
    keep = (run.t_s >= 0.0) & (run.t_s <= run.end_s)
    n = int(np.count_nonzero(keep))
    if n < 2:
        last = float(run.t_s[-1]) if len(run.t_s) else math.nan
        first = float(run.t_s[0]) if len(run.t_s) else math.nan
        if math.isfinite(last) and run.end_s < 0.0:
            why = (
                f"the run's positions end at plan time {run.end_s:.1f} s, before the plan starts "
                f"(the plan starts {run.time.offset_s:.1f} s after the run's first position; "
                "check --align)"
            )
        else:
            why = (
                f"only {n} position sample(s) between plan time 0 and the run's end (run spans "
                f"plan time {first:.1f} to {last:.1f} s; check --align)"
            )
        return Overlap(False, "time", f"mismatch in time: {why}", tolerance_m)
    t = run.t_s[keep]
    x, y = run.x[keep], run.y[keep]
    t_start = float(np.clip(t[0], 0.0, plan.duration_s))
    px, py = np.interp(t_start, plan.t_s, plan.x), np.interp(t_start, plan.t_s, plan.y)
    start_d = float(math.hypot(float(x[0] - px), float(y[0] - py)))
    pick = np.unique(np.linspace(0, n - 1, min(n, _MAX_TRACK_SAMPLES)).round().astype(np.int64))
    dist = distance_to_path_m(plan, x[pick], y[pick])
    share = float(np.mean(dist <= tolerance_m))
    end_d = float(distance_to_path_m(plan, x[-1:], y[-1:])[0])
    problems = []
    if not start_d <= tolerance_m:
        problems.append(f"it starts {_km(start_d)} from the plan")
    if not share >= _MIN_TRACK_SHARE:
        problems.append(
            f"{100 * share:.0f}% of its track is within {tolerance_m:g} m of the planned path "
            f"(median distance {_km(float(np.median(dist)))}, needs "
            f"{100 * _MIN_TRACK_SHARE:.0f}%)"
        )
    if problems:
        if not end_d <= tolerance_m:
            problems.append(f"it ends {_km(end_d)} from the planned path")
        reason = (
            f"mismatch in space: {'; '.join(problems)} (tolerance {tolerance_m:g} m in the "
            f"plan's CRS, position from {run.source.value}); this run is not a run of this plan"
        )
        return Overlap(False, "space", reason, tolerance_m, start_d, end_d, share)
    return Overlap(True, "", "", tolerance_m, start_d, end_d, share)
