"""Robot parameter file (TOML): energy model, M-index limits, planner and battery settings.

The file has the tables ``[robot]``, ``[energy]``, ``[limits]``, ``[planner]``, ``[battery]``,
``[optimiser]`` (switching-point optimisation, ``docs/optimisation.md``), an optional
``[uncertainty]`` (the predictive distribution of the energy,
:class:`~agpipe.energy.uncertainty.EnergyUncertainty`; without it plans carry no band and
``--risk`` is refused) and an optional ``[calibration]`` (written by ``agpipe calibrate``,
carried along, not used to plan).
Every key is optional; a missing key takes the default below (the paper's robot). An unknown key,
a value of the wrong type, or a value out of range is a :class:`~agpipe.errors.ConfigError` that
names the file and the key. See ``docs/robot.md`` for the meaning of each key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import tomllib
from dataclasses import dataclass, field, fields
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomli_w

from agpipe.errors import ConfigError
from agpipe.files import atomic_path

if TYPE_CHECKING:  # imported where used: agpipe.energy imports this module
    from agpipe.energy.uncertainty import EnergyUncertainty

__all__ = [
    "FORMAT_VERSION",
    "BatteryParams",
    "EnergyParams",
    "LimitParams",
    "OptimiserParams",
    "PlannerParams",
    "RobotKind",
    "RobotParams",
    "load_robot",
    "robot_from_dict",
    "robot_to_dict",
    "robot_to_toml",
    "save_robot",
]

FORMAT_VERSION = 1


@dataclass(frozen=True)
class EnergyParams:
    """The paper's energy model ("Energy Consumption Model") and the choices it leaves open.

    Defaults are the paper's parameter table; ``transform_energy_j`` and ``battery_capacity_wh``
    are not in the paper and are documented choices.
    """

    mass_kg: float = 39.5
    air_density_kgpm3: float = 1.2
    gravity_mps2: float = 9.81
    prop_radius_m: float = 0.4191
    n_props: int = 6
    motor_efficiency: float = 0.58
    friction_coefficient: float = 0.06
    drag_coefficient: float = 1.5
    v_fly_mps: float = 2.0
    v_drive_mps: float = 1.0
    area_fly_m2: float = 0.6
    area_drive_m2: float = 0.05
    standby_energy_j: float = 100.0
    transform_energy_j: float = 1000.0
    battery_capacity_wh: float = 2000.0
    # Choices the paper leaves open.
    standby_mode: str = "per_step"  # "per_step": J per grid move (paper); "per_second": W
    fly_climb_term: bool = True  # add m*g*dh when climbing in flight (paper)
    climb_through_motor_efficiency: bool = False  # divide the climb term by motor_efficiency
    drag_through_motor_efficiency: bool = False  # divide the drag term by motor_efficiency
    drive_slope_term: bool = True  # add m*g*dh when driving uphill
    drive_regen_fraction: float = 0.0  # fraction of m*g*|dh| recovered driving downhill
    transform_time_s: float = 10.0  # duration of one fold/unfold (for the time line)
    # Multipliers of every flight / drive edge energy (1: the model as it is); --risk plans
    # with each mode's energy quantile factor here (agpipe.energy.band.priced_robot).
    fly_energy_scale: float = 1.0
    drive_energy_scale: float = 1.0


@dataclass(frozen=True)
class LimitParams:
    """The maneuverability index (M-index): what the robot can drive, and where it can land."""

    max_pitch_deg: float = 25.0  # along-track slope of a drive edge
    max_roll_deg: float = 20.0  # cross slope of a drive edge
    # A step is a rise over a short distance (a kerb, a ledge): |dh| of a drive move is checked
    # against max_step_m only on moves no longer than step_span_m, where the DEM resolves it; a
    # coarser DEM cannot see steps (its moves' rises are slopes, which max_pitch_deg limits).
    max_step_m: float = 15.0
    step_span_m: float = 1.0
    max_turn_deg: float = 180.0  # heading change between consecutive drive edges (180: no limit)
    landing_max_slope_deg: float = 15.0  # terrain slope where take-off and landing are allowed


@dataclass(frozen=True)
class PlannerParams:
    """Search settings shared by the planners (paper's thresholds and the flight grid)."""

    takeoff_threshold: int = 7  # paper's thre: rejected neighbour evaluations in a row
    heuristic: str = "octile"  # "octile" (admissible on 8-connected grids) or "manhattan" (paper)
    distance_weight_j_per_m: float = 0.0  # optional extra cost per metre on the ground
    dz_m: float = 10.0  # spacing of flight levels
    clearance_m: float = 10.0  # lowest level above the highest terrain in the 3x3 neighbourhood
    ceiling_agl_m: float = 100.0  # highest level above that terrain
    direct_flight_distance_m: float = 300.0  # fly straight to the goal when this close
    c_escape_m: float = 100.0  # trap escape: progress that ends the take-off stage
    c_landing_m: float = 300.0  # trap escape: progress that starts the landing stage
    epsilon_m: float = 10.0  # trap escape: dummy-altitude offset in the take-off stage
    soc_ref: float = 0.3  # SOC used in one flight that forces the landing stage
    max_switches: int = 40  # cap on mode switches (take-offs + landings)
    takeoff_exclusion_m: float = 60.0  # no take-off decision this close to the last landing
    max_expansions: int = 50_000_000  # search budget per phase


@dataclass(frozen=True)
class BatteryParams:
    soc0: float = 1.0  # initial state of charge
    soc_reserve: float = 0.1  # a plan whose SOC falls below this is infeasible
    n_cells: int = 0  # Li-ion/LiPo cells in series (0: not stated); calibration checks voltages


@dataclass(frozen=True)
class OptimiserParams:
    """Switching-point optimisation (paper "Modal Switching Point Optimization").

    Fitness ``F = E + alpha_eff * R`` with ``E`` the energy (J) of the whole path through the
    candidate and ``R = weight_gx*|gx| + weight_gy*|gy| + weight_gz*gz`` at its ground cell, where
    ``gx``, ``gy`` are the terrain gradients (m/m) and ``gz = roughness_m / cell_size_m`` (the
    local residual height per metre of cell, so all three terms are dimensionless).
    ``alpha_eff = alpha * (1 + alpha_soc_gain * max(SOC at the initial point - soc_reserve, 0))``
    (the paper raises alpha when the battery is ample). The BAS keys are the paper's Steps 1-5
    in units of the search box (1.0 = the box's width in that dimension):
    ``d_t = bas_d_decay*d_{t-1} + bas_d_floor`` and ``delta_t = bas_delta_decay*delta_{t-1}``.
    """

    alpha: float = 10_000.0  # J per unit of R
    alpha_soc_gain: float = 0.0  # 0: alpha does not depend on the SOC
    weight_gx: float = 1.0  # a
    weight_gy: float = 1.0  # b
    weight_gz: float = 1.0  # c
    search_radius_m: float = 120.0  # half-width of the search box around the initial point
    penalty_j: float = 1.0e7  # added to F at candidates that cannot be used
    bas_d0: float = 0.5  # initial antennae distance, fraction of the box
    bas_delta0: float = 0.3  # initial step, fraction of the box
    bas_d_decay: float = 0.95
    bas_d_floor: float = 0.01
    bas_delta_decay: float = 0.95


class RobotKind(StrEnum):
    """Which modes a robot has: planners plan only those, calibration fits only those."""

    HYBRID = "hybrid"  # drives and flies (the paper's air-ground robot)
    ROVER = "rover"  # drives only: never takes off
    MULTIROTOR = "multirotor"  # flies only: drive limits are never learned or used

    @property
    def drives(self) -> bool:
        return self is not RobotKind.MULTIROTOR

    @property
    def flies(self) -> bool:
        return self is not RobotKind.ROVER


@dataclass(frozen=True)
class RobotParams:
    name: str = "paper-hexacopter"
    kind: RobotKind = RobotKind.HYBRID
    energy: EnergyParams = field(default_factory=EnergyParams)
    limits: LimitParams = field(default_factory=LimitParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    battery: BatteryParams = field(default_factory=BatteryParams)
    optimiser: OptimiserParams = field(default_factory=OptimiserParams)
    # None: the file has no [uncertainty]: plans carry no band (agpipe.energy.band).
    uncertainty: EnergyUncertainty | None = None
    calibration: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        _validate(self, "<RobotParams>")

    def with_overrides(self, section: str, **values: Any) -> RobotParams:
        """A copy with some keys of one section replaced (validated)."""
        current = getattr(self, section)
        return dataclasses.replace(self, **{section: dataclasses.replace(current, **values)})

    def with_uncertainty(self, uncertainty: EnergyUncertainty | None) -> RobotParams:
        """These parameters with ``uncertainty`` as their ``[uncertainty]`` (None removes it);
        :func:`save_robot` writes it. Calibration's validation calls this with the
        distribution it measured on held-out runs."""
        return dataclasses.replace(self, uncertainty=uncertainty)

    def param_hash(self) -> str:
        """Content hash of every parameter that changes a plan (calibration provenance excluded)."""
        data = robot_to_dict(self)
        data.pop("calibration", None)
        blob = json.dumps(data, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


_SECTIONS: dict[str, type[Any]] = {
    "energy": EnergyParams,
    "limits": LimitParams,
    "planner": PlannerParams,
    "battery": BatteryParams,
    "optimiser": OptimiserParams,
}


def _positive(high: float) -> tuple[float, float, bool]:
    return (0.0, high, False)


def _nonneg(high: float) -> tuple[float, float, bool]:
    return (0.0, high, True)


_FRACTION = (0.0, 1.0, True)
_ANGLE = (0.0, 90.0, False)
# Physical bounds, generous but finite: a mass of 1e308 kg is a typo, and the energy model's
# powers of it overflow before any search starts.
_LENGTH_M = 1e6
_ENERGY_J = 1e9

_RANGES: dict[str, dict[str, tuple[float, float, bool]]] = {
    "energy": {
        "mass_kg": _positive(10_000.0),
        "air_density_kgpm3": _positive(10.0),
        "gravity_mps2": _positive(100.0),
        "prop_radius_m": _positive(20.0),
        "n_props": (1, 64, True),
        "motor_efficiency": (0.0, 1.0, False),
        "friction_coefficient": _nonneg(10.0),
        "drag_coefficient": _nonneg(100.0),
        "v_fly_mps": _positive(300.0),
        "v_drive_mps": _positive(100.0),
        "area_fly_m2": _nonneg(1000.0),
        "area_drive_m2": _nonneg(1000.0),
        "standby_energy_j": _nonneg(_ENERGY_J),
        "transform_energy_j": _nonneg(_ENERGY_J),
        "battery_capacity_wh": _positive(1e7),
        "drive_regen_fraction": _FRACTION,
        "transform_time_s": _nonneg(86_400.0),
        "fly_energy_scale": _positive(1000.0),
        "drive_energy_scale": _positive(1000.0),
    },
    "limits": {
        "max_pitch_deg": _ANGLE,
        "max_roll_deg": _ANGLE,
        "max_step_m": _positive(10_000.0),
        "step_span_m": _positive(10_000.0),
        "max_turn_deg": (0.0, 180.0, True),
        "landing_max_slope_deg": _ANGLE,
    },
    "planner": {
        "takeoff_threshold": (1, 10_000, True),
        "distance_weight_j_per_m": _nonneg(_ENERGY_J),
        "dz_m": _positive(10_000.0),
        "clearance_m": _nonneg(10_000.0),
        "ceiling_agl_m": _positive(100_000.0),
        "direct_flight_distance_m": _nonneg(_LENGTH_M),
        "c_escape_m": _nonneg(_LENGTH_M),
        "c_landing_m": _positive(_LENGTH_M),
        "epsilon_m": _nonneg(10_000.0),
        "soc_ref": (0.0, 1.0, False),
        "max_switches": (0, 10_000, True),
        "takeoff_exclusion_m": _nonneg(_LENGTH_M),
        "max_expansions": (1, 10**12, True),
    },
    "battery": {
        "soc0": (0.0, 1.0, False),
        "soc_reserve": (0.0, 1.0, True),
        "n_cells": (0, 64, True),
    },
    "optimiser": {
        "alpha": _nonneg(1e12),
        "alpha_soc_gain": _nonneg(1e6),
        "weight_gx": _nonneg(1e6),
        "weight_gy": _nonneg(1e6),
        "weight_gz": _nonneg(1e6),
        "search_radius_m": _positive(_LENGTH_M),
        "penalty_j": _positive(1e15),
        "bas_d0": (0.0, 1.0, False),
        "bas_delta0": (0.0, 1.0, False),
        "bas_d_decay": (0.0, 1.0, False),
        "bas_d_floor": _FRACTION,
        "bas_delta_decay": (0.0, 1.0, False),
    },
}

_CHOICES: dict[tuple[str, str], tuple[str, ...]] = {
    ("energy", "standby_mode"): ("per_step", "per_second"),
    ("planner", "heuristic"): ("octile", "manhattan"),
}


def _validate(robot: RobotParams, source: str) -> None:
    if not isinstance(robot.kind, RobotKind):
        raise ConfigError(f"{source}: [robot] kind must be a RobotKind")
    if robot.uncertainty is not None:
        from agpipe.energy.uncertainty import EnergyUncertainty, check_uncertainty

        if not isinstance(robot.uncertainty, EnergyUncertainty):
            raise ConfigError(f"{source}: [uncertainty] must be an EnergyUncertainty")
        check_uncertainty(robot.uncertainty, source)
    for section, cls in _SECTIONS.items():
        obj = getattr(robot, section)
        if not isinstance(obj, cls):
            raise ConfigError(f"{source}: [{section}] must be a {cls.__name__}")
        for f in fields(cls):
            value = getattr(obj, f.name)
            where = f"{source}: [{section}] {f.name}"
            _check_type(where, value, f.type)
            if isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f"{where} = {value} is not finite")
            bounds = _RANGES.get(section, {}).get(f.name)
            if bounds is not None:
                low, high, inclusive = bounds
                ok_low = value >= low if inclusive else value > low
                if not ok_low or value > high:
                    op = ">=" if inclusive else ">"
                    raise ConfigError(
                        f"{where} = {value} is out of range (expected {op} {low} and <= {high})"
                    )
            choices = _CHOICES.get((section, f.name))
            if choices is not None and value not in choices:
                raise ConfigError(f"{where} = {value!r}: expected one of {', '.join(choices)}")
    p = robot.planner
    if p.c_landing_m <= p.c_escape_m:
        raise ConfigError(f"{source}: [planner] c_landing_m must be greater than c_escape_m")
    if p.ceiling_agl_m < p.clearance_m:
        raise ConfigError(f"{source}: [planner] ceiling_agl_m must be at least clearance_m")
    if robot.battery.soc_reserve >= robot.battery.soc0:
        raise ConfigError(f"{source}: [battery] soc_reserve must be below soc0")


def _check_type(where: str, value: Any, annotation: Any) -> None:
    name = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    if name == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where} = {value!r}: expected true or false")
    elif name == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} = {value!r}: expected an integer")
    elif name == "float":
        if isinstance(value, bool) or not isinstance(value, float):
            raise ConfigError(f"{where} = {value!r}: expected a number")
    elif name == "str" and not isinstance(value, str):
        raise ConfigError(f"{where} = {value!r}: expected a string")


