"""The comparison's tables and report: ``metrics.parquet`` (schema ``compare_metrics``),
``metrics.json``, ``report.md`` and its PNG plots. Every file is written to a temporary file
and renamed into place."""

from __future__ import annotations

import contextlib
import io
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from agpipe import __version__
from agpipe.compare.align import AlignedRun
from agpipe.compare.inputs import PlannedPath
from agpipe.compare.metrics import CompareMetrics, Comparison, SwitchMatch
from agpipe.compare.overlap import Overlap
from agpipe.outputs.parquet import atomic_write_bytes, atomic_write_table
from agpipe.outputs.schema import arrow_schema
from agpipe.types import SwitchKind

__all__ = [
    "PLOTS",
    "band_summary",
    "error_row",
    "metrics_row",
    "mismatch_row",
    "write_batch_report",
    "write_metrics",
    "write_mismatch_report",
    "write_report",
]

PLOTS = ("path.png", "soc.png", "power.png", "cross_track.png")


def _finite_or_none(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def band_summary(m: CompareMetrics | Mapping[str, Any]) -> str:
    """Whether the run stayed inside the plan's 90 % band (``agpipe.compare.band``), in words:
    ``energy inside 180.1..260.2 kJ, SOC inside at 97 % of samples (final inside)``; ``the plan
    has no band`` without one."""
    values = m.scalars() if isinstance(m, CompareMetrics) else m
    lo, hi = values["energy_predicted_p05_j"], values["energy_predicted_p95_j"]
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "the plan has no band (no uncertainty calibrated)"
    energy = values["energy_in_band"] or "not measured"
    out = f"energy {energy} {lo / 1000:.1f}..{hi / 1000:.1f} kJ"
    fraction = values["soc_in_band_fraction"]
    if math.isfinite(fraction):
        out += (
            f", SOC inside at {100 * fraction:.0f} % of samples "
            f"(final {values['soc_final_in_band']})"
        )
    return out


def metrics_row(
    scenario_id: str, run_label: str, plan: PlannedPath, run: AlignedRun, metrics: CompareMetrics
) -> dict[str, Any]:
    """The ``compare_metrics`` row of a compared pair; an incomplete run's ``reason`` is its
    ``incomplete:`` note."""
    incomplete = [n for n in metrics.notes if n.startswith("incomplete:")]
    row: dict[str, Any] = {
        "scenario_id": scenario_id,
        "run": run_label,
        "status": "ok",
        "reason": "" if metrics.complete else (incomplete[0] if incomplete else "incomplete"),
        "align": run.time.mode.value,
        "time_offset_s": run.time.offset_s,
        "position_source": run.source.value,
        "run_clock": run.time.clock,
        **metrics.scalars(),
        "cell_size_m": plan.cell_size_m,
        "notes": json.dumps(list(metrics.notes)),
        "agpipe_version": __version__,
    }
    return row


def mismatch_row(
    scenario_id: str, run_label: str, plan: PlannedPath, run: AlignedRun, overlap: Overlap
) -> dict[str, Any]:
    """The ``compare_metrics`` row of a run that does not overlap its plan: status
    ``mismatch``, the reason, the alignment, and no metric (NaN, ``complete`` False)."""
    row = error_row(scenario_id, run_label, overlap.reason)
    row.update(
        status="mismatch",
        align=run.time.mode.value,
        time_offset_s=run.time.offset_s,
        position_source=run.source.value,
        run_clock=run.time.clock,
        cell_size_m=plan.cell_size_m,
        notes=json.dumps([*run.notes, overlap.reason]),
    )
    return row


def error_row(scenario_id: str, run_label: str, reason: str) -> dict[str, Any]:
    """The ``compare_metrics`` row of a pair that could not be compared."""
    row: dict[str, Any] = {}
    for f in arrow_schema("compare_metrics"):
        if pa.types.is_floating(f.type):
            row[f.name] = math.nan
        elif pa.types.is_integer(f.type):
            row[f.name] = 0
        elif pa.types.is_boolean(f.type):
            row[f.name] = False
        else:
            row[f.name] = ""
    row.update(
        scenario_id=scenario_id,
        run=run_label,
        status="error",
        reason=reason,
        notes="[]",
        agpipe_version=__version__,
    )
    return row


def _switch_json(m: SwitchMatch) -> dict[str, Any]:
    def event(e: Any) -> Any:
        return None if e is None else {"t_s": e.t_s, "x": e.x, "y": e.y}

    return {
        "kind": m.kind,
        "planned": event(m.planned),
        "real": event(m.real),
        "distance_m": _finite_or_none(m.distance_m),
        "time_error_s": _finite_or_none(m.time_error_s),
    }


def write_metrics(
    out_dir: Path,
    rows: Sequence[Mapping[str, Any]],
    switches: Sequence[Sequence[SwitchMatch]] = (),
    extra: Mapping[str, Any] = {},
) -> tuple[Path, Path]:
    """Write ``metrics.parquet`` (one row per pair) and ``metrics.json`` (the same rows with
    each pair's switch matches, NaN as null, plus ``extra``)."""
    schema = arrow_schema("compare_metrics")
    table = pa.Table.from_pydict({f.name: [r[f.name] for r in rows] for f in schema}, schema=schema)
    parquet = atomic_write_table(table, out_dir / "metrics.parquet")
    pairs = []
    for i, r in enumerate(rows):
        item = {k: _finite_or_none(r[k]) for k in schema.names}
        item["notes"] = json.loads(str(r["notes"]) or "[]")
        item["switches"] = [_switch_json(m) for m in switches[i]] if i < len(switches) else []
        pairs.append(item)
    payload = {"agpipe_version": __version__, **extra, "pairs": pairs}
    text = json.dumps(payload, indent=2, allow_nan=False, default=str) + "\n"
    return parquet, atomic_write_bytes(text.encode("utf-8"), out_dir / "metrics.json")


def _figure() -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.5), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    return atomic_write_bytes(buf.getvalue(), path)


