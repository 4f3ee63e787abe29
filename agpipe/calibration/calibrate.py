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

import numpy as np

from agpipe.calibration.features.motion import motion_features
from agpipe.calibration.features.observations import (
    PowerObservations,
    SwitchObservation,
    measured_power,
    power_observations,
    switch_observations,
)
from agpipe.calibration.features.timeseries import describe_gaps
from agpipe.calibration.features.tracks import drive_track, spin_up_on_ground, switch_places
from agpipe.calibration.fit.energy import fit_energy
from agpipe.calibration.fit.estimates import EnergyFit
from agpipe.calibration.fit.limits import (
    LimitsFit,
    fit_limits,
)
from agpipe.calibration.fit.structure import StructureChoice, choose_structure
from agpipe.calibration.fleet.configurations import (
    Configuration,
    HoverProxy,
    configurations,
    hover_proxy,
    run_hover,
    with_hover_power,
)
from agpipe.calibration.prepared import RunCalibration
from agpipe.calibration.records import (
    CalibrationOptions,
    RunStreams,
)
from agpipe.calibration.report.robot_table import calibration_table
from agpipe.calibration.screening import RunScreen, fleet_screen, prior_contradictions, screen_run
from agpipe.calibration.validate.heldout import (
    RunEnergyCheck,
    leave_one_run_out,
    predictable,
    run_energy_j,
)
from agpipe.config import EnergyParams, RobotKind, RobotParams
from agpipe.energy.model import joules_per_soc
from agpipe.errors import CalibrationError, ConfigError
from agpipe.terrain import TerrainLayers, derive_layers
from agpipe.types import Terrain

__all__ = ["CalibrationResult", "RunCalibration", "calibrate_runs", "prepare_run"]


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
    kind: RobotKind = RobotKind.HYBRID
    structure: StructureChoice | None = None
    contradictions: tuple[str, ...] = ()
    configurations: tuple[Configuration, ...] = ()
    holdout: tuple[RunCalibration, ...] = ()
    proxy: HoverProxy | None = None

    @property
    def screen_summary(self) -> str:
        """One line: runs used and excluded for energy, with the main reasons."""
        used = sum(1 for p in self.runs if "energy" in p.used_for)
        reasons: dict[str, int] = {}
        for p in self.runs:
            if "energy" not in p.used_for:
                why = _why_not(p).split(" (")[0].split(":")[0]
                reasons[why] = reasons.get(why, 0) + 1
        main = ", ".join(f"{n} {r}" for r, n in sorted(reasons.items(), key=lambda x: -x[1]))
        excluded = len(self.runs) - used
        return f"runs for energy: {used} used, {excluded} excluded" + (f" ({main})" if main else "")


def prepare_run(
    run: RunStreams,
    prior: RobotParams,
    options: CalibrationOptions,
    terrain: Terrain | None = None,
    layers: TerrainLayers | None = None,
    kind: RobotKind | None = None,
) -> RunCalibration:
    """One run's observations for the energy fit (screened: see
    :mod:`agpipe.calibration.screening`) and its track for the limits, with notes. ``kind`` is
    the robot kind that made the run (default: the prior's)."""
    kind = kind if kind is not None else prior.kind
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
    screen = screen_run(run, power, power_note, kind)
    if run.pose is None or motion is None:
        count = 0 if run.pose is None else run.pose.t_s.size
        notes.append(f"pose stream has {count} sample(s): motion unknown, run not used")
        screen = dataclasses.replace(
            screen, used_for_energy=False, reason=screen.reason or "no pose: motion unknown"
        )
        return RunCalibration(run, None, (), None, (), tuple(notes), "no pose", screen, kind)
    observations = None
    switches: list[SwitchObservation] = []
    if power is not None:
        observations = power_observations(run.run_id, power, motion, options)
        observations = dataclasses.replace(
            observations,
            used=observations.used & screen.segment_mask(observations.t_s),
            mass_kg=np.full(observations.t_s.shape, run.mass_kg),
        )
        observations, trimmed = spin_up_on_ground(observations, screen)
        if trimmed:
            notes.append(
                f"{trimmed} observation(s) at the ends of flights draw under half the flight's "
                "median power (rotors spinning up or down on the ground): taken as on the ground"
            )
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
    track = drive_track(run, motion, options, terrain, layers, notes, kind)
    if not kind.drives:
        notes.append(f"a {kind.value} does not drive: no drive limits from this run")
    elif not track.moving.any():
        notes.append(
            f"no driving on the ground at >= {options.min_drive_speed_mps:g} m/s: limits not "
            "learned from this run"
        )
    places = switch_places(run, terrain, layers, options)
    return RunCalibration(
        run, observations, tuple(switches), track, places, tuple(notes), power_note, screen, kind
    )


