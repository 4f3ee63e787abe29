"""The calibration report: ``report.md`` and PNG plots of measured against predicted power.

:func:`render_markdown` is pure (result in, text out); :func:`write_report` writes the folder:
``report.md``, ``power_<run>.png`` (measured, calibrated and prior power over time) and
``scatter_<run>.png`` (predicted against measured, one colour per mode), each written through
:func:`agpipe.files.atomic_path` with mode 0644.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agpipe.calibration.calibrate import CalibrationResult
from agpipe.calibration.fit.estimates import ParamEstimate
from agpipe.calibration.fit.limits import LimitEstimate
from agpipe.calibration.fit.power_model import predicted_power_w
from agpipe.calibration.prepared import RunCalibration
from agpipe.calibration.validate.heldout import RunEnergyCheck
from agpipe.files import atomic_path
from agpipe.logs.ingested import safe_run_id
from agpipe.types import Mode

__all__ = ["render_markdown", "write_report"]


def _num(value: float, digits: int = 4) -> str:
    if not math.isfinite(value):
        return "-"
    return f"{value:.{digits}g}"


def _pct(value: float) -> str:
    return f"{value:+.1%}" if math.isfinite(value) else "-"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _run_duration(p: RunCalibration) -> float:
    ends = [
        float(s.t_s[-1])
        for s in (p.run.battery, p.run.pose, p.run.imu, p.run.gnss)
        if s is not None and s.t_s.size
    ]
    return max(ends) if ends else 0.0


def _param_line(e: ParamEstimate) -> str:
    interval = f"[{_num(e.ci_low)}, {_num(e.ci_high)}]" if math.isfinite(e.ci_low) else "-"
    return (
        f"| {e.name} | {_num(e.prior)} | {_num(e.estimate)} | {interval} | **{_num(e.value)}** "
        f"| {e.n_samples} | {e.status} | {_cell(e.reason)} |"
    )


def _limit_line(e: LimitEstimate) -> str:
    return (
        f"| {e.name} | {_num(e.prior)} | {_num(e.observed)} (p{e.percentile:g}) | "
        f"{_num(e.maximum)} | **{_num(e.value)}** | {e.n_samples} | {_cell(e.source)} | "
        f"{e.status} | {_cell(e.reason)} |"
    )


def _plot_names(run_id: str) -> tuple[str, str]:
    safe = safe_run_id(run_id)
    return f"power_{safe}.png", f"scatter_{safe}.png"


def _interval_cell(v: RunEnergyCheck) -> str:
    inside = v.inside_interval
    if inside is None:
        return " - (too few other runs for a spread) |"
    where = "measured inside" if inside else "measured OUTSIDE"
    return f" {v.held_out_p05_j / 1e3:.2f} - {v.held_out_p95_j / 1e3:.2f} ({where}) |"


def render_markdown(result: CalibrationResult, robot_path: str = "") -> str:
    """The report's Markdown (plots are referenced by their file names)."""
    table = result.robot.calibration
    lines = [
        "# Calibration report",
        "",
        f"- date: {table.get('date', '')}; agpipe {table.get('agpipe_version', '')}",
        f"- prior: {table.get('prior', '')}",
        f"- robot file written: {robot_path or '(not written)'}",
        f"- runs: {len(result.runs)}; grid step for per-step standby and turns: "
        f"{_num(result.step_m) + ' m' if result.step_m else 'unknown'}",
        "",
        "## Runs",
        "",
        "| run | format | duration s | power | observations used | used for | notes |",
        "|---|---|---|---|---|---|---|",
    ]
    for p in result.runs:
        obs = p.observations
        used = f"{int(obs.used.sum())} of {len(obs)}" if obs is not None else "0"
        source = obs.source if obs is not None else "none"
        notes = "; ".join(p.notes) or "-"
        kind = (p.run.log_format or "-") + (" (simulated)" if p.run.simulated else "")
        lines.append(
            f"| {p.run.run_id} | {kind} | {_run_duration(p):.1f} | {source} | {used} | "
            f"{', '.join(p.used_for) or 'nothing'} | {_cell(notes)} |"
        )
    lines += [
        "",
        "## Energy model parameters",
        "",
        "Estimate and 95% interval are the last fit attempted; **written** is what the robot file "
        "holds (the prior when the status is `prior`).",
        "",
        "| parameter | prior | estimate | 95% interval | written | n | status | reason |",
        "|---|---|---|---|---|---|---|---|",
        *(_param_line(e) for e in result.energy.estimates),
        "",
        "## Fit quality per regime (calibrated parameters, observations used in the fit)",
        "",
        "| regime | n | R2 | residual RMSE W | mean residual W | mean power W |",
        "|---|---|---|---|---|---|",
    ]
    for r in (*result.energy.regimes, result.energy.overall):
        lines.append(
            f"| {r.regime} | {r.n} | {_num(r.r2, 3)} | {_num(r.rmse_w, 3)} | "
            f"{_num(r.bias_w, 3)} | {_num(r.mean_power_w, 4)} |"
        )
    lines += ["", "## Leave-one-run-out energy check", ""]
    if result.validation:
        lines += [
            "| run | predicted time s | measured kJ | prior kJ | calibrated (all runs) kJ | "
            "held out (other runs) kJ | held-out 90 % interval kJ |",
            "|---|---|---|---|---|---|---|",
        ]
        for v in result.validation:
            lines.append(
                f"| {v.run_id} | {v.duration_s:.1f} | {v.measured_j / 1e3:.2f} | "
                f"{v.prior_j / 1e3:.2f} ({_pct(v.prior_error)}) | "
                f"{v.calibrated_j / 1e3:.2f} ({_pct(v.calibrated_error)}) | "
                + (
                    f"{v.held_out_j / 1e3:.2f} ({_pct(v.held_out_error)}) |"
                    if math.isfinite(v.held_out_j)
                    else "- (no other run with power) |"
                )
                + _interval_cell(v)
            )
    else:
        lines.append("No run has measured power: nothing to check.")
    lines += [
        "",
        "## M-index limits",
        "",
        "| limit | prior | observed | max | written | n | source | status | reason |",
        "|---|---|---|---|---|---|---|---|---|",
        *(_limit_line(e) for e in (*result.limits.estimates, result.limits.turn_radius)),
    ]
    if result.notes:
        lines += ["", "## Notes", "", *(f"- {n}" for n in result.notes)]
    plotted = [p for p in result.runs if p.observations is not None and len(p.observations)]
    if plotted:
        lines += ["", "## Measured and predicted power", ""]
        for p in plotted:
            power, scatter = _plot_names(p.run.run_id)
            lines += [
                f"### {p.run.run_id}",
                "",
                f"![power over time]({power})",
                f"![predicted against measured]({scatter})",
                "",
            ]
    return "\n".join(lines) + "\n"


