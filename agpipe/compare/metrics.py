"""How far a run was from its plan: energy, SOC, cross-track, duration, switches (pure).

Everything here takes a :class:`~agpipe.compare.inputs.PlannedPath` and an
:class:`~agpipe.compare.align.AlignedRun` (already on the plan's time line and in its CRS) and
returns a :class:`Comparison`; nothing reads or writes files. ``docs/compare.md`` defines every
metric; in short:

* The part of the run compared is from plan ``t_s = 0`` to the run's last position sample.
* Progress along the plan: each run sample is matched to the nearest point of the planned path
  within ``match_window_m`` of path length ahead of the previous match (monotone, so a path that
  passes near itself is not short-cut). The run is *complete* when the last match is within
  ``goal_tolerance_m`` of the path's end and the last position within it of the goal; an
  incomplete run is compared with the plan up to the matched point (the *part flown*).
* ``energy_error_pct = 100 * (measured - predicted) / predicted`` at the end of that part.
  Measured energy integrates battery power, each sample's power covering the interval since the
  previous sample (what a fuel gauge reports); without power, SOC drop times the plan's capacity.
* ``cross_track_*``: horizontal distance from each run sample to the planned path near its
  matched progress. ``soc_rmse``: measured against predicted SOC at the same plan time.
* Modes: the plan charges the fold/unfold of a switch to the take-off and landing edges, which
  are flight edges, so measured ``transition`` energy counts as ``fly`` (and is also reported).
* The band: whether the measured energy and SOC stayed inside the plan's 90 % band
  (:mod:`agpipe.compare.band`), for a plan with one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from agpipe.compare.align import AlignedRun
from agpipe.compare.band import band_check
from agpipe.compare.inputs import PlannedPath
from agpipe.errors import ConfigError
from agpipe.types import FloatArray, SwitchKind

__all__ = [
    "CompareMetrics",
    "CompareSeries",
    "Comparison",
    "MetricParams",
    "SwitchEvent",
    "SwitchMatch",
    "compute_metrics",
    "cumulative_energy_j",
    "planned_power_w",
    "planned_switches",
    "real_switches",
    "track_progress",
]

_CHUNK = 2048


@dataclass(frozen=True)
class MetricParams:
    """``goal_tolerance_m`` (None: one plan cell), ``match_window_m`` (None: five cells, at
    least 20 m) and ``overlap_tolerance_m`` (None: the match window; how far from the plan a
    run may be before it is a mismatch, see :mod:`agpipe.compare.overlap`) in metres;
    ``match_step_s``: spacing of the samples the progress is tracked on, seconds."""

    goal_tolerance_m: float | None = None
    match_window_m: float | None = None
    match_step_s: float = 0.5
    overlap_tolerance_m: float | None = None

    def __post_init__(self) -> None:
        names = ("goal_tolerance_m", "match_window_m", "match_step_s", "overlap_tolerance_m")
        for name in names:
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"MetricParams.{name} = {value!r}: expected > 0")

    def tolerance_m(self, cell_size_m: float) -> float:
        if self.goal_tolerance_m is not None:
            return self.goal_tolerance_m
        return cell_size_m if math.isfinite(cell_size_m) and cell_size_m > 0 else 2.0

    def window_m(self, cell_size_m: float) -> float:
        if self.match_window_m is not None:
            return self.match_window_m
        cell = cell_size_m if math.isfinite(cell_size_m) and cell_size_m > 0 else 4.0
        return max(5.0 * cell, 20.0)

    def overlap_m(self, cell_size_m: float) -> float:
        if self.overlap_tolerance_m is not None:
            return self.overlap_tolerance_m
        return self.window_m(cell_size_m)


@dataclass(frozen=True)
class SwitchEvent:
    """A take-off (leaving drive) or landing (back to drive) at ``t_s`` (plan time line, s)
    and ``x``, ``y`` (m, plan CRS)."""

    kind: SwitchKind
    t_s: float
    x: float
    y: float


@dataclass(frozen=True)
class SwitchMatch:
    """The k-th planned switch of a kind against the k-th real one (NaN when the run has no
    such switch). ``distance_m`` horizontal, ``time_error_s`` real minus planned."""

    kind: SwitchKind
    planned: SwitchEvent
    real: SwitchEvent | None
    distance_m: float
    time_error_s: float


@dataclass(frozen=True)
class CompareMetrics:
    """One run against one plan. Energies J, times s, distances m, SOC in [0, 1], errors in
    percent of the prediction; NaN where the run lacks what a metric needs."""

    complete: bool
    completed_fraction: float
    duration_run_s: float
    duration_plan_s: float
    duration_error_s: float
    energy_measured_j: float
    energy_predicted_j: float
    energy_error_pct: float
    soc_rmse: float
    soc_final_measured: float
    soc_final_predicted: float
    cross_track_rmse_m: float
    cross_track_max_m: float
    drive_energy_measured_j: float
    drive_energy_predicted_j: float
    drive_energy_error_pct: float
    fly_energy_measured_j: float
    fly_energy_predicted_j: float
    fly_energy_error_pct: float
    transition_energy_measured_j: float
    n_switches_planned: int
    n_switches_real: int
    switch_distance_m: float
    switch_distance_max_m: float
    switch_time_error_s: float
    # The plan's predictive band against the run (agpipe.compare.band; NaN / "" without one).
    energy_predicted_p05_j: float = math.nan
    energy_predicted_p95_j: float = math.nan
    energy_in_band: str = ""
    soc_in_band_fraction: float = math.nan
    soc_final_in_band: str = ""
    switches: tuple[SwitchMatch, ...] = ()
    notes: tuple[str, ...] = ()

    def scalars(self) -> dict[str, Any]:
        """Every metric but ``switches`` and ``notes``, as plain Python values."""
        out = asdict(self)
        out.pop("switches")
        out.pop("notes")
        return out


@dataclass(frozen=True, eq=False)
class CompareSeries:
    """Per-sample series behind the metrics, on the plan's time line (s).

    ``t_s``/``cross_track_m``/``progress_m``: run position samples of the compared part.
    ``battery_t_s``: battery samples of the compared part with measured cumulative energy
    (J, from plan start), measured and predicted SOC and measured power (W).
    ``plan_power_t_s``/``plan_power_w``: the plan's power as steps (edge energy / edge time).
    """

    t_s: FloatArray
    cross_track_m: FloatArray
    progress_m: FloatArray
    battery_t_s: FloatArray
    energy_measured_j: FloatArray
    soc_measured: FloatArray
    soc_predicted: FloatArray
    power_measured_w: FloatArray
    plan_power_t_s: FloatArray
    plan_power_w: FloatArray


@dataclass(frozen=True, eq=False)
class Comparison:
    metrics: CompareMetrics
    series: CompareSeries
    end_plan_s: float = field(default=math.nan)


def _pct(measured: float, predicted: float) -> float:
    if not (math.isfinite(measured) and math.isfinite(predicted)) or predicted <= 0.0:
        return math.nan
    return 100.0 * (measured - predicted) / predicted


def cumulative_energy_j(
    t_s: FloatArray, power_w: FloatArray, soc: FloatArray, battery_j: float
) -> tuple[FloatArray, str]:
    """Measured energy (J) used since the first battery sample, at each sample, and how it was
    measured. Power covers the interval since the previous sample; non-finite power samples
    count as zero. Without any finite power: SOC drop times ``battery_j``; else all NaN."""
    n = len(t_s)
    if n == 0:
        return np.zeros(0), "no battery samples"
    finite = np.isfinite(power_w)
    if np.any(finite):
        dt = np.diff(t_s, prepend=t_s[0])
        e = np.cumsum(np.where(finite, power_w, 0.0) * dt)
        how = "integrated battery power"
        if not np.all(finite):
            how += f" ({int(np.count_nonzero(~finite))} samples without power counted as 0 W)"
        return np.asarray(e, np.float64), how
    good = np.isfinite(soc)
    if np.any(good) and math.isfinite(battery_j):
        s = np.interp(t_s, t_s[good], soc[good])
        return np.asarray((s[0] - s) * battery_j, np.float64), (
            f"SOC drop times the plan's capacity {battery_j / 3.6e6:.3f} kWh (no power logged)"
        )
    return np.full(n, np.nan), "neither power nor SOC logged"


def planned_power_w(plan: PlannedPath) -> tuple[FloatArray, FloatArray]:
    """Edge start times (s) and the power of each edge (W: edge energy over edge time)."""
    dt = np.diff(plan.t_s)
    de = np.diff(plan.energy_j)
    power = np.divide(de, dt, out=np.zeros_like(de), where=dt > 0.0)
    return plan.t_s[:-1].copy(), np.asarray(power, np.float64)


def _vertices(plan: PlannedPath, use_z: bool) -> FloatArray:
    cols = (plan.x, plan.y, plan.z) if use_z else (plan.x, plan.y)
    return np.column_stack(cols).astype(np.float64)


def _project(pts: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Distances (n, m) from points (n, k) to segments a->b (m, k) and the fraction along."""
    d = b - a
    len2 = np.einsum("ij,ij->i", d, d)
    rel = pts[:, None, :] - a[None, :, :]
    u = np.divide(
        np.einsum("nmk,mk->nm", rel, d),
        len2[None, :],
        out=np.zeros((len(pts), len(a))),
        where=len2[None, :] > 0.0,
    )
    u = np.clip(u, 0.0, 1.0)
    diff = rel - u[:, :, None] * d[None, :, :]
    return np.sqrt(np.einsum("nmk,nmk->nm", diff, diff)), u


