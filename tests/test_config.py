"""The robot parameter file: round trip, strict keys and ranges, and docs that match the code."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agpipe.config import RobotParams, load_robot, robot_from_dict, robot_to_toml, save_robot
from agpipe.errors import ConfigError

DOCS = Path(__file__).resolve().parents[1] / "docs" / "robot.md"


def test_defaults_are_the_papers_table() -> None:
    e = RobotParams().energy
    assert (e.mass_kg, e.prop_radius_m, e.n_props, e.motor_efficiency) == (39.5, 0.4191, 6, 0.58)
    assert (e.friction_coefficient, e.drag_coefficient, e.v_fly_mps, e.v_drive_mps) == (
        0.06,
        1.5,
        2.0,
        1.0,
    )
    assert (e.area_fly_m2, e.area_drive_m2, e.standby_energy_j) == (0.6, 0.05, 100.0)
    assert (e.air_density_kgpm3, e.gravity_mps2) == (1.2, 9.81)


def test_round_trip_through_toml(tmp_path: Path) -> None:
    robot = (
        RobotParams()
        .with_overrides("energy", motor_efficiency=0.5)
        .with_overrides("limits", max_pitch_deg=18.5)
    )
    path = save_robot(robot, tmp_path / "r.toml")
    back = load_robot(path)
    assert back == robot
    assert back.param_hash() == robot.param_hash() != RobotParams().param_hash()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[energy]\nmotor_eff = 0.5\n", r"unknown key \[energy\] motor_eff"),
        (
            "[energy]\nmotor_efficiency = 1.5\n",
            r"\[energy\] motor_efficiency = 1.5 is out of range",
        ),
        ("[energy]\nmass_kg = nan\n", r"mass_kg = nan is not finite"),
        ("[energy]\nn_props = 2.5\n", r"n_props = 2.5: expected an integer"),
        ('[limits]\nmax_roll_deg = "steep"\n', r"max_roll_deg = 'steep': expected a number"),
        ('[planner]\nheuristic = "euclid"\n', r"heuristic = 'euclid': expected one of"),
        ("[wheels]\nn = 4\n", r"unknown table or key 'wheels'"),
        ("[energy\n", r"not valid TOML"),
    ],
)
def test_bad_files_name_the_file_and_key(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_robot(path)
    assert str(path) in str(info.value)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_robot(tmp_path / "nope.toml")


@settings(max_examples=60, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(
            ["mass_kg", "motor_efficiency", "friction_coefficient", "v_fly_mps", "n_props"]
        ),
        st.one_of(
            st.floats(allow_nan=True, allow_infinity=True),
            st.integers(-5, 100),
            st.text(max_size=3),
        ),
        max_size=3,
    )
)
def test_fuzzed_energy_tables_either_load_or_raise_config_error(table: dict[str, object]) -> None:
    try:
        robot = robot_from_dict({"energy": table})
    except ConfigError:
        return
    # Whatever loads is finite and round-trips.
    assert robot_from_dict(tomllib.loads(robot_to_toml(robot))) == robot


def test_every_key_is_documented() -> None:
    text = DOCS.read_text()
    robot = RobotParams()
    for section in ("energy", "limits", "planner", "battery", "optimiser"):
        obj = getattr(robot, section, None)
        if obj is None:
            continue
        assert f"[{section}]" in text
        for f in dataclasses.fields(obj):
            assert re.search(rf"`{f.name}`", text), (
                f"docs/robot.md does not document [{section}] {f.name}"
            )


def test_robot_kind_round_trips_and_unknown_kind_names_the_key(tmp_path: Path) -> None:
    from agpipe.config import RobotKind, load_robot, robot_from_dict, save_robot

    rover = robot_from_dict({"robot": {"name": "r", "kind": "rover"}})
    assert rover.kind is RobotKind.ROVER and rover.kind.drives and not rover.kind.flies
    path = save_robot(rover, tmp_path / "rover.toml")
    assert load_robot(path).kind is RobotKind.ROVER
    assert robot_from_dict({}).kind is RobotKind.HYBRID
    with pytest.raises(ConfigError, match=r"\[robot\] kind = 'boat'"):
        robot_from_dict({"robot": {"kind": "boat"}})


def test_uncertainty_table_round_trips_and_a_file_without_it_has_none(tmp_path: Path) -> None:
    import math

    from agpipe.energy.uncertainty import EnergyUncertainty

    plain = RobotParams()
    assert plain.uncertainty is None and load_robot(save_robot(plain, tmp_path / "p.toml")) == plain
    assert "uncertainty" not in tomllib.loads(robot_to_toml(plain))  # nor in its param hash
    for dof in (math.inf, 4.5):
        unc = EnergyUncertainty(0.12, 0.2, fly_log_bias=-0.03, dof=dof, source="loo", runs=48)
        robot = plain.with_uncertainty(unc)
        path = save_robot(robot, tmp_path / "r.toml")
        table = tomllib.loads(path.read_text())["uncertainty"]
        assert table == unc.as_dict()
        back = load_robot(path)
        assert back == robot and back.uncertainty == unc
        assert load_robot(save_robot(back.with_uncertainty(None), path)) == plain
        assert back.param_hash() == robot.param_hash() != plain.param_hash()
    # Only the two sigmas are required; an integer dof reads as a number.
    short = tmp_path / "short.toml"
    short.write_text("[uncertainty]\nfly_log_sigma = 0.1\ndrive_log_sigma = 0\ndof = 7\n")
    unc = load_robot(short).uncertainty
    assert unc is not None
    assert (unc.dof, unc.drive_log_sigma, unc.fly_log_bias, unc.source, unc.runs) == (
        7.0,
        0.0,
        0.0,
        "stated",
        0,
    )


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "fly_log_sigma = 0.1\ndrive_log_sigma = 0.1\nsigma = 1\n",
            r"unknown key \[uncertainty\] sigma",
        ),
        ("fly_log_sigma = -0.1\ndrive_log_sigma = 0.1\n", r"fly_log_sigma = -0.1 is out of range"),
        ("fly_log_sigma = nan\ndrive_log_sigma = 0.1\n", r"fly_log_sigma = nan is not finite"),
        ("fly_log_sigma = 0.1\ndrive_log_sigma = 0.1\ndof = 2\n", r"dof = 2.0 is out of range"),
        ("fly_log_sigma = 0.1\ndrive_log_sigma = 0.1\ndof = -inf\n", r"dof = -inf is out of"),
        ('fly_log_sigma = "wide"\ndrive_log_sigma = 0.1\n', r"fly_log_sigma = 'wide': expected"),
        ("fly_log_sigma = 0.1\n", r"\[uncertainty\] lacks the key drive_log_sigma"),
        ("fly_log_sigma = 0.1\ndrive_log_sigma = 0.1\nruns = 2.5\n", r"runs = 2.5: expected an"),
    ],
)
def test_bad_uncertainty_tables_name_the_file_and_key(
    tmp_path: Path, text: str, match: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[uncertainty]\n" + text)
    with pytest.raises(ConfigError, match=match) as info:
        load_robot(path)
    assert str(path) in str(info.value)