REPORT_FILE_MODE = 0o644
"""Report files are readable by everyone (they are results to share), whatever the umask."""


def _atomic(path: Path, write: Callable[[Path], None]) -> None:
    """Write ``path`` through :func:`agpipe.files.atomic_path` with mode 0644."""
    with atomic_path(path) as tmp:
        write(tmp)
        tmp.chmod(REPORT_FILE_MODE)


def _plots(result: CalibrationResult, p: RunCalibration, folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obs = p.observations
    assert obs is not None
    calibrated = predicted_power_w(result.robot.energy, obs, result.step_m)
    prior = predicted_power_w(result.prior.energy, obs, result.step_m)
    power_name, scatter_name = _plot_names(p.run.run_id)

    ground = obs.mode != Mode.FLY.code
    zoom = bool(ground.any() and (obs.mode == Mode.FLY.code).any())
    fig, axes = plt.subplots(2 if zoom else 1, 1, figsize=(10, 6 if zoom else 4), squeeze=False)
    for ax, sel, title in (
        (axes[0, 0], np.ones(obs.t_s.size, bool), "measured and predicted power"),
        *(((axes[1, 0], ground, "on the ground (drive and transitions)"),) if zoom else ()),
    ):
        t = np.where(sel, obs.t_s, np.nan)
        ax.plot(t, obs.power_w, ".", ms=2, color="0.6", label=f"measured ({obs.source})")
        ax.plot(t, calibrated, "-", lw=1, color="tab:blue", label="calibrated model")
        ax.plot(t, prior, "--", lw=1, color="tab:red", label="prior model")
        ax.set_ylabel("electrical power (W)")
        ax.set_title(f"{p.run.run_id}: {title}")
        if sel is ground:
            shown = obs.power_w[ground & np.isfinite(obs.power_w)]
            if shown.size:
                lo, hi = np.percentile(shown, [0.5, 99.5])
                pad = 0.1 * max(hi - lo, 1.0)
                ax.set_ylim(lo - pad, hi + pad)
        ax.legend(loc="best", fontsize=8)
    axes[-1, 0].set_xlabel("time since the run's start (s)")
    fig.tight_layout()
    _atomic(folder / power_name, lambda t: fig.savefig(t, format="png", dpi=100))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 5))
    for code, name in ((m.code, m.value) for m in Mode):
        sel = (obs.mode == code) & np.isfinite(calibrated)
        if sel.any():
            ax.plot(obs.power_w[sel], calibrated[sel], ".", ms=3, label=name)
    finite = np.concatenate(
        [obs.power_w[np.isfinite(obs.power_w)], calibrated[np.isfinite(calibrated)]]
    )
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="1:1")
    ax.set_xlabel("measured power (W)")
    ax.set_ylabel("calibrated model power (W)")
    ax.set_title(p.run.run_id)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    _atomic(folder / scatter_name, lambda t: fig.savefig(t, format="png", dpi=100))
    plt.close(fig)


def write_report(result: CalibrationResult, folder: Path, robot_path: str = "") -> Path:
    """Write ``report.md`` and the plots into ``folder`` (created); returns the Markdown path."""
    folder.mkdir(parents=True, exist_ok=True)
    for p in result.runs:
        if p.observations is not None and len(p.observations):
            _plots(result, p, folder)
    path = folder / "report.md"
    text = render_markdown(result, robot_path)

    def write(target: Path) -> None:
        target.write_text(text, encoding="utf-8")

    _atomic(path, write)
    return path
