"""CSV -> scenarios: file-level errors raise, row-level errors become rows."""

from __future__ import annotations

from pathlib import Path

import pytest

from agpipe.batch import OPTIONAL_COLUMNS, REQUIRED_COLUMNS, read_scenarios
from agpipe.errors import ScenarioError
from agpipe.scenario import Scenario
from tests.batch.files import (
    BAD_REASONS,
    COLUMNS,
    NE,
    SW,
    Inputs,
    bad_rows,
    good_rows,
    row,
    write_csv,
)


def test_good_and_bad_rows_keep_file_order_and_reasons(inputs: Inputs, tmp_path: Path) -> None:
    rows = read_scenarios(inputs.mixed_csv, tmp_path / "out")
    expected_ids = [r["scenario_id"] for r in good_rows() + bad_rows()]
    assert [r.scenario_id for r in rows] == expected_ids
    assert [r.line for r in rows] == list(range(2, 2 + len(expected_ids)))
    for r in rows[: len(good_rows())]:
        assert r.scenario is not None and r.error == ""
    bad = rows[len(good_rows()) :]
    for r in bad:
        if r.scenario_id == "b_outside":
            # Only the DEM can tell that the start is outside it: that is the worker's error.
            assert r.scenario is not None
            continue
        assert r.scenario is None
        assert r.error.startswith(f"line {r.line}: ")
        assert BAD_REASONS[r.scenario_id] in r.error, r.error


def test_paths_are_relative_to_the_csv_and_optional_cells_default(inputs: Inputs) -> None:
    rows = read_scenarios(inputs.mixed_csv, inputs.folder / "out")
    by_id = {r.scenario_id: r.scenario for r in rows if r.scenario is not None}
    s04 = by_id["s04"]
    assert s04 is not None
    assert s04.dem == inputs.dem.absolute()
    assert s04.robot == inputs.robot.absolute()
    assert (s04.planner, s04.seed) == ("air", 4)
    s05 = by_id["s05"]
    assert s05 is not None
    defaults = Scenario("d", inputs.dem, 0.0, 0.0, 0.0, 0.0)
    assert s05.soc0 == 0.9 and s05.robot is None
    assert (s05.seed, s05.optimizer, s05.evaluations) == (
        defaults.seed,
        defaults.optimizer,
        defaults.evaluations,
    )


def test_unknown_column_lists_the_valid_ones(inputs: Inputs) -> None:
    path = write_csv(inputs.folder / "unknown.csv", [row("a", SW, NE)], (*COLUMNS, "colour"))
    with pytest.raises(ScenarioError) as info:
        read_scenarios(path, inputs.folder / "out")
    message = str(info.value)
    assert "unknown column(s) 'colour'" in message
    assert str(path) in message
    for column in REQUIRED_COLUMNS + OPTIONAL_COLUMNS:
        assert column in message


def test_missing_required_column_is_one_error(inputs: Inputs) -> None:
    columns = [c for c in COLUMNS if c != "goal_y"]
    path = write_csv(inputs.folder / "missing.csv", [row("a", SW, NE)], columns)
    with pytest.raises(ScenarioError, match=r"missing required column\(s\) goal_y"):
        read_scenarios(path, inputs.folder / "out")


@pytest.mark.parametrize(
    ("text", "message"),
    [("", "empty file"), ("scenario_id,dem,start_x,start_y,goal_x,goal_y\n", "no scenario rows")],
)
def test_empty_files_are_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "s.csv"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message):
        read_scenarios(path, tmp_path / "out")


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"goal_y": "nan"}, "goal_y: expected a finite number, got 'nan'"),
        ({"seed": "-1"}, "seed: expected an integer in the range 0 to 4294967295"),
        ({"seed": "1.5"}, "seed: expected an integer, got '1.5'"),
        ({"scenario_id": ""}, "scenario_id is empty"),
        ({"scenario_id": ".hidden"}, "not a safe file name"),
        ({"scenario_id": ".."}, "not a safe file name"),
        ({"scenario_id": "/etc/passwd"}, "not a safe file name"),
        ({"robot": "robots/none.toml"}, "robot: file not found"),
        ({"optimizer": "magic"}, "optimizer: unknown optimizer 'magic' (choose from none, bas"),
        ({"smooth": "maybe"}, "smooth: expected true or false, got 'maybe'"),
    ],
)
def test_row_errors(inputs: Inputs, tmp_path: Path, change: dict[str, str], reason: str) -> None:
    columns = (*COLUMNS, *(c for c in change if c not in COLUMNS))
    path = write_csv(tmp_path / "s.csv", [row("a", SW, NE) | change], columns)
    (tmp_path / "dem.tif").symlink_to(inputs.dem)
    (r,) = read_scenarios(path, tmp_path / "out")
    assert r.scenario is None
    assert reason in r.error


def test_ragged_row_is_an_error_and_blank_lines_are_skipped(inputs: Inputs, tmp_path: Path) -> None:
    (tmp_path / "dem.tif").symlink_to(inputs.dem)
    path = tmp_path / "s.csv"
    path.write_text(
        "scenario_id,dem,start_x,start_y,goal_x,goal_y\n"
        f"a,dem.tif,{SW[0]},{SW[1]},{NE[0]},{NE[1]},extra\n"
        "\n"
        f"b,dem.tif,{SW[0]},{SW[1]}\n"
    )
    a, b = read_scenarios(path, tmp_path / "out")
    assert "7 fields but the header has 6" in a.error
    assert b.line == 4 and "goal_x is empty" in b.error and "goal_y is empty" in b.error


def test_optimizer_and_smooth_columns_reach_the_scenario(inputs: Inputs, tmp_path: Path) -> None:
    (tmp_path / "dem.tif").symlink_to(inputs.dem)
    extra = {"optimizer": "pso", "smooth": "Yes", "evaluations": "50"}
    columns = (*COLUMNS, "optimizer", "smooth", "evaluations")
    path = write_csv(tmp_path / "s.csv", [row("a", SW, NE) | extra], columns)
    (r,) = read_scenarios(path, tmp_path / "out")
    assert r.scenario is not None, r.error
    assert (r.scenario.optimizer, r.scenario.smooth, r.scenario.evaluations) == ("pso", True, 50)
