"""Calibrate a robot from its runs: prepare each run, fit energy and limits, build the robot file.

:func:`calibrate_runs` takes runs already in memory (:class:`RunStreams`, e.g. from
:func:`agpipe.calibration.dataset.load_ingested`), the prior robot and, optionally, the DEM the
robot drove on; it returns a :class:`CalibrationResult` whose ``robot`` is ready for
:func:`agpipe.config.save_robot`. Nothing here reads or writes files.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import agpipe
from agpipe.calibration.attitude import body_attitude
from agpipe.calibration.fit_energy import EnergyFit, ParamEstimate, fit_energy
from agpipe.calibration.fit_limits import (
    DriveTrack,
    LimitEstimate,
    LimitsFit,
    SwitchPlace,
    fit_limits,
)
from agpipe.calibration.motion import MotionFeatures, motion_features
from agpipe.calibration.observations import (
    PowerObservations,
    SwitchObservation,
    measured_power,
    power_observations,
    switch_observations,
)
from agpipe.calibration.records import (
    MODE_DRIVE,
    MODE_FLY,
    CalibrationOptions,
    RunStreams,
)
from agpipe.calibration.terrain_track import dem_slopes, slope_at, track_on_dem
from agpipe.calibration.timeseries import describe_gaps, interp_in_pieces
from agpipe.calibration.validate import RunEnergyCheck, leave_one_run_out
from agpipe.config import RobotParams
from agpipe.energy.model import joules_per_soc
from agpipe.errors import CalibrationError, ConfigError
from agpipe.terrain import TerrainLayers, derive_layers
from agpipe.types import Terrain

__all__ = ["CalibrationResult", "RunCalibration", "calibrate_runs", "prepare_run"]


@dataclass(frozen=True, eq=False)
class RunCalibration:
    """What one run contributed: its power observations and transitions (energy), its drive
    track and switch places (limits), what it was used for and why not for the rest."""

    run: RunStreams
    observations: PowerObservations | None
    switches: tuple[SwitchObservation, ...]
    track: DriveTrack | None
    places: tuple[SwitchPlace, ...]
    notes: tuple[str, ...]
    power_note: str = ""

    @property
    def used_for(self) -> tuple[str, ...]:
        uses = []
        if (self.observations is not None and self.observations.used.any()) or self.switches:
            uses.append("energy")
        if self.track is not None and self.track.moving.any():
            uses.append("limits")
        return tuple(uses)


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """The calibrated robot (with its ``[calibration]`` table), the prior, every fit, the
    leave-one-run-out check and each run's contribution."""

    robot: RobotParams
    prior: RobotParams
    energy: EnergyFit
    limits: LimitsFit
    validation: tuple[RunEnergyCheck, ...]
    runs: tuple[RunCalibration, ...]
    step_m: float | None
    notes: tuple[str, ...]


def _drive_track(
    run: RunStreams,
    motion: MotionFeatures,
    options: CalibrationOptions,
    terrain: Terrain | None,
    layers: TerrainLayers | None,
    notes: list[str],
) -> DriveTrack:
    assert run.pose is not None
    t = motion.t_s
    moving = (motion.mode == MODE_DRIVE) & (motion.hspeed_mps >= options.min_drive_speed_mps)
    nan = np.full(t.shape, np.nan)
    body_roll, body_pitch, source = nan, nan, ""
    attitude = body_attitude(run.imu, run.pose, motion, options)
    if attitude is None:
        notes.append("no attitude (IMU orientation, accelerometer or pose attitude)")
    else:
        body_roll = interp_in_pieces(attitude.t_s, attitude.roll_rad, t, options.max_gap_s)
        body_pitch = interp_in_pieces(attitude.t_s, attitude.pitch_rad, t, options.max_gap_s)
        source = attitude.source
        notes.extend(f"attitude: {n}" for n in attitude.notes)
    dem_roll, dem_pitch = nan, nan
    if terrain is not None and layers is not None and moving.any():
        on_dem = track_on_dem(run.pose, run.gnss, terrain.grid, options.max_gap_s)
        if on_dem is None:
            notes.append("the track is not on the DEM (neither the pose nor the GNSS fixes)")
        else:
            x, y, how = on_dem
            dem_pitch, dem_roll = dem_slopes(layers, terrain.grid, x, y, motion.heading_rad)
            notes.append(f"DEM under the track from the {how}")
    return DriveTrack(
        run.run_id,
        t,
        moving,
        motion.speed_mps,
        motion.heading_rad,
        body_roll,
        body_pitch,
        dem_roll,
        dem_pitch,
        motion.piece,
        source,
    )


