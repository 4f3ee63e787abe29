"""One run's driving track, switch places and flight ends, from its streams (pure).

:func:`drive_track` marks the samples that are real driving (on the ground per the mode source,
at the driving speed, and moving by the position itself, so an estimator's drift at rest is not
driving); :func:`switch_places` lists take-offs and landings with the DEM slope there;
:func:`spin_up_on_ground` takes the low-power ends of a flight segment as on the ground.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from agpipe.calibration.features.attitude import body_attitude
from agpipe.calibration.features.motion import MotionFeatures, regime_code
from agpipe.calibration.features.observations import PowerObservations
from agpipe.calibration.features.terrain_track import dem_slopes, slope_at, track_on_dem
from agpipe.calibration.features.timeseries import interp_in_pieces
from agpipe.calibration.fit.limits import DriveTrack, SwitchPlace
from agpipe.calibration.records import CalibrationOptions, RunStreams
from agpipe.calibration.screening import RunScreen
from agpipe.config import RobotKind
from agpipe.terrain import TerrainLayers
from agpipe.types import FloatArray, Mode, SwitchKind, Terrain

__all__ = ["drive_track", "spin_up_on_ground", "switch_places"]


def _displacing(run: RunStreams, motion: MotionFeatures, options: CalibrationOptions) -> np.ndarray:
    """True where the position itself moves at the driving speed: the net displacement over
    ``2 * regime_guard_s`` is at least half the distance the speed says, so an estimator's
    drift at rest (a landed multirotor's wandering position) is not driving."""
    pose = run.pose
    assert pose is not None
    t = motion.t_s
    h = options.regime_guard_s

    def at(values: FloatArray, when: FloatArray) -> FloatArray:
        return interp_in_pieces(pose.t_s, values, when, options.max_gap_s)

    dx = at(pose.x_m, t + h) - at(pose.x_m, t - h)
    dy = at(pose.y_m, t + h) - at(pose.y_m, t - h)
    net = np.hypot(dx, dy) / (2.0 * h)
    with np.errstate(invalid="ignore"):
        return np.asarray(
            (net >= 0.5 * motion.hspeed_mps) & (net >= options.min_drive_speed_mps), bool
        )


def drive_track(
    run: RunStreams,
    motion: MotionFeatures,
    options: CalibrationOptions,
    terrain: Terrain | None,
    layers: TerrainLayers | None,
    notes: list[str],
    kind: RobotKind = RobotKind.HYBRID,
) -> DriveTrack:
    assert run.pose is not None
    t = motion.t_s
    moving = (motion.mode == Mode.DRIVE.code) & (motion.hspeed_mps >= options.min_drive_speed_mps)
    if not kind.drives:
        moving = np.zeros(t.shape, bool)
    else:
        moving &= _displacing(run, motion, options)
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


def switch_places(
    run: RunStreams,
    terrain: Terrain | None,
    layers: TerrainLayers | None,
    options: CalibrationOptions,
) -> tuple[SwitchPlace, ...]:
    modes = run.modes
    if modes is None or run.pose is None or modes.t_s.size < 2:
        return ()
    fly = modes.codes == Mode.FLY.code
    places = []
    for i in np.flatnonzero(fly[1:] != fly[:-1]) + 1:
        kind = SwitchKind.TAKEOFF if fly[i] else SwitchKind.LANDING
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


def spin_up_on_ground(obs: PowerObservations, screen: RunScreen) -> tuple[PowerObservations, int]:
    """Leading and trailing samples of each flight segment that draw less than half of its
    median power: the land detector already says airborne while the rotors spin up (or still
    says so after touch-down). They are ground samples, not flight."""
    mode = obs.mode.copy()
    regime = obs.regime.copy()
    used = obs.used.copy()
    count = 0
    for seg in screen.segments:
        inside = np.flatnonzero(
            (obs.t_s >= seg.t0_s) & (obs.t_s <= seg.t1_s) & (mode == Mode.FLY.code)
        )
        low = obs.power_w[inside] < 0.5 * seg.power_w_median
        for order in (inside, inside[::-1]):
            flags = low if order is inside else low[::-1]
            for i, is_low in zip(order, flags, strict=True):
                if not is_low or mode[i] != Mode.FLY.code:
                    break
                mode[i] = Mode.DRIVE.code
                regime[i] = regime_code("idle")
                used[i] = False
                count += 1
    if not count:
        return obs, 0
    return dataclasses.replace(obs, mode=mode, regime=regime, used=used), count