def robot_kind(runs: Sequence[RunStreams], prior: RobotParams) -> tuple[RobotKind, list[str]]:
    """The kind the logs say (PX4's MAV_TYPE) when every log that says one agrees, else the
    prior's; and the contradiction when it differs from the prior's."""
    said = {str(r.vehicle["kind"]) for r in runs if "kind" in r.vehicle}
    if len(said) != 1:
        return prior.kind, []
    kind = RobotKind(said.pop())
    if kind is prior.kind:
        return kind, []
    return kind, [
        f"robot kind: the logs say {kind.value} (PX4 MAV_TYPE), the prior {prior.kind.value}; "
        f"calibrated as a {kind.value}"
    ]


def _screened(p: RunCalibration, screen: RunScreen) -> RunCalibration:
    obs = p.observations
    if obs is not None and not screen.used_for_energy:
        obs = dataclasses.replace(obs, used=np.zeros(obs.t_s.shape, bool))
    switches = p.switches if screen.used_for_energy else ()
    return dataclasses.replace(p, observations=obs, switches=switches, screen=screen)


def calibrate_runs(
    runs: Sequence[RunStreams],
    prior: RobotParams,
    options: CalibrationOptions | None = None,
    *,
    terrain: Terrain | None = None,
    prior_source: str = "",
    now: dt.datetime | None = None,
    holdout: Sequence[RunStreams] = (),
) -> CalibrationResult:
    """Fit the energy model and the M-index to ``runs`` (see ``docs/calibration.md``) and
    predict the ``holdout`` runs with it.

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
    kind, contradictions = robot_kind([*runs, *holdout], prior)
    notes: list[str] = []

    def run_kind(r: RunStreams) -> RobotKind:
        return RobotKind(str(r.vehicle["kind"])) if "kind" in r.vehicle else kind

    every = [*runs, *holdout]
    prepared_all = [prepare_run(r, prior, options, terrain, layers, run_kind(r)) for r in every]
    raw_screens = [p.screen for p in prepared_all if p.screen is not None]
    screens, hover_bad = fleet_screen(raw_screens, every, prior)
    by_id = {sc.run_id: sc for sc in screens}
    prepared_all = [_screened(p, by_id[p.run.run_id]) for p in prepared_all]
    contradictions += prior_contradictions(screens, every, prior, hover_bad)
    prepared = tuple(prepared_all[: len(runs)])
    held = tuple(prepared_all[len(runs) :])
    observations = {p.run.run_id: p.observations for p in prepared if p.observations is not None}
    switches = {p.run.run_id: p.switches for p in prepared}
    obs_list = list(observations.values())
    sw_list = [s for ss in switches.values() for s in ss]
    structure = choose_structure(obs_list, sw_list, prior.energy, options, step_m, kind)
    fit_step = structure.fit_step_m if step_m is None else step_m
    fixed = {"drag_coefficient": "drag off (the chosen structure)"} if structure.drag_off else {}
    empty_reason = "; ".join(
        f"{p.run.run_id}: {p.screen.reason if p.screen and p.screen.reason else p.power_note}"
        for p in prepared
    )
    energy_fit = fit_energy(
        obs_list,
        sw_list,
        structure.energy,
        options,
        fit_step,
        empty_reason=f"no run has a measured power ({empty_reason})",
        kind=kind,
        fixed=fixed,
    )
    energy_fit = _written_standby(energy_fit, prior, step_m, fit_step)
    limits_fit = fit_limits(
        [p.track for p in prepared if p.track is not None],
        [pl for p in prepared for pl in p.places],
        prior.limits,
        options,
        step_m,
    )
    if not kind.drives:
        limits_fit = _no_drive_limits(limits_fit, prior, kind)
    fleet = _fleet(prepared, held, energy_fit, structure.energy, options, fit_step, fixed, kind)
    notes += [*energy_fit.notes, *limits_fit.notes, *fleet.notes]
    when = (now or dt.datetime.now(dt.UTC)).replace(microsecond=0)
    table = calibration_table(
        prepared, energy_fit, limits_fit, fleet.checks, prior_source, step_m, when
    )
    table["kind"] = kind.value
    table["structure"] = structure.summary
    table["contradictions"] = list(contradictions)
    if fleet.configurations:
        table["configurations"] = {
            c.name: {"runs": list(c.runs), "hover_power_w": c.hover_power_w}
            for c in fleet.configurations
        }
    try:
        robot = dataclasses.replace(
            prior,
            kind=kind,
            energy=energy_fit.energy,
            limits=limits_fit.limits,
            calibration=table,
        )
    except ConfigError as err:
        raise CalibrationError(f"calibration produced an invalid robot file: {err}") from err
    _check_finite(robot)
    return CalibrationResult(
        robot,
        prior,
        energy_fit,
        limits_fit,
        fleet.checks,
        prepared,
        step_m,
        tuple(notes),
        kind=kind,
        structure=structure,
        contradictions=tuple(contradictions),
        configurations=tuple(fleet.configurations),
        holdout=held,
        proxy=fleet.proxy,
    )


def _written_standby(
    fit: EnergyFit, prior: RobotParams, step_m: float | None, fit_step: float | None
) -> EnergyFit:
    """A per-step standby fitted on the nominal step (no grid step known) is J per metre: the
    J per grid move needs the step, so the robot file keeps the prior's value."""
    e = fit.estimate("standby_energy_j")
    if fit.energy.standby_mode != "per_step" or step_m is not None or fit_step is None:
        return fit
    if e.status != "fitted":
        return fit
    why = (
        f"the per-step standby is {e.estimate:.4g} J per metre of axis move; the J per grid "
        "move is that times the grid step (give --dem or --drive-step to write it)"
    )
    kept = dataclasses.replace(e, value=e.prior, status="prior", reason=why)
    estimates = tuple(kept if x.name == e.name else x for x in fit.estimates)
    energy = dataclasses.replace(fit.energy, standby_energy_j=e.prior)
    return dataclasses.replace(fit, energy=energy, estimates=estimates)