def _switch_places(
    run: RunStreams,
    terrain: Terrain | None,
    layers: TerrainLayers | None,
    options: CalibrationOptions,
) -> tuple[SwitchPlace, ...]:
    modes = run.modes
    if modes is None or run.pose is None or modes.t_s.size < 2:
        return ()
    fly = modes.codes == MODE_FLY
    places = []
    for i in np.flatnonzero(fly[1:] != fly[:-1]) + 1:
        kind = "takeoff" if fly[i] else "landing"
        t = np.array([modes.t_s[i]])
        slope = float("nan")
        if terrain is not None and layers is not None:
            on_dem = track_on_dem(run.pose, run.gnss, terrain.grid, options.max_gap_s)
            if on_dem is not None:
                x = interp_in_pieces(run.pose.t_s, on_dem[0], t, options.max_gap_s)[0]
                y = interp_in_pieces(run.pose.t_s, on_dem[1], t, options.max_gap_s)[0]
                slope = slope_at(layers, terrain.grid, float(x), float(y))
        places.append(SwitchPlace(run.run_id, kind, float(t[0]), slope))
    return tuple(places)


def prepare_run(
    run: RunStreams,
    prior: RobotParams,
    options: CalibrationOptions,
    terrain: Terrain | None = None,
    layers: TerrainLayers | None = None,
) -> RunCalibration:
    """One run's observations for the energy fit and its track for the limits, with notes."""
    notes = list(run.notes)
    for name, series in (("battery", run.battery), ("pose", run.pose)):
        if series is not None and (gap := describe_gaps(name, series.t_s, options.max_gap_s)):
            notes.append(gap)
    motion = None
    if run.pose is not None and run.pose.t_s.size >= 2:
        if run.modes is None:
            notes.append("no mode stream: the run is taken as driving throughout")
        motion = motion_features(run.pose, run.modes, options)
    if run.px4_sitl:
        notes.append(
            "PX4 SITL log: its battery is PX4's simulated one (the SOC drains on a timer, no "
            "current), so it says nothing about the vehicle's energy; not used for energy"
        )
        power = None
        power_note = "PX4 SITL (simulated battery)"
    else:
        breaks = (
            np.concatenate([motion.regime_change_s, motion.mode_change_s])
            if motion is not None
            else None
        )
        power, power_notes = measured_power(
            run.battery, joules_per_soc(prior.energy), options, breaks
        )
        notes += power_notes
        power_note = "; ".join(power_notes) if power is None else power.source
    if run.pose is None or motion is None:
        count = 0 if run.pose is None else run.pose.t_s.size
        notes.append(f"pose stream has {count} sample(s): motion unknown, run not used")
        return RunCalibration(run, None, (), None, (), tuple(notes), "no pose")
    observations = None
    switches: list[SwitchObservation] = []
    if power is not None:
        observations = power_observations(run.run_id, power, motion, options)
        covered = np.isfinite(observations.speed_mps)
        if not covered.any():
            notes.append(
                f"the power ({power.t0_s[0]:.1f}-{power.t1_s[-1]:.1f} s) and the pose "
                f"({run.pose.t_s[0]:.1f}-{run.pose.t_s[-1]:.1f} s) do not overlap in time: "
                "energy not fitted from this run"
            )
        elif not observations.used.any():
            notes.append("no power observation is clear of mode and regime changes")
        switches, switch_notes = switch_observations(run.run_id, run.modes, power, options)
        notes += switch_notes
    track = _drive_track(run, motion, options, terrain, layers, notes)
    if not track.moving.any():
        notes.append(
            f"no driving on the ground at >= {options.min_drive_speed_mps:g} m/s: limits not "
            "learned from this run"
        )
    places = _switch_places(run, terrain, layers, options)
    return RunCalibration(
        run, observations, tuple(switches), track, places, tuple(notes), power_note
    )


