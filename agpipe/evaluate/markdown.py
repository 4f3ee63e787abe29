"""The experiment's Markdown report: regions, pairs and the comparison table (pure strings).

Per region and over all regions, one row per optimiser: runs and how many plans are ``ok``,
energy (mean +- std over pairs and seeds), energy saved against ``none`` (the searched plan;
mean +- std of the per-run percentage), search time (wall time of the switching-point
optimisation per plan, cost fields included), the optimiser's own overhead (time outside fitness
evaluations) as a share of that time, how many switching points moved, the mean R at the chosen
points, and a two-sided Wilcoxon signed-rank test of the energies against ``bas``, paired by
(pair, seed), with the count of runs where the optimiser is better / worse / equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.stats import wilcoxon

from agpipe.evaluate.experiment import ExperimentResult, RunRecord
from agpipe.planning.names import OptimizerName

__all__ = ["comparison_rows", "markdown_report", "wilcoxon_vs"]

REFERENCE = OptimizerName.BAS


def wilcoxon_vs(records: Sequence[RunRecord], name: str, ref: str = REFERENCE) -> str:
    """``p=... (better/worse/equal)`` of ``name`` against ``ref`` paired by (region, pair, seed)."""
    if name == ref:
        return "reference"
    a = {(r.region, r.pair, r.seed): r.energy_j for r in records if r.optimizer == name}
    b = {(r.region, r.pair, r.seed): r.energy_j for r in records if r.optimizer == ref}
    keys = sorted(set(a) & set(b))
    if not keys:
        return "n/a"
    x = np.array([a[k] for k in keys])
    y = np.array([b[k] for k in keys])
    diff = x - y
    tol = 1e-9 * np.maximum(np.abs(y), 1.0)
    better = int(np.sum(diff < -tol))
    worse = int(np.sum(diff > tol))
    equal = len(keys) - better - worse
    if better + worse == 0:
        return f"identical ({better}/{worse}/{equal})"
    p = float(wilcoxon(x, y, zero_method="wilcox").pvalue)
    return f"p={p:.2g} ({better}/{worse}/{equal})"


def _mean_std(values: Sequence[float], scale: float = 1.0, digits: int = 1) -> str:
    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64) / scale
    if v.size == 0:
        return "n/a"
    return f"{v.mean():.{digits}f} ± {v.std(ddof=1) if v.size > 1 else 0.0:.{digits}f}"


def comparison_rows(records: Sequence[RunRecord], optimizers: Sequence[str]) -> list[list[str]]:
    """Table rows (strings) of ``records`` for ``optimizers`` in order."""
    rows = []
    for name in optimizers:
        rs = [r for r in records if r.optimizer == name]
        if not rs:
            continue
        time_s = sum(r.time_s for r in rs)
        overhead = sum(r.overhead_s for r in rs)
        switches = sum(r.n_switches for r in rs)
        rows.append(
            [
                f"`{name}`",
                f"{len(rs)}",
                f"{sum(r.status == 'ok' for r in rs)}",
                _mean_std([r.energy_j for r in rs], 1000.0),
                _mean_std([r.saved_pct for r in rs], 1.0, 2),
                f"{1000.0 * time_s / len(rs):.0f}" if time_s > 0 else "-",
                f"{100.0 * overhead / time_s:.1f}" if time_s > 0 and overhead > 0 else "-",
                f"{sum(r.moved for r in rs)}/{switches}",
                _mean_std([r.mean_r for r in rs], 1.0, 3),
                wilcoxon_vs(records, name),
            ]
        )
    return rows


HEADER = [
    "optimiser",
    "runs",
    "ok",
    "energy kJ (mean ± std)",
    "saved vs none % (mean ± std)",
    "search time ms",
    "overhead %",
    "points moved",
    "mean R at the points",
    "Wilcoxon vs bas (better/worse/equal)",
]


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out.extend("| " + " | ".join(row) + " |" for row in rows)
    return out


def markdown_report(result: ExperimentResult, command: str, images: Sequence[str]) -> str:
    """The whole report: set-up, regions and pairs, the tables, the overhead figures."""
    spec = result.spec
    names = [OptimizerName.NONE, "none (re-routed)", *spec.optimizers]
    lines = [
        "# Switching-point optimisation: the paper's comparison reproduced",
        "",
        f"Command: `{command}`",
        "",
        f"DEM `{spec.dem.name}` resampled to {spec.resolution_m:g} m; regions of "
        f"{spec.region_size_m:g} m; {spec.pairs_per_region} start/goal pairs per region "
        f"{spec.pair_distance_m[0]:g}-{spec.pair_distance_m[1]:g} m apart; {spec.seeds} seeds; "
        f"{spec.evaluations} fitness evaluations per switching point for every optimiser; robot "
        f"`{spec.robot.name}` (alpha {spec.robot.optimiser.alpha:g} J, search radius "
        f"{spec.robot.optimiser.search_radius_m:g} m). Run time {result.elapsed_s:.0f} s.",
        "",
        "`none` is the hybrid plan as the searches found it; `none (re-routed)` keeps the "
        "searches' switching points but re-assembles the path along the least-energy segments "
        "between them (what every optimiser's plan does too), so the difference between the two "
        "is the part of the saving that does not come from moving the points.",
        "",
        "## Regions and start/goal pairs",
        "",
    ]
    region_rows = []
    for reg in result.regions:
        r0, c0, size = reg.window
        outcomes = "; ".join(f"{k}: {v}" for k, v in sorted(reg.attempt_outcomes.items()))
        region_rows.append(
            [
                reg.kind,
                f"row {r0}, col {c0}, {size}x{size}",
                ", ".join(f"{b:.0f}" for b in reg.bounds),
                f"{reg.mean_elevation_m:.0f}",
                f"{reg.elevation_range_m:.0f}",
                f"{reg.attempts}",
                outcomes,
            ]
        )
    lines += _table(
        [
            "region",
            "window (12 m cells)",
            "bounds xmin, ymin, xmax, ymax (m)",
            "mean elevation m",
            "p95-p5 m",
            "draws",
            "outcomes of the draws",
        ],
        region_rows,
    )
    lines.append("")
    pair_rows = []
    for reg in result.regions:
        for i, pair in enumerate(reg.pairs):
            p, best = pair.searched, pair.optimal
            pair_rows.append(
                [
                    reg.kind,
                    f"{i}",
                    f"{pair.start_xy[0]:.0f}, {pair.start_xy[1]:.0f}",
                    f"{pair.goal_xy[0]:.0f}, {pair.goal_xy[1]:.0f}",
                    f"{p.energy_j / 1000:.1f}",
                    f"{p.drive_distance_m:.0f} / {p.fly_distance_m:.0f}",
                    f"{p.n_switches}",
                    f"{best.energy_j / 1000:.1f} ({best.n_switches})" if best.ok else best.status,
                ]
            )
    lines += _table(
        [
            "region",
            "pair",
            "start x, y",
            "goal x, y",
            "searched kJ",
            "drive / fly m",
            "switches",
            "optimal kJ (switches)",
        ],
        pair_rows,
    )
    lines += ["", "## Results", ""]
    for reg in result.regions:
        lines += [f"### {reg.kind}", ""]
        rs = [r for r in result.records if r.region == reg.kind]
        lines += _table(HEADER, comparison_rows(rs, names))
        lines.append("")
    lines += ["### all regions", ""]
    lines += _table(HEADER, comparison_rows(result.records, names))
    lines += ["", "## Optimiser overhead", ""]
    over_rows = []
    for name in spec.optimizers:
        rs = [r for r in result.records if r.optimizer == name]
        evals = sum(r.evaluations for r in rs)
        t = sum(r.time_s for r in rs)
        over = sum(r.overhead_s for r in rs)
        fit = sum(r.fitness_s for r in rs)
        fields = sum(r.fields_s for r in rs)
        if evals == 0 or t <= 0:
            continue
        over_rows.append(
            [
                f"`{name}`",
                f"{evals}",
                f"{1e6 * over / evals:.1f}",
                f"{1e6 * fit / evals:.1f}",
                f"{1000 * fields / len(rs):.0f}",
                f"{100 * over / t:.1f}",
                f"{100 * over / (over + fit):.0f}" if over + fit > 0 else "-",
            ]
        )
    lines += _table(
        [
            "optimiser",
            "evaluations",
            "overhead µs/evaluation",
            "fitness µs/evaluation",
            "cost fields ms/plan",
            "overhead % of optimisation time",
            "overhead % of (overhead + evaluations)",
        ],
        over_rows,
    )
    lines += [
        "",
        "Optimisation time is the wall time of `optimise_switch_points` for a plan: the cost "
        "fields (two Dijkstras per switching point, which is what makes an evaluation a few "
        "look-ups), the evaluations, the optimiser, and the re-assembly of the plan.",
        "",
    ]
    lines += [f"![{name}]({name})" for name in images]
    lines.append("")
    return "\n".join(lines)
