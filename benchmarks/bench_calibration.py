"""Calibration benchmark: held-out (leave-one-run-out) energy error per run, median and p90,
and whether each run's measured energy lies in the 90 % interval of its blind prediction, with
the coverage and the median interval width per fleet.

    .venv/bin/python benchmarks/bench_calibration.py [--real] [--fleet] [--runs-csv]

``--real`` calibrates each of the three real px4-ulog-rs flights of ../shared/data/logs with its
documented prior (three airframes: one flight each, so there is no other run to hold out, and
the error printed is the fit on all, i.e. on that flight) and all real logs with the default
prior. ``--fleet`` builds a SIMULATED fleet of one airframe (agpipe simulate with the true robot
of sample_data/robots/true_robot.toml) with payloads 0-40 % of its mass and junk mixed in (a
zero-current flight, a stuck constant-current sensor, a mode topic repeated at 1 Hz), then
calibrates it without per-run facts and with a runs CSV of the masses. Nothing here is a real
fleet: we do not have one.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agpipe.calibration import calibrate_paths  # noqa: E402
from agpipe.calibration.paths import CalibrationOutput  # noqa: E402
from agpipe.calibration.validate.heldout import RunEnergyCheck  # noqa: E402
from agpipe.config import load_robot  # noqa: E402
from agpipe.logs import ingest_paths  # noqa: E402
from agpipe.logs.formats import discover_logs  # noqa: E402
from tests.calibration.simulated import PATH_A, PATH_B, PATH_C, simulate, write_dem  # noqa: E402

SHARED = REPO.parent / "shared" / "data" / "logs"
CMU = REPO.parent / "shared" / "data" / "fleets" / "cmu_m100"
ROBOTS = REPO / "sample_data" / "robots"
FLIGHTS = {
    "px4_quad_8s_flight_86s.ulg": "px4_quad_8s_prior.toml",
    "px4_x500_4s_mission_89s.ulg": "px4_x500_prior.toml",
    "px4_quad_6s_esc_39s.ulg": "px4_quad_6s_prior.toml",
}
PAYLOADS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.15, 0.35)


def payloads(n: int) -> tuple[float, ...]:
    """``n`` payloads (fractions of the mass) over 0-40 %: :data:`PAYLOADS` first, then evenly
    spaced ones in a fixed shuffled order (so paths A, B and C each get a spread)."""
    if n <= len(PAYLOADS):
        return PAYLOADS[:n]
    extra = np.random.default_rng(0).permutation(np.linspace(0.0, 0.4, n - len(PAYLOADS)))
    return (*PAYLOADS, *(round(float(x), 4) for x in extra))


PATHS = (PATH_A, PATH_B, PATH_C)


def _interval(c: RunEnergyCheck) -> str:
    inside = c.inside_interval
    if inside is None:
        return "90% interval: none"
    return (
        f"90% [{c.held_out_p05_j / 1e3:8.2f}, {c.held_out_p95_j / 1e3:8.2f}] kJ "
        f"{'inside' if inside else 'OUTSIDE'}"
    )


def _print(
    title: str, output: CalibrationOutput, held_out: bool = True, role: str = "fit"
) -> list[float]:
    """Per run: measured energy, held-out (or fit) error, the 90 % interval and whether the
    measured energy lies inside; then median/p90 |error|, coverage and median relative width
    over the used runs (the ``--holdout`` runs with ``role="holdout"``)."""
    result = output.result
    print(f"\n## {title}\n{result.screen_summary}")
    for line in result.contradictions:
        print(f"prior mismatch: {line}")
    errors: list[float] = []
    inside: list[bool] = []
    widths: list[float] = []
    for c in result.validation:
        err = c.held_out_error if held_out else c.calibrated_error
        counted = c.role == role and (c.used_for_energy or role == "holdout")
        used = "used" if c.used_for_energy else f"excluded ({c.excluded_reason[:40]})"
        print(
            f"{c.run_id:24s} {c.role:7s} {used:50s} measured {c.measured_j / 1e3:8.2f} kJ  "
            f"{'held out' if held_out else 'fit'} {err:+8.2%}  {_interval(c)}  "
            f"{c.held_out_basis[:50]}"
        )
        if counted and math.isfinite(err):
            errors.append(abs(err))
            if held_out and c.inside_interval is not None:
                inside.append(c.inside_interval)
                widths.append((c.held_out_p95_j - c.held_out_p05_j) / c.held_out_j)
    if errors:
        print(
            f"|error| over {len(errors)} {role} runs: median {np.median(errors):.2%}, "
            f"p90 {np.percentile(errors, 90):.2%}"
        )
    if inside:
        print(
            f"90% interval: coverage {np.mean(inside):.1%} ({sum(inside)} of {len(inside)}), "
            f"median width {np.median(widths):.1%} of the prediction"
        )
    unc = result.uncertainty
    if unc is not None:
        print(
            f"[uncertainty] written: fly bias {unc.fly_log_bias:+.4f} sigma "
            f"{unc.fly_log_sigma:.4f}, drive bias {unc.drive_log_bias:+.4f} sigma "
            f"{unc.drive_log_sigma:.4f}, dof {unc.dof:g} ({unc.source})"
        )
    return errors


def real(work: Path) -> None:
    for log, prior in FLIGHTS.items():
        out = calibrate_paths(
            [SHARED / log], work / f"{log}.toml", prior=ROBOTS / prior, report=work / log
        )
        _print(f"{log} with {prior} (one flight: fit-on-all error)", out, held_out=False)
    out = calibrate_paths([SHARED], work / "all.toml", report=work / "all")
    _print("all real logs, default prior", out, held_out=False)


def _edit_battery(folder: Path, how: str) -> None:
    (run,) = [p for p in folder.iterdir() if p.is_dir()]
    path = run / "battery.parquet"
    table = pq.read_table(path)
    current = table.column("current_a").to_numpy()
    if how == "zero":
        current = np.zeros_like(current)
    else:
        current = np.full_like(current, float(np.median(current)))
    voltage = table.column("voltage_v").to_numpy()
    table = table.set_column(table.schema.get_field_index("current_a"), "current_a", [current])
    i = table.schema.get_field_index("power_w")
    table = table.set_column(i, table.schema.field(i), [pa.array(voltage * current)])
    pq.write_table(table, path)


def _one_hz_modes(folder: Path) -> None:
    """Rewrite the mode table as a 1 Hz std_msgs/String topic: one row per second."""
    (run,) = [p for p in folder.iterdir() if p.is_dir()]
    path = run / "mode.parquet"
    table = pq.read_table(path).to_pandas()
    t = table["t_ns"].to_numpy()
    grid = np.arange(t[0], t[-1] + 60_000_000_000, 1_000_000_000)
    idx = np.searchsorted(t, grid, side="right") - 1
    out = table.iloc[idx].copy()
    out["t_ns"] = grid
    pq.write_table(
        pa.Table.from_pandas(out, schema=pq.read_schema(path), preserve_index=False), path
    )


def fleet(work: Path, n_runs: int = len(PAYLOADS)) -> None:
    truth = load_robot(ROBOTS / "true_robot.toml")
    dem = write_dem(work / "plane.tif")
    folders: list[Path] = []
    masses: dict[str, float] = {}
    for i, payload in enumerate(payloads(n_runs)):
        name = f"p{round(payload * 100):02d}_{i}"
        robot = dataclasses.replace(
            truth,
            energy=dataclasses.replace(truth.energy, mass_kg=truth.energy.mass_kg * (1 + payload)),
        )
        bag = work / f"{name}.bag"
        simulate(PATHS[i % 3], robot, dem, bag, seed=10 + i)
        folder = work / name
        ingest_paths([bag], folder).raise_for_failures()
        folders.append(folder)
        masses[name] = robot.energy.mass_kg
    for junk, how in (("junk_zero_current", "zero"), ("junk_stuck_current", "constant")):
        bag = work / f"{junk}.bag"
        simulate(PATH_A, truth, dem, bag, seed=99)
        folder = work / junk
        ingest_paths([bag], folder).raise_for_failures()
        _edit_battery(folder, how)
        folders.append(folder)
    _one_hz_modes(folders[1])
    prior = ROBOTS / "paper.toml"
    out = calibrate_paths(folders, work / "fleet.toml", prior=prior, dem=dem, report=work / "f")
    for c in out.result.configurations:
        print(f"configuration {c.name}: {c.hover_power_w:.1f} W, runs {', '.join(c.runs)}")
    _print("SIMULATED fleet, no per-run facts", out)
    runs_csv = work / "runs.csv"
    with runs_csv.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["run_id", "mass_kg"])
        writer.writerows(masses.items())
    out = calibrate_paths(
        folders, work / "fleet_m.toml", prior=prior, dem=dem, report=work / "fm", runs_csv=runs_csv
    )
    _print("SIMULATED fleet, runs CSV with each run's mass", out)


def cmu(work: Path) -> None:
    """The real CMU DJI Matrice 100 fleet (48 flights): leave-one-run-out with each flight's
    payload from parameters.csv, and without it (every flight at the prior's mass)."""
    profile = REPO / "examples" / "profiles" / "cmu_m100.toml"
    prior = ROBOTS / "dji_m100_prior.toml"
    folder = work / "cmu"
    found = discover_logs([CMU / "flights"], tables=True)
    ingest_paths([], folder, profile, logs=found.logs).raise_for_failures()
    out = calibrate_paths(
        [folder],
        work / "m100.toml",
        prior=prior,
        report=work / "cmu_report",
        profile=str(profile),
        runs_csv=CMU / "parameters.csv",
    )
    _print("REAL CMU M100 fleet, payload per flight (parameters.csv)", out)
    out = calibrate_paths(
        [folder], work / "m100_nofacts.toml", prior=prior, report=work / "cmu_nofacts"
    )
    _print("REAL CMU M100 fleet, no per-run facts", out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", action="store_true")
    parser.add_argument("--fleet", action="store_true")
    parser.add_argument("--cmu", action="store_true", help="only the real CMU M100 fleet")
    parser.add_argument(
        "--fleet-runs",
        type=int,
        default=len(PAYLOADS),
        help="simulated runs with payloads over 0-40 %% (besides the two junk runs)",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if args.cmu:
            cmu(work)
            return
        if args.real or not args.fleet:
            if SHARED.is_dir():
                real(work)
            else:
                print(f"{SHARED} is absent: no real logs")
        if args.fleet or not args.real:
            fleet(work, args.fleet_runs)


if __name__ == "__main__":
    main()