def track_progress(
    vertices: FloatArray, points: FloatArray, window_m: float, back_m: float
) -> FloatArray:
    """Monotone progress (m of path length) of each point along the polyline ``vertices``.

    Each point is matched to the nearest point of the segments that overlap
    ``[s - back_m, s + window_m]`` of path length, ``s`` the previous progress (0 at first);
    progress never decreases.
    """
    seg = np.linalg.norm(np.diff(vertices, axis=0), axis=1)
    s_v = np.concatenate([[0.0], np.cumsum(seg)])
    a, b = vertices[:-1], vertices[1:]
    out = np.empty(len(points))
    s = 0.0
    for k, p in enumerate(points):
        mask = (s_v[1:] >= s - back_m) & (s_v[:-1] <= s + window_m)
        idx = np.flatnonzero(mask)
        dist, u = _project(p[None, :], a[idx], b[idx])
        j = int(np.argmin(dist[0]))
        s = max(s, float(s_v[idx[j]] + u[0, j] * seg[idx[j]]))
        out[k] = s
    return out


def _masked_cross_track(
    vertices_xy: FloatArray,
    s_v: FloatArray,
    points: FloatArray,
    progress: FloatArray,
    window_m: float,
) -> FloatArray:
    """Horizontal distance of each point to the segments within ``window_m`` of its progress."""
    a, b = vertices_xy[:-1], vertices_xy[1:]
    out = np.empty(len(points))
    for start in range(0, len(points), _CHUNK):
        sl = slice(start, start + _CHUNK)
        dist, _ = _project(points[sl], a, b)
        s = progress[sl, None]
        near = (s_v[None, 1:] >= s - window_m) & (s_v[None, :-1] <= s + window_m)
        out[sl] = np.where(near, dist, np.inf).min(axis=1)
    return out