def _no_drive_limits(fit: LimitsFit, prior: RobotParams, kind: RobotKind) -> LimitsFit:
    why = f"a {kind.value} does not drive: drive limits are not learned (the prior's stay)"
    drive_keys = ("max_pitch_deg", "max_roll_deg", "max_turn_deg", "max_step_m")
    estimates = tuple(
        dataclasses.replace(e, value=e.prior, status="prior", reason=why)
        if e.name.split(" ")[0] in drive_keys
        else e
        for e in fit.estimates
    )
    values = {k: getattr(prior.limits, k) for k in drive_keys}
    limits = dataclasses.replace(fit.limits, **values)
    radius = dataclasses.replace(fit.turn_radius, status="prior", reason=why)
    return dataclasses.replace(fit, limits=limits, estimates=estimates, turn_radius=radius)


@dataclass(frozen=True, eq=False)
class _Fleet:
    checks: tuple[RunEnergyCheck, ...]
    configurations: list[Configuration]
    proxy: HoverProxy | None
    notes: list[str]


def _fleet(
    prepared: Sequence[RunCalibration],
    held: Sequence[RunCalibration],
    energy_fit: EnergyFit,
    base: EnergyParams,
    options: CalibrationOptions,
    step: float | None,
    fixed: dict[str, str],
    kind: RobotKind,
) -> _Fleet:
    """Configurations, the hover-thrust proxy and every run's energy check (fit and held out)."""
    obs = {p.run.run_id: p.observations for p in prepared if p.observations is not None}
    switches = {p.run.run_id: p.switches for p in prepared}
    used = [
        r
        for r, o in obs.items()
        if o.used.any() and next(p for p in prepared if p.run.run_id == r).used_for
    ]
    energy = energy_fit.energy
    notes: list[str] = []
    hovers = run_hover({r: obs[r] for r in used}, energy, options, step) if kind.flies else []
    has_mass = any(np.isfinite(obs[r].mass_kg).any() for r in used)
    configs = configurations(hovers) if len(hovers) >= 2 else []
    calibrated: dict[str, EnergyParams] = dict.fromkeys(obs, energy)
    config_of = {run: c.name for c in configs for run in c.runs}
    if len(configs) > 1:
        notes.append(
            f"{len(configs)} configurations: the runs' hover powers differ beyond their "
            "intervals ("
            + "; ".join(f"{c.name} {c.hover_power_w:.1f} W: {', '.join(c.runs)}" for c in configs)
            + ")"
            + (" even with each run's own mass" if has_mass else "")
        )
        if not has_mass:
            for c in configs:
                for run in c.runs:
                    calibrated[run] = with_hover_power(energy, c.hover_power_w)
    thrust = {
        p.run.run_id: float(p.run.vehicle["hover_thrust"])
        for p in (*prepared, *held)
        if "hover_thrust" in p.run.vehicle
    }
    proxy = None if has_mass else hover_proxy(hovers, thrust)
    if has_mass:
        notes += _thrust_mass_note({r: float(obs[r].mass_kg[0]) for r in used}, thrust)
    if proxy is not None:
        notes.append(
            f"PX4 hover thrust as a mass proxy over {proxy.n} runs: hover power ~ thrust^"
            f"{proxy.b:.2f} (R2 {proxy.r2:.2f}; leave-one-out hover power error median "
            f"{proxy.loo_error:.1%})"
        )

    def refit(others: Sequence[str]) -> EnergyParams:
        fit = fit_energy(
            [obs[r] for r in others],
            [s for r in others for s in switches.get(r, ())],
            base,
            options,
            step,
            kind=kind,
            fixed=fixed,
        )
        return fit.energy

    def predict(
        run_id: str, o: PowerObservations, params: EnergyParams, training: Sequence[str], how: str
    ) -> tuple[EnergyParams, str]:
        if np.isfinite(o.mass_kg).any():
            return params, f"{how} with the run's own mass (runs CSV)"
        if run_id in thrust:
            loo = hover_proxy([h for h in hovers if h.run_id in training], thrust)
            if loo is not None:
                hover = loo.predict(thrust[run_id])
                return with_hover_power(params, hover), (
                    f"{how}; its hover power {hover:.1f} W from its hover thrust estimate"
                )
        return params, how

    def held_out(run_id: str, others: Sequence[str]) -> tuple[EnergyParams, str] | None:
        return predict(run_id, obs[run_id], refit(others), others, "fit on the other runs")

    checks = list(
        leave_one_run_out(
            obs, switches, base, calibrated, options, step, used=used, held_out=held_out
        )
    )
    by_run = {p.run.run_id: p for p in prepared}
    out: list[RunEnergyCheck] = []
    for check in checks:
        p = by_run[check.run_id]
        out.append(
            dataclasses.replace(
                check,
                used_for_energy=check.run_id in used,
                excluded_reason="" if check.run_id in used else _why_not(p),
                configuration=config_of.get(check.run_id, ""),
            )
        )
    for p in held:
        o = p.observations
        if o is None:
            continue
        mask = predictable(o, base, step)
        if not mask.any():
            continue
        params, basis = predict(p.run.run_id, o, energy, used, "the fit on all runs")
        measured, prior_j = run_energy_j(o, p.switches, base, mask, step)
        _, value = run_energy_j(o, p.switches, params, mask, step)
        ok = p.screen is None or p.screen.used_for_energy
        out.append(
            RunEnergyCheck(
                p.run.run_id,
                float(np.sum(o.duration_s[mask])),
                measured,
                prior_j,
                value,
                value,
                used_for_energy=False,
                excluded_reason="" if ok else _why_not(p),
                role="holdout",
                held_out_basis=basis,
            )
        )
    return _Fleet(tuple(out), configs, proxy, notes)


