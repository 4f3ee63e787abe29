"""PNG figures of the experiment (matplotlib, Agg backend; writes files).

* ``paths.png``: per region, the first pair's searched plan (grey) and its ``bas`` plan (seed 0)
  coloured by mode on a hillshade, with the searched switching points (open circles) and the
  optimised ones (filled); axes in km from the region's south-west corner;
* ``soc.png``: per region, the SOC trajectories of that pair's plans, one line per optimiser
  (the paper's "Comparison of SOC trajectories").
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.colors import LightSource
from matplotlib.lines import Line2D

from agpipe.evaluate.experiment import ExperimentResult, Region
from agpipe.planning.names import OptimizerName
from agpipe.terrain.layers import fill_nodata_nearest
from agpipe.types import FloatArray, Plan

__all__ = ["plot_paths", "plot_soc"]

DRIVE_COLOUR = "tab:blue"
FLY_COLOUR = "tab:red"


def _hillshade(ax: Axes, region: Region) -> None:
    z = fill_nodata_nearest(region.grid.terrain.elevation_m)
    cell = region.grid.cell_size_m
    shade = LightSource(azdeg=315, altdeg=45).hillshade(z, vert_exag=1.0, dx=cell, dy=cell)
    xmin, ymin, xmax, ymax = region.bounds
    w, h = (xmax - xmin) / 1000.0, (ymax - ymin) / 1000.0
    ax.imshow(shade, cmap="gray", extent=(0.0, w, 0.0, h), origin="upper", alpha=0.9)
    ax.set_xlim(0.0, w)
    ax.set_ylim(0.0, h)


def _km(region: Region, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """World metres to km from the region's south-west corner."""
    return (
        (np.asarray(x, dtype=np.float64) - region.bounds[0]) / 1000.0,
        (np.asarray(y, dtype=np.float64) - region.bounds[1]) / 1000.0,
    )


def _path_by_mode(ax: Axes, region: Region, plan: Plan) -> None:
    wp = plan.waypoints
    if wp is None:
        return
    xs, ys = _km(region, wp.x, wp.y)
    air = wp.level >= 0
    for i in range(len(wp) - 1):
        colour = FLY_COLOUR if (air[i] or air[i + 1]) else DRIVE_COLOUR
        ax.plot(xs[i : i + 2], ys[i : i + 2], color=colour, linewidth=1.6)


def plot_paths(result: ExperimentResult, path: Path) -> Path:
    """Write ``paths.png`` and return its path."""
    regions = result.regions
    fig, axes = plt.subplots(1, len(regions), figsize=(5.2 * len(regions), 5.0), squeeze=False)
    for ax, region in zip(axes[0], regions, strict=True):
        _hillshade(ax, region)
        none = result.showcase.get((region.kind, OptimizerName.NONE))
        bas = result.showcase.get((region.kind, OptimizerName.BAS))
        if none is not None and none.waypoints is not None:
            ax.plot(*_km(region, none.waypoints.x, none.waypoints.y), color="0.3", lw=0.8, ls="--")
        if bas is not None:
            _path_by_mode(ax, region, bas)
            pts = bas.switch_points
            initial = _km(region, [sp.initial_x for sp in pts], [sp.initial_y for sp in pts])
            ax.scatter(*initial, s=40, facecolors="none", edgecolors="k", zorder=5)
            chosen = _km(region, [sp.x for sp in pts], [sp.y for sp in pts])
            ax.scatter(*chosen, s=28, c="gold", edgecolors="k", zorder=6)
        pair = region.pairs[0]
        start, goal = _km(region, *pair.start_xy), _km(region, *pair.goal_xy)
        ax.plot(*start, marker="^", color="lime", markeredgecolor="k", ms=9, zorder=7)
        ax.plot(*goal, marker="*", color="magenta", markeredgecolor="k", ms=12, zorder=7)
        title = region.kind
        if none is not None and bas is not None:
            title += f"\nnone {none.energy_j / 1e3:.0f} kJ, bas {bas.energy_j / 1e3:.0f} kJ"
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("east (km)")
        ax.set_ylabel("north (km)")
        ax.tick_params(labelsize=7)
    handles = [
        Line2D([], [], color=DRIVE_COLOUR, label="bas: drive"),
        Line2D([], [], color=FLY_COLOUR, label="bas: fly"),
        Line2D([], [], color="0.3", ls="--", label="none (searched)"),
        Line2D([], [], ls="", marker="o", mfc="none", mec="k", label="searched switch"),
        Line2D([], [], ls="", marker="o", mfc="gold", mec="k", label="optimised switch"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=80)  # a hillshade compresses poorly: keep the PNG small
    plt.close(fig)
    return path


def plot_soc(result: ExperimentResult, path: Path) -> Path:
    """Write ``soc.png`` and return its path."""
    regions = result.regions
    names = [OptimizerName.NONE, *result.spec.optimizers]
    fig, axes = plt.subplots(1, len(regions), figsize=(5.2 * len(regions), 4.0), squeeze=False)
    colours = plt.get_cmap("tab10")
    for ax, region in zip(axes[0], regions, strict=True):
        for k, name in enumerate(names):
            plan = result.showcase.get((region.kind, name))
            if plan is None or plan.waypoints is None:
                continue
            wp = plan.waypoints
            ax.plot(
                wp.t_s / 60.0,
                wp.soc,
                color=colours(k),
                linewidth=1.2,
                ls="--" if name == OptimizerName.NONE else "-",
                label=f"{name} ({plan.soc_final:.3f})",
            )
        ax.set_title(f"{region.kind}: pair 0, seed 0", fontsize=10)
        ax.set_xlabel("time (min)")
        ax.set_ylabel("SOC")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_ylim(top=float(np.clip(result.spec.robot.battery.soc0 + 0.01, 0, 1.01)))
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