@contextlib.contextmanager
def _plot(path: Path, written: list[Path], xlabel: str, ylabel: str, title: str) -> Iterator[Any]:
    """A figure of one axes for the body to draw on; then its labels, title and legend, and
    the PNG written to ``path`` (appended to ``written``)."""
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    yield ax
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    written.append(_save(fig, path))


def _plots(
    out_dir: Path, plan: PlannedPath, run: AlignedRun, c: Comparison, max_points: int
) -> list[Path]:
    s = c.series
    m = c.metrics
    x0, y0 = float(plan.x[0]), float(plan.y[0])
    written: list[Path] = []
    title = "Planned and real path (triangles: planned black, real red switches)"
    xy_labels = ("x from the plan's start (m)", "y from the plan's start (m)")
    with _plot(out_dir / "path.png", written, *xy_labels, title) as ax:
        ax.plot(plan.x - x0, plan.y - y0, "-", color="0.3", lw=2, label="plan")
        ax.scatter(
            plan.x[plan.fly] - x0,
            plan.y[plan.fly] - y0,
            s=12,
            color="tab:orange",
            label="plan: flown waypoints",
            zorder=3,
        )
        keep = np.flatnonzero((run.t_s >= 0.0) & (run.t_s <= run.end_s))
        keep = keep[:: max(1, len(keep) // max_points)]
        ax.plot(run.x[keep] - x0, run.y[keep] - y0, "-", color="tab:blue", lw=1, label="real")
        for sw in m.switches:
            marker = "^" if sw.kind == SwitchKind.TAKEOFF else "v"
            ax.plot(sw.planned.x - x0, sw.planned.y - y0, "k" + marker, ms=8)
            if sw.real is not None:
                ax.plot(sw.real.x - x0, sw.real.y - y0, marker, color="tab:red", ms=8)
        ax.set_aspect("equal", adjustable="datalim")

    title = f"SOC (RMSE {m.soc_rmse:.4f})"
    with _plot(out_dir / "soc.png", written, "plan time (s)", "SOC", title) as ax:
        ax.plot(plan.t_s, plan.soc, color="0.3", lw=2, label="predicted")
        if plan.soc_p05 is not None and plan.soc_p95 is not None:
            ax.fill_between(
                plan.t_s, plan.soc_p05, plan.soc_p95, color="0.8", lw=0, label="90 % band"
            )
        if len(s.battery_t_s):
            ax.plot(s.battery_t_s, s.soc_measured, color="tab:blue", lw=1, label="measured")

    title = f"Power (energy error {m.energy_error_pct:+.2f}%)"
    with _plot(out_dir / "power.png", written, "plan time (s)", "power (kW)", title) as ax:
        predicted_kw = s.plan_power_w / 1000.0
        ax.step(s.plan_power_t_s, predicted_kw, where="post", color="0.3", lw=2, label="predicted")
        if len(s.battery_t_s):
            measured_kw = s.power_measured_w / 1000.0
            ax.plot(s.battery_t_s, measured_kw, color="tab:blue", lw=0.8, label="measured")

    title = f"Cross-track (RMSE {m.cross_track_rmse_m:.2f} m, max {m.cross_track_max_m:.2f} m)"
    path = out_dir / "cross_track.png"
    with _plot(path, written, "plan time (s)", "cross-track error (m)", title) as ax:
        every = max(1, len(s.t_s) // max_points)
        ax.plot(s.t_s[::every], s.cross_track_m[::every], color="tab:blue", lw=1)
        ax.axhline(plan.cell_size_m, color="0.5", ls="--", lw=1, label="one cell")
    return written


def _fmt(value: Any, unit: str = "", digits: int = 3) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "n/a" if not math.isfinite(value) else f"{value:.{digits}g}{unit}"
    return f"{value}{unit}"


def write_report(
    out_dir: Path,
    plan: PlannedPath,
    run: AlignedRun,
    comparison: Comparison,
    *,
    run_label: str,
    files: Sequence[str] = (),
    max_plot_points: int = 5000,
) -> Path:
    """Write ``report.md`` and the PNG plots of one compared pair into ``out_dir``; a line of a
    plot shows at most ``max_plot_points`` samples (evenly thinned)."""
    m = comparison.metrics
    _plots(out_dir, plan, run, comparison, max_plot_points)
    lines = [
        f"# Plan {plan.scenario_id} against run {run_label}",
        "",
        f"Status: **{'complete' if m.complete else 'incomplete'}** "
        f"({100 * m.completed_fraction:.0f}% of the planned path). Position from "
        f"{run.source.value}; aligned in time by {run.time.mode.value} (plan starts "
        f"{run.time.offset_s:.2f} s into the run). {_clock_line(run)}",
        "",
        "| metric | value |",
        "| --- | --- |",
    ]
    rows = [
        ("energy error", _fmt(m.energy_error_pct, " %", 4)),
        (
            "energy measured / predicted",
            f"{_fmt(m.energy_measured_j / 1000, ' kJ', 5)} / "
            f"{_fmt(m.energy_predicted_j / 1000, ' kJ', 5)}",
        ),
        ("drive energy error", _fmt(m.drive_energy_error_pct, " %", 4)),
        ("fly energy error", _fmt(m.fly_energy_error_pct, " %", 4)),
        ("SOC RMSE", _fmt(m.soc_rmse, "", 3)),
        (
            "SOC final measured / predicted",
            f"{_fmt(m.soc_final_measured, '', 4)} / {_fmt(m.soc_final_predicted, '', 4)}",
        ),
        (
            "cross-track RMSE / max",
            f"{_fmt(m.cross_track_rmse_m, ' m')} / "
            f"{_fmt(m.cross_track_max_m, ' m')} (cell {_fmt(plan.cell_size_m, ' m')})",
        ),
        (
            "duration run / plan / error",
            f"{_fmt(m.duration_run_s, ' s', 5)} / "
            f"{_fmt(m.duration_plan_s, ' s', 5)} / {_fmt(m.duration_error_s, ' s')}",
        ),
        ("switches planned / real", f"{m.n_switches_planned} / {m.n_switches_real}"),
        (
            "switch distance mean / max",
            f"{_fmt(m.switch_distance_m, ' m')} / {_fmt(m.switch_distance_max_m, ' m')}",
        ),
        ("switch time error", _fmt(m.switch_time_error_s, " s")),
        ("90 % band", band_summary(m)),
    ]
    lines += [f"| {k} | {v} |" for k, v in rows]
    if m.switches:
        lines += [
            "",
            "| switch | planned (t, x, y) | real (t, x, y) | distance |",
            "| --- | --- | --- | --- |",
        ]
        for sw in m.switches:
            p = sw.planned
            r = sw.real
            real = "missing" if r is None else f"{r.t_s:.1f} s, {r.x:.1f}, {r.y:.1f}"
            lines.append(
                f"| {sw.kind} | {p.t_s:.1f} s, {p.x:.1f}, {p.y:.1f} | {real} | "
                f"{_fmt(sw.distance_m, ' m')} |"
            )
    lines += ["", "## Notes", ""] + [f"- {n}" for n in m.notes]
    lines += ["", "## Plots", ""] + [f"![{p}]({p})" for p in PLOTS]
    if files:
        lines += ["", "## Files", ""] + [f"- `{f}`" for f in files]
    text = "\n".join(lines) + "\n"
    return atomic_write_bytes(text.encode("utf-8"), out_dir / "report.md")


def _clock_line(run: AlignedRun) -> str:
    if run.time.clock == "utc":
        return f"Run clock: UTC; the plan starts at {run.time.t0_iso} on it."
    return (
        f"Run clock: {run.time.clock}, not a date (the plan starts "
        f"{run.time.t0_ns / 1e9:.3f} s after the clock's zero)."
    )


def write_mismatch_report(
    out_dir: Path,
    plan: PlannedPath,
    run: AlignedRun,
    overlap: Overlap,
    *,
    run_label: str,
    files: Sequence[str] = (),
) -> Path:
    """Write ``report.md`` for a run that does not overlap its plan: the reason, the distances
    measured and the notes; no metrics and no plots."""
    lines = [
        f"# Plan {plan.scenario_id} against run {run_label}",
        "",
        f"Status: **mismatch**. This run was not compared with the plan: {overlap.reason}.",
        "",
        f"Position from {run.source.value}; aligned in time by {run.time.mode.value} (plan "
        f"starts {run.time.offset_s:.2f} s into the run). {_clock_line(run)}",
        "",
        "| check | value |",
        "| --- | --- |",
        f"| tolerance | {_fmt(overlap.tolerance_m, ' m')} |",
        f"| start to the plan at that time | {_fmt(overlap.start_distance_m, ' m')} |",
        f"| end to the planned path | {_fmt(overlap.end_distance_m, ' m')} |",
        f"| share of the track within the tolerance | {_fmt(overlap.track_share)} |",
        "",
        "## Notes",
        "",
        *[f"- {n}" for n in run.notes],
    ]
    if files:
        lines += ["", "## Files", ""] + [f"- `{f}`" for f in files]
    text = "\n".join(lines) + "\n"
    return atomic_write_bytes(text.encode("utf-8"), out_dir / "report.md")


def write_batch_report(
    out_dir: Path, rows: Sequence[Mapping[str, Any]], folders: Sequence[str]
) -> Path:
    """Write ``report.md`` with one line per pair, linking each pair's own report."""
    lines = [
        "# Plans against runs",
        "",
        f"{len(rows)} pairs: {sum(r['status'] == 'ok' for r in rows)} compared, "
        f"{sum(r['status'] == 'mismatch' for r in rows)} mismatched (not a run of the plan), "
        f"{sum(r['status'] == 'error' for r in rows)} failed.",
        "",
        "| scenario | run | complete | energy error | fly energy error | SOC RMSE | "
        "cross-track RMSE / max | duration error | switch distance |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r, folder in zip(rows, folders, strict=True):
        if r["status"] != "ok":
            lines.append(
                f"| {r['scenario_id']} | {r['run']} | {r['status']}: {r['reason']} | | | | | | |"
            )
            continue
        link = f"[{r['scenario_id']}]({folder}/report.md)"
        lines.append(
            f"| {link} | {r['run']} | {_fmt(bool(r['complete']))} | "
            f"{_fmt(r['energy_error_pct'], ' %', 3)} | {_fmt(r['fly_energy_error_pct'], ' %', 3)} "
            f"| {_fmt(r['soc_rmse'])} | {_fmt(r['cross_track_rmse_m'], ' m')} / "
            f"{_fmt(r['cross_track_max_m'], ' m')} | {_fmt(r['duration_error_s'], ' s')} | "
            f"{_fmt(r['switch_distance_m'], ' m')} |"
        )
    text = "\n".join(lines) + "\n"
    return atomic_write_bytes(text.encode("utf-8"), out_dir / "report.md")