def _thrust_mass_note(mass: dict[str, float], thrust: dict[str, float]) -> list[str]:
    """How well PX4's hover thrust predicts the runs CSV masses (mass ~ thrust^b, log fit)."""
    pairs = [(thrust[r], m) for r, m in mass.items() if r in thrust and math.isfinite(m)]
    if len(pairs) < 3 or len({p[0] for p in pairs}) < 2:
        return []
    x, y = np.log([p[0] for p in pairs]), np.log([p[1] for p in pairs])
    b, a = np.polyfit(x, y, 1)
    resid = y - (a + b * x)
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss if ss > 0 else math.nan
    error = float(np.median(np.abs(np.exp(resid) - 1.0)))
    return [
        f"PX4 hover thrust against the runs CSV masses over {len(pairs)} runs: mass ~ "
        f"thrust^{b:.2f}, R2 {r2:.2f}, median mass error {error:.1%}"
    ]


def _why_not(p: RunCalibration) -> str:
    if p.screen is not None and p.screen.reason:
        return p.screen.reason
    return "no power observation clear of mode and regime changes"


def _check_finite(robot: RobotParams) -> None:
    for section in ("energy", "limits"):
        for key, value in dataclasses.asdict(getattr(robot, section)).items():
            if isinstance(value, float) and not math.isfinite(value):
                raise CalibrationError(f"calibration produced [{section}] {key} = {value}")