def _time_at_progress(plan: PlannedPath, s_v: FloatArray, s: float) -> float:
    """Earliest plan time (s) at path length ``s`` (m)."""
    if s >= s_v[-1]:
        return plan.duration_s
    i = int(np.searchsorted(s_v, s, side="right")) - 1
    i = min(max(i, 0), len(s_v) - 2)
    span = s_v[i + 1] - s_v[i]
    frac = (s - s_v[i]) / span if span > 0 else 0.0
    return float(plan.t_s[i] + frac * (plan.t_s[i + 1] - plan.t_s[i]))


def _energy_by_mode(plan: PlannedPath, t_end: float) -> dict[str, float]:
    """Planned energy per mode (J) from the start to plan time ``t_end`` (an edge's mode is
    the mode of the waypoint it arrives at)."""
    de = np.diff(plan.energy_j)
    dt = np.diff(plan.t_s)
    # Fraction of each edge done by t_end; an edge of no duration is done once t_end reaches it.
    done = (t_end >= plan.t_s[1:]).astype(np.float64)
    frac = np.divide(t_end - plan.t_s[:-1], dt, out=done, where=dt > 0.0)
    used = de * np.clip(frac, 0.0, 1.0)
    fly = plan.fly[1:]
    return {"drive": float(used[~fly].sum()), "fly": float(used[fly].sum())}


