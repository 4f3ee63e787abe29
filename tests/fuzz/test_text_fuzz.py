"""Random bytes and text as scenario CSV, robot TOML, profile file, pipeline TOML, telemetry
CSV (through a table profile) and per-run facts CSV (through a column map): every
outcome is a result or an error of agpipe's tree, never another exception; and the robot file
written with tomli-w reads back to the same robot.

Bounded for ``make test``; ``AGPIPE_FUZZ_EXAMPLES=10000`` runs the long version (docs/ingest.md).
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agpipe.batch.scenarios import read_scenarios
from agpipe.config import RobotParams, load_robot, robot_to_dict, save_robot
from agpipe.errors import AgpipeError
from agpipe.logs.formats import LogFormat, LogPath
from agpipe.logs.ingest import ingest_log
from agpipe.logs.profile_file import load_profile, profile_from_dict
from agpipe.pipeline.spec import load_pipeline
from agpipe.run_facts import parse_runs_map, read_run_facts

EXAMPLES = int(os.environ.get("AGPIPE_FUZZ_EXAMPLES", "60"))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=EXAMPLES <= 100,
)
REPO = Path(__file__).resolve().parents[2]

# Text near the formats: their own keys, quotes, brackets and line breaks, plus anything.
CSV_PIECES = st.sampled_from(
    ["scenario_id", "dem", "start_x", "goal_y", ",", '"', "\n", "\r\n", "1e308", "nan", "-0", "a"]
)
TABLE_PIECES = st.sampled_from(
    ["time", "volts", "amps", "x", "y", ",", '"', "\n", "\r\n", "1e308", "1e19", "nan", "NA", "-1"]
)
FACTS_PIECES = st.sampled_from(
    ["flight", "payload", "date", "local_time", ",", '"', "\n", "2019-04-07", "9:36", "25:99", "-5"]
)
TABLE_PROFILE = profile_from_dict(
    {
        "base": "table",
        "battery": {"voltage_v": "volts", "current_a": "amps"},
        "pose": {"x_m": "x", "y_m": "y"},
    },
    "fuzz.toml",
)
TOML_PIECES = st.sampled_from(
    ["[robot]", "[battery]", "[planner]", "kind", "=", '"', "'''", "\n", "[[x]]", "1", "inf", "{"]
)


def _nearly(pieces: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    return st.lists(st.one_of(pieces, st.text(max_size=8)), max_size=40).map("".join)


CONTENT = st.one_of(
    st.binary(max_size=400),
    st.text(max_size=400).map(lambda t: t.encode("utf-8", "surrogatepass")),
)


@st.composite
def _robot_toml(draw: st.DrawFn) -> bytes:
    """Valid TOML documents shaped like robot files, with random values in a few places."""
    data = robot_to_dict(RobotParams())
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    scalars = st.one_of(
        st.booleans(), st.integers(-(2**63), 2**63 - 1), st.floats(), st.text(max_size=10)
    )
    for section in draw(st.lists(st.sampled_from(sorted(out)), max_size=3)):
        table = out[section]
        if isinstance(table, dict) and table:
            table[draw(st.sampled_from(sorted(table)))] = draw(scalars)
        else:
            out[section] = draw(scalars)
    return tomli_w.dumps(out).encode()


def _check(load: Callable[[Path], object], content: bytes, name: str, suffix: str = "") -> None:
    with tempfile.TemporaryDirectory(prefix="agpipe-fuzz-") as tmp:
        path = Path(tmp) / f"{name}{suffix}"
        path.write_bytes(content)
        try:
            load(path)
        except AgpipeError as err:
            assert str(path) in str(err) or path.name in str(err), err


@FUZZ
@given(content=st.one_of(CONTENT, _nearly(CSV_PIECES).map(str.encode)))
def test_scenario_csv_never_escapes(content: bytes) -> None:
    _check(lambda p: read_scenarios(p, p.parent / "out"), content, "scenarios.csv")


@FUZZ
@given(content=st.one_of(CONTENT, _nearly(TABLE_PIECES).map(str.encode)))
def test_telemetry_csv_never_escapes(content: bytes) -> None:
    def ingest(path: Path) -> object:
        return ingest_log(LogPath(path, LogFormat.CSV), path.parent / "out", TABLE_PROFILE)

    _check(ingest, content, "run.csv")


@FUZZ
@given(content=st.one_of(CONTENT, _nearly(FACTS_PIECES).map(str.encode)))
def test_runs_facts_csv_never_escapes(content: bytes) -> None:
    runs_map = parse_runs_map(
        "run_id=flight,payload_kg=payload:g,start_date=date,start_time=local_time"
    )
    _check(lambda p: read_run_facts(p, runs_map, AgpipeError), content, "parameters.csv")


@FUZZ
@given(content=st.one_of(CONTENT, _nearly(TOML_PIECES).map(str.encode), _robot_toml()))
def test_robot_toml_never_escapes(content: bytes) -> None:
    _check(load_robot, content, "robot.toml")


@FUZZ
@given(content=st.one_of(CONTENT, _nearly(TOML_PIECES).map(str.encode)))
def test_profile_file_never_escapes(content: bytes) -> None:
    _check(load_profile, content, "profile.toml")


@FUZZ
@given(content=st.one_of(CONTENT, _nearly(TOML_PIECES).map(str.encode)))
def test_pipeline_toml_never_escapes(content: bytes) -> None:
    _check(load_pipeline, content, "pipeline.toml")


# Keys with spaces, dots and quotes, non-BMP text, and lists of tables in [calibration].
KEYS = st.text(
    alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), min_size=1, max_size=12
)
LEAVES = st.one_of(
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=12),
)
TABLES = st.recursive(
    st.dictionaries(KEYS, LEAVES, max_size=4),
    lambda inner: st.dictionaries(
        KEYS, st.one_of(LEAVES, inner, st.lists(inner, min_size=1, max_size=3)), max_size=4
    ),
    max_leaves=12,
)


@settings(
    max_examples=EXAMPLES if EXAMPLES > 100 else min(EXAMPLES, 40),
    deadline=None,
    derandomize=EXAMPLES <= 100,
)
@given(
    name=st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=20),
    calibration=TABLES,
    runs=st.lists(st.dictionaries(KEYS, LEAVES, max_size=3), max_size=3),
)
def test_robot_file_write_read_load_is_the_identity(
    name: str, calibration: dict[str, Any], runs: list[dict[str, Any]]
) -> None:
    robot = RobotParams(name=name, calibration={**calibration, "runs used": runs})
    with tempfile.TemporaryDirectory(prefix="agpipe-toml-") as tmp:
        path = save_robot(robot, Path(tmp) / "robot.toml")
        loaded = load_robot(path)
    assert loaded == robot
    assert dataclasses.asdict(loaded) == dataclasses.asdict(robot)