def calibrate_runs(
    runs: Sequence[RunStreams],
    prior: RobotParams,
    options: CalibrationOptions | None = None,
    *,
    terrain: Terrain | None = None,
    prior_source: str = "",
    now: dt.datetime | None = None,
) -> CalibrationResult:
    """Fit the energy model and the M-index to ``runs`` (see ``docs/calibration.md``).

    Raises :class:`CalibrationError` when there is no run, and when the fitted robot would not
    be a valid robot file (never expected: every value is bounded).
    """
    if not runs:
        raise CalibrationError("no run to calibrate from")
    options = options if options is not None else CalibrationOptions()
    layers = derive_layers(terrain) if terrain is not None else None
    step_m = options.drive_step_m
    if step_m is None and terrain is not None:
        step_m = terrain.grid.cell_size_m
    prepared = tuple(prepare_run(r, prior, options, terrain, layers) for r in runs)
    observations = {p.run.run_id: p.observations for p in prepared if p.observations is not None}
    switches = {p.run.run_id: p.switches for p in prepared}
    empty_reason = "; ".join(f"{p.run.run_id}: {p.power_note}" for p in prepared)
    energy_fit = fit_energy(
        list(observations.values()),
        [s for ss in switches.values() for s in ss],
        prior.energy,
        options,
        step_m,
        empty_reason=f"no run has a measured power ({empty_reason})",
    )
    limits_fit = fit_limits(
        [p.track for p in prepared if p.track is not None],
        [pl for p in prepared for pl in p.places],
        prior.limits,
        options,
        step_m,
    )
    validation = leave_one_run_out(
        observations, switches, prior.energy, energy_fit.energy, options, step_m
    )
    notes = list(energy_fit.notes) + list(limits_fit.notes)
    when = (now or dt.datetime.now(dt.UTC)).replace(microsecond=0)
    table = calibration_table(
        prepared, energy_fit, limits_fit, validation, prior_source, step_m, when
    )
    try:
        robot = dataclasses.replace(
            prior, energy=energy_fit.energy, limits=limits_fit.limits, calibration=table
        )
    except ConfigError as err:
        raise CalibrationError(f"calibration produced an invalid robot file: {err}") from err
    _check_finite(robot)
    return CalibrationResult(
        robot, prior, energy_fit, limits_fit, validation, prepared, step_m, tuple(notes)
    )


def _check_finite(robot: RobotParams) -> None:
    for section in ("energy", "limits"):
        for key, value in dataclasses.asdict(getattr(robot, section)).items():
            if isinstance(value, float) and not math.isfinite(value):
                raise CalibrationError(f"calibration produced [{section}] {key} = {value}")


def _finite(table: dict[str, Any]) -> dict[str, Any]:
    """The table without non-finite numbers (TOML readers differ on nan)."""
    return {k: v for k, v in table.items() if not (isinstance(v, float) and not math.isfinite(v))}


def _param_row(e: ParamEstimate) -> dict[str, Any]:
    return _finite(
        {
            "status": e.status,
            "prior": e.prior,
            "value": e.value,
            "estimate": e.estimate,
            "ci_low": e.ci_low,
            "ci_high": e.ci_high,
            "std_error": e.std_error,
            "n_samples": e.n_samples,
            "reason": e.reason,
        }
    )


def _limit_row(e: LimitEstimate) -> dict[str, Any]:
    return _finite(
        {
            "status": e.status,
            "prior": e.prior,
            "value": e.value,
            "observed": e.observed,
            "maximum": e.maximum,
            "percentile": e.percentile,
            "n_samples": e.n_samples,
            "source": e.source,
            "reason": e.reason,
        }
    )


def calibration_table(
    prepared: Sequence[RunCalibration],
    energy: EnergyFit,
    limits: LimitsFit,
    validation: Sequence[RunEnergyCheck],
    prior_source: str,
    step_m: float | None,
    when: dt.datetime,
) -> dict[str, Any]:
    """The ``[calibration]`` table of the robot file: provenance and every outcome."""
    table: dict[str, Any] = {
        "date": when.isoformat(),
        "agpipe_version": agpipe.__version__,
        "prior": prior_source or "the paper's robot (built-in default)",
        "runs": [p.run.run_id for p in prepared],
    }
    if step_m is not None:
        table["drive_step_m"] = float(step_m)
    table["sources"] = {
        p.run.run_id: _finite(
            {
                "source": p.run.source,
                "sha256": p.run.sha256,
                "format": p.run.log_format,
                "simulated": p.run.simulated,
                "used_for": list(p.used_for),
            }
        )
        for p in prepared
    }
    table["parameters"] = {e.name: _param_row(e) for e in energy.estimates}
    rows = {e.name.replace(" (body attitude)", "_body"): _limit_row(e) for e in limits.estimates}
    rows[limits.turn_radius.name] = _limit_row(limits.turn_radius)
    table["limits"] = rows
    table["fit"] = {
        r.regime: _finite({"n": r.n, "r2": r.r2, "rmse_w": r.rmse_w, "bias_w": r.bias_w})
        for r in (*energy.regimes, energy.overall)
    }
    if validation:
        table["validation"] = {
            v.run_id: _finite(
                {
                    "measured_j": v.measured_j,
                    "prior_j": v.prior_j,
                    "calibrated_j": v.calibrated_j,
                    "held_out_j": v.held_out_j,
                }
            )
            for v in validation
        }
    return table