def planned_switches(plan: PlannedPath) -> list[SwitchEvent]:
    """Take-offs at the last ground waypoint before a flight edge, landings at the waypoint a
    landing edge arrives at (the edge's time includes the fold, so that is when driving
    resumes). A plan ending with a vertical descent lands at its last waypoint."""
    fly = plan.fly
    events: list[SwitchEvent] = []
    n = len(plan)
    for i in range(n - 1):
        if not fly[i] and fly[i + 1]:
            events.append(SwitchEvent(SwitchKind.TAKEOFF, float(plan.t_s[i]), plan.x[i], plan.y[i]))
        elif fly[i] and not fly[i + 1] and i > 0:
            events.append(SwitchEvent(SwitchKind.LANDING, float(plan.t_s[i]), plan.x[i], plan.y[i]))
    if n >= 2 and fly[-1]:
        same_xy = plan.x[-1] == plan.x[-2] and plan.y[-1] == plan.y[-2]
        if same_xy and plan.z[-1] < plan.z[-2]:
            events.append(
                SwitchEvent(SwitchKind.LANDING, float(plan.t_s[-1]), plan.x[-1], plan.y[-1])
            )
    return [SwitchEvent(e.kind, e.t_s, float(e.x), float(e.y)) for e in events]


def real_switches(run: AlignedRun) -> list[SwitchEvent]:
    """Take-offs when the mode leaves ``drive`` for a flight, landings when it returns to
    ``drive`` after one; placed at the run's position then."""
    if run.mode is None or run.mode_t_s is None:
        return []
    events: list[SwitchEvent] = []
    last_solid: str | None = None
    pending_takeoff: float | None = None
    for t, m in zip(run.mode_t_s.tolist(), run.mode, strict=True):
        if m == "transition":
            if last_solid == "drive" and pending_takeoff is None:
                pending_takeoff = t
            continue
        if m == "fly" and last_solid == "drive":
            events.append(
                SwitchEvent(
                    SwitchKind.TAKEOFF,
                    pending_takeoff if pending_takeoff is not None else t,
                    0.0,
                    0.0,
                )
            )
        elif m == "drive" and last_solid == "fly":
            events.append(SwitchEvent(SwitchKind.LANDING, t, 0.0, 0.0))
        if m in ("drive", "fly"):
            last_solid = m
            pending_takeoff = None
    placed = []
    for e in events:
        x = float(np.interp(e.t_s, run.t_s, run.x))
        y = float(np.interp(e.t_s, run.t_s, run.y))
        placed.append(SwitchEvent(e.kind, e.t_s, x, y))
    return placed


def _match_switches(planned: list[SwitchEvent], real: list[SwitchEvent]) -> list[SwitchMatch]:
    out: list[SwitchMatch] = []
    for kind in (SwitchKind.TAKEOFF, SwitchKind.LANDING):
        ps = [e for e in planned if e.kind == kind]
        rs = [e for e in real if e.kind == kind]
        for k, p in enumerate(ps):
            r = rs[k] if k < len(rs) else None
            dist = math.hypot(r.x - p.x, r.y - p.y) if r else math.nan
            out.append(SwitchMatch(kind, p, r, dist, (r.t_s - p.t_s) if r else math.nan))
    return sorted(out, key=lambda m: m.planned.t_s)