def _coerce(section: str, cls: type[Any], table: Any, source: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [{section}] must be a table")
    known = {f.name: f for f in fields(cls)}
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key not in known:
            raise ConfigError(
                f"{source}: unknown key [{section}] {key} (valid keys: {', '.join(sorted(known))})"
            )
        ftype = known[key].type
        tname = ftype if isinstance(ftype, str) else getattr(ftype, "__name__", "")
        if tname == "float" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        values[key] = value
    obj = cls(**values)
    return obj


def _uncertainty(table: Any, source: str) -> EnergyUncertainty:
    """The ``[uncertainty]`` table as an :class:`EnergyUncertainty` (every key but
    ``fly_log_sigma`` and ``drive_log_sigma`` optional; ``dof`` may be ``inf``)."""
    from agpipe.energy.uncertainty import EnergyUncertainty, check_uncertainty

    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [uncertainty] must be a table")
    known = {f.name: f for f in fields(EnergyUncertainty)}
    for key in table:
        if key not in known:
            raise ConfigError(
                f"{source}: unknown key [uncertainty] {key} "
                f"(valid keys: {', '.join(sorted(known))})"
            )
    for key in ("fly_log_sigma", "drive_log_sigma"):
        if key not in table:
            raise ConfigError(f"{source}: [uncertainty] lacks the key {key}")
    values: dict[str, Any] = {}
    for f in fields(EnergyUncertainty):
        value = table.get(f.name, f.default)
        if f.type == "float" and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        _check_type(f"{source}: [uncertainty] {f.name}", value, f.type)
        values[f.name] = value
    unc = EnergyUncertainty.__new__(EnergyUncertainty)
    for key, value in values.items():
        object.__setattr__(unc, key, value)
    check_uncertainty(unc, source)  # the constructor's checks, naming this file
    return unc


def robot_from_dict(data: dict[str, Any], source: str = "<dict>") -> RobotParams:
    """Build and validate robot parameters from a parsed TOML document."""
    allowed = {"format_version", "robot", "calibration", "uncertainty", *_SECTIONS}
    for key in data:
        if key not in allowed:
            raise ConfigError(
                f"{source}: unknown table or key {key!r} (valid: {', '.join(sorted(allowed))})"
            )
    version = data.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise ConfigError(
            f"{source}: format_version {version!r} is not supported (expected {FORMAT_VERSION})"
        )
    robot_table = data.get("robot", {})
    if not isinstance(robot_table, dict) or set(robot_table) - {"name", "kind"}:
        raise ConfigError(f"{source}: [robot] takes only the keys name and kind")
    name = robot_table.get("name", RobotParams.name)
    if not isinstance(name, str):
        raise ConfigError(f"{source}: [robot] name must be a string")
    kind_text = robot_table.get("kind", RobotKind.HYBRID.value)
    kinds = ", ".join(k.value for k in RobotKind)
    if not isinstance(kind_text, str) or kind_text not in {k.value for k in RobotKind}:
        raise ConfigError(f"{source}: [robot] kind = {kind_text!r}: expected one of {kinds}")
    kind = RobotKind(kind_text)
    sections = {s: _coerce(s, cls, data.get(s, {}), source) for s, cls in _SECTIONS.items()}
    calibration = data.get("calibration", {})
    if not isinstance(calibration, dict):
        raise ConfigError(f"{source}: [calibration] must be a table")
    uncertainty = _uncertainty(data["uncertainty"], source) if "uncertainty" in data else None
    robot = RobotParams.__new__(RobotParams)
    fields_in = {
        "name": name,
        "kind": kind,
        **sections,
        "uncertainty": uncertainty,
        "calibration": calibration,
    }
    for key, value in fields_in.items():
        object.__setattr__(robot, key, value)
    _validate(robot, source)
    return robot


def load_robot(path: str | os.PathLike[str] | None) -> RobotParams:
    """Read a robot TOML file; ``None`` gives the paper's robot.

    Raises :class:`~agpipe.errors.ConfigError` naming the file for a missing or unreadable
    file, one that is not UTF-8 text (a binary file given by mistake), invalid TOML, and any bad
    key or value.
    """
    if path is None:
        return RobotParams()
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError as err:
        raise ConfigError(f"robot file {p} does not exist") from err
    except OSError as err:
        raise ConfigError(f"could not read robot file {p}: {err.strerror or err}") from err
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"robot file {p} is not UTF-8 text (byte {raw[err.start]:#04x} at offset "
            f"{err.start}), so not a TOML file"
        ) from err
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"robot file {p} is not valid TOML: {err}") from err
    return robot_from_dict(data, source=str(p))


def robot_to_dict(robot: RobotParams) -> dict[str, Any]:
    out: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "robot": {"name": robot.name, "kind": robot.kind.value},
    }
    for section in _SECTIONS:
        out[section] = dataclasses.asdict(getattr(robot, section))
    if robot.uncertainty is not None:  # a robot without one keeps its hash and its file
        out["uncertainty"] = robot.uncertainty.as_dict()
    if robot.calibration:
        out["calibration"] = robot.calibration
    return out


def robot_to_toml(robot: RobotParams) -> str:
    """The robot file of ``robot`` as TOML text (written by tomli-w, read back by
    :func:`load_robot` to the same parameters)."""
    try:
        return tomli_w.dumps(robot_to_dict(robot))
    except (TypeError, ValueError) as err:
        raise ConfigError(f"robot {robot.name!r} cannot be written as TOML: {err}") from err


def save_robot(robot: RobotParams, path: str | os.PathLike[str]) -> Path:
    """Write the robot TOML atomically (temporary file in the same folder, then rename)."""
    p = Path(path)
    with atomic_path(p) as tmp:
        tmp.write_text(robot_to_toml(robot), encoding="utf-8")
    return p