def _measured_by_mode(run: AlignedRun, t: FloatArray, energy: FloatArray) -> dict[str, float]:
    if run.mode is None or run.mode_t_s is None or len(t) < 2:
        return {"drive": math.nan, "fly": math.nan, "transition": math.nan}
    de = np.diff(energy)
    mid = 0.5 * (t[1:] + t[:-1])
    idx = np.searchsorted(run.mode_t_s, mid, side="right") - 1
    names = np.array([*run.mode, run.mode[0]], dtype=object)[np.where(idx < 0, len(run.mode), idx)]
    out = {m: float(de[names == m].sum()) for m in ("drive", "fly", "transition")}
    out["fly"] += out["transition"]
    return out


def compute_metrics(
    plan: PlannedPath, run: AlignedRun, params: MetricParams = MetricParams()
) -> Comparison:
    """Compare the aligned ``run`` with ``plan`` (see the module docstring)."""
    notes: list[str] = []
    end = run.end_s
    keep = (run.t_s >= 0.0) & (run.t_s <= end)
    if np.count_nonzero(keep) < 2:
        raise ConfigError(
            f"the run has fewer than 2 position samples after the plan's start (run ends at "
            f"{end:.1f} s on the plan's time line); check --align"
        )
    t = run.t_s[keep]
    use_z = run.z_reliable
    cols = (run.x[keep], run.y[keep], run.z[keep]) if use_z else (run.x[keep], run.y[keep])
    pts = np.column_stack(cols)
    verts = _vertices(plan, use_z)
    s_v = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(verts, axis=0), axis=1))])
    tol = params.tolerance_m(plan.cell_size_m)
    window = params.window_m(plan.cell_size_m)
    # Track on samples at most match_step_s apart, then interpolate to every sample.
    pick = np.unique(
        np.concatenate(
            [np.searchsorted(t, np.arange(t[0], t[-1], params.match_step_s)), [len(t) - 1]]
        )
    )
    tracked = track_progress(verts, pts[pick], window, tol)
    progress = np.interp(t, t[pick], tracked)
    final_xy = np.array([run.x[keep][-1], run.y[keep][-1]])
    goal_dist = float(np.hypot(*(final_xy - np.array([plan.x[-1], plan.y[-1]]))))
    complete = bool(s_v[-1] - progress[-1] <= tol and goal_dist <= tol)
    end_plan = plan.duration_s if complete else _time_at_progress(plan, s_v, float(progress[-1]))
    fraction = 1.0 if complete else float(progress[-1] / s_v[-1]) if s_v[-1] > 0 else 0.0
    if not complete:
        # Floored, so an incomplete run never reads "100%".
        pct = math.floor(100.0 * fraction)
        where = (
            f"after {pct}% of the planned path"
            if s_v[-1] - progress[-1] > tol
            else f"beside the end of the planned path ({pct}%) but not at the goal"
        )
        notes.append(
            f"incomplete: the run ends {goal_dist:.1f} m from the goal {where}; metrics cover "
            f"the part flown (plan up to t = {end_plan:.1f} s)"
        )
    xy_verts = np.column_stack([plan.x, plan.y])
    cross = _masked_cross_track(xy_verts, s_v, pts[:, :2], progress, window)

    e_pred_end = float(np.interp(end_plan, plan.t_s, plan.energy_j))
    soc_pred_end = float(np.interp(end_plan, plan.t_s, plan.soc))
    bt = np.zeros(0)
    e_meas = np.zeros(0)
    soc_meas = np.zeros(0)
    soc_pred = np.zeros(0)
    p_meas = np.zeros(0)
    by_mode_meas = {"drive": math.nan, "fly": math.nan, "transition": math.nan}
    e_meas_end = soc_rmse = soc_meas_end = math.nan
    if run.has_battery and run.battery_t_s is not None and run.power_w is not None:
        assert run.soc is not None
        e_all, how = cumulative_energy_j(run.battery_t_s, run.power_w, run.soc, plan.battery_j)
        notes.append(f"measured energy: {how}")
        in_part = (run.battery_t_s >= 0.0) & (run.battery_t_s <= end)
        grid = np.concatenate([[0.0], run.battery_t_s[in_part], [end]])
        grid = np.unique(np.clip(grid, run.battery_t_s[0], run.battery_t_s[-1]))
        e_grid = np.interp(grid, run.battery_t_s, e_all) - np.interp(0.0, run.battery_t_s, e_all)
        e_meas_end = float(e_grid[-1])
        by_mode_meas = _measured_by_mode(run, grid, e_grid)
        bt = run.battery_t_s[in_part]
        e_meas = np.interp(bt, grid, e_grid)
        soc_meas = run.soc[in_part]
        if not np.any(np.isfinite(soc_meas)) and math.isfinite(plan.battery_j):
            soc_meas = plan.soc[0] - e_meas / plan.battery_j
            notes.append("measured SOC: not logged; plan SOC0 minus measured energy / capacity")
        soc_pred = np.interp(bt, plan.t_s, plan.soc)
        p_meas = run.power_w[in_part]
        good = np.isfinite(soc_meas)
        if np.any(good):
            soc_rmse = float(np.sqrt(np.mean((soc_meas[good] - soc_pred[good]) ** 2)))
            soc_meas_end = float(soc_meas[good][-1])
        if run.battery_t_s[-1] < end - 1.0:
            notes.append(
                f"the battery stream ends {end - run.battery_t_s[-1]:.1f} s before the run; "
                "measured energy holds its last value"
            )
    pred_mode = _energy_by_mode(plan, end_plan)
    switches = _match_switches(planned_switches(plan), real_switches(run))
    switches = [m for m in switches if m.planned.t_s <= end_plan + 1e-6]
    matched = [m for m in switches if m.real is not None]
    n_real = len(real_switches(run))
    dists = [m.distance_m for m in matched]
    plan_t, plan_p = planned_power_w(plan)
    metrics = CompareMetrics(
        complete=complete,
        completed_fraction=fraction,
        duration_run_s=end,
        duration_plan_s=end_plan,
        duration_error_s=end - end_plan,
        energy_measured_j=e_meas_end,
        energy_predicted_j=e_pred_end,
        energy_error_pct=_pct(e_meas_end, e_pred_end),
        soc_rmse=soc_rmse,
        soc_final_measured=soc_meas_end,
        soc_final_predicted=soc_pred_end,
        cross_track_rmse_m=float(np.sqrt(np.mean(cross**2))),
        cross_track_max_m=float(cross.max()),
        drive_energy_measured_j=by_mode_meas["drive"],
        drive_energy_predicted_j=pred_mode["drive"],
        drive_energy_error_pct=_pct(by_mode_meas["drive"], pred_mode["drive"]),
        fly_energy_measured_j=by_mode_meas["fly"],
        fly_energy_predicted_j=pred_mode["fly"],
        fly_energy_error_pct=_pct(by_mode_meas["fly"], pred_mode["fly"]),
        transition_energy_measured_j=by_mode_meas["transition"],
        n_switches_planned=len(switches),
        n_switches_real=n_real,
        switch_distance_m=float(np.mean(dists)) if dists else math.nan,
        switch_distance_max_m=float(np.max(dists)) if dists else math.nan,
        switch_time_error_s=float(np.mean([m.time_error_s for m in matched]))
        if matched
        else math.nan,
        **asdict(band_check(plan, end_plan, e_meas_end, bt, soc_meas)),
        switches=tuple(switches),
        notes=(*run.notes, *notes),
    )
    series = CompareSeries(
        t_s=t,
        cross_track_m=cross,
        progress_m=progress,
        battery_t_s=bt,
        energy_measured_j=e_meas,
        soc_measured=soc_meas,
        soc_predicted=soc_pred,
        power_measured_w=p_meas,
        plan_power_t_s=plan_t,
        plan_power_w=plan_p,
    )
    return Comparison(metrics, series, end_plan)
