"""Read a batch CSV into scenarios: one :class:`ScenarioRow` per data row, bad rows included.

File-level problems (unreadable file, no header, unknown or missing columns, no rows) raise one
:class:`~agpipe.errors.ScenarioError` naming the file; row-level problems (a non-numeric
coordinate, a missing DEM, a duplicate or unsafe id, an unknown planner, ...) become rows whose
``error`` says what is wrong, so the rest of the batch still runs. Paths in the ``dem`` and
``robot`` columns are relative to the CSV's folder.
"""

from __future__ import annotations

import contextlib
import math
import os
import stat
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agpipe.csvfile import read_csv_table
from agpipe.errors import ScenarioError
from agpipe.outputs.parquet import safe_scenario_dir
from agpipe.ranges import CELL_SIZE_M, EVALUATIONS, SEED, Range
from agpipe.scenario import NAME_CHOICES, Scenario, name_problems

__all__ = [
    "OPTIONAL_COLUMNS",
    "REQUIRED_COLUMNS",
    "ScenarioRow",
    "placeholder_scenario",
    "read_scenarios",
]

REQUIRED_COLUMNS = ("scenario_id", "dem", "start_x", "start_y", "goal_x", "goal_y")
OPTIONAL_COLUMNS = (
    "crs",
    "planner",
    "optimizer",
    "evaluations",
    "seed",
    "robot",
    "soc0",
    "soc_ref",
    "cell_size",
    "resolution",
    "smooth",
    "risk",
)
_COORDINATES = ("start_x", "start_y", "goal_x", "goal_y")


@dataclass(frozen=True)
class ScenarioRow:
    """One data row of the CSV: ``line`` is its 1-based line number in the file (the header is
    line 1). Exactly one of ``scenario`` (a checked scenario) and ``error`` (why the row cannot
    be planned) is set."""

    line: int
    scenario_id: str
    scenario: Scenario | None
    error: str = ""
    raw: Mapping[str, str] | None = None


def read_scenarios(
    csv_path: Path, out_dir: Path, *, risk: float | None = None
) -> list[ScenarioRow]:
    """Parse ``csv_path`` into rows in file order; ids are checked as file names under
    ``out_dir``; ``risk`` is the risk of rows with an empty ``risk`` cell (``--risk``). Raises
    ScenarioError for a problem that concerns the whole file."""
    table = read_csv_table(csv_path, "scenarios", ScenarioError)
    columns = table.columns
    _check_header(csv_path, columns)
    base = csv_path.parent.absolute()
    rows: list[ScenarioRow] = []
    first_line: dict[str, int] = {}
    for line, record, problem in table.records:
        if problem:
            values = dict(zip(columns, (c.strip() for c in record), strict=False))
            rows.append(ScenarioRow(line, values.get("scenario_id", ""), None, problem, values))
        elif any(cell.strip() for cell in record):
            rows.append(_row(line, columns, record, base, out_dir, first_line, risk))
    if not rows:
        raise ScenarioError(f"{csv_path}: no scenario rows below the header")
    return rows


def _check_header(csv_path: Path, columns: list[str]) -> None:
    valid = REQUIRED_COLUMNS + OPTIONAL_COLUMNS
    problems = []
    unknown = [c for c in columns if c not in valid]
    if unknown:
        problems.append(f"unknown column(s) {', '.join(repr(c) for c in unknown)}")
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        problems.append(f"missing required column(s) {', '.join(missing)}")
    repeated = sorted({c for c in columns if columns.count(c) > 1})
    if repeated:
        problems.append(f"repeated column(s) {', '.join(repeated)}")
    if problems:
        raise ScenarioError(
            f"{csv_path}: {'; '.join(problems)} (required columns: {', '.join(REQUIRED_COLUMNS)};"
            f" optional columns: {', '.join(OPTIONAL_COLUMNS)})"
        )


def _row(
    line: int,
    columns: list[str],
    record: list[str],
    base: Path,
    out_dir: Path,
    first_line: dict[str, int],
    risk: float | None,
) -> ScenarioRow:
    values = {c: (record[i].strip() if i < len(record) else "") for i, c in enumerate(columns)}
    scenario_id = values["scenario_id"]
    problems: list[str] = []
    if len(record) > len(columns):
        problems.append(f"{len(record)} fields but the header has {len(columns)}")
    problems.extend(_check_id(scenario_id, out_dir, line, first_line))
    fields: dict[str, Any] = {"scenario_id": scenario_id}
    for name in _COORDINATES:
        fields[name] = _parse(values, name, problems, _finite_float, required=True)
    for name in ("soc0", "soc_ref"):
        fields[name] = _parse(values, name, problems, _finite_float)
    for name in ("cell_size", "resolution"):
        fields[name] = _parse(values, name, problems, _cell_size)
    fields["evaluations"] = _parse(values, "evaluations", problems, _integer_in(EVALUATIONS))
    fields["seed"] = _parse(values, "seed", problems, _integer_in(SEED))
    fields["dem"] = _file(values, "dem", base, problems, required=True)
    fields["robot"] = _file(values, "robot", base, problems)
    fields["smooth"] = _parse(values, "smooth", problems, _boolean)
    # An empty risk cell takes the batch's --risk.
    fields["risk"] = _parse(values, "risk", problems, _risk) if values.get("risk") else risk
    named = name_problems({name: values.get(name) for name in NAME_CHOICES})
    problems += [f"{name}: {problem}" for name, problem in named.items()]
    for name in ("crs", "planner", "optimizer"):
        fields[name] = values.get(name) or None
    if problems:
        return ScenarioRow(line, scenario_id, None, f"line {line}: {'; '.join(problems)}", values)
    # Empty optional cells keep the Scenario defaults.
    kwargs = {k: v for k, v in fields.items() if v is not None}
    return ScenarioRow(line, scenario_id, Scenario(**kwargs), "", values)


def _check_id(scenario_id: str, out_dir: Path, line: int, first_line: dict[str, int]) -> list[str]:
    if not scenario_id:
        return ["scenario_id is empty"]
    if scenario_id in first_line:
        return [f"duplicate scenario_id {scenario_id!r} (first on line {first_line[scenario_id]})"]
    first_line[scenario_id] = line
    try:
        safe_scenario_dir(out_dir, scenario_id)
    except ScenarioError as err:
        return [str(err)]
    return []


def _parse(
    values: Mapping[str, str],
    name: str,
    problems: list[str],
    convert: Callable[[str], Any],
    *,
    required: bool = False,
) -> Any:
    text = values.get(name, "")
    if not text:
        if required:
            problems.append(f"{name} is empty")
        return None
    try:
        return convert(text)
    except ValueError as err:
        problems.append(f"{name}: {err}, got {text!r}")
        return None


def _risk(text: str) -> float:
    value = _finite_float(text)
    if not 0.0 < value < 1.0:
        raise ValueError("expected a probability above 0 and below 1")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ValueError("expected a number") from None
    if not math.isfinite(value):
        raise ValueError("expected a finite number")
    return value


def _cell_size(text: str) -> float:
    value = _finite_float(text)
    if not CELL_SIZE_M.contains(value):
        raise ValueError(f"expected a number in the range {CELL_SIZE_M.text()}")
    return value


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError("expected an integer") from None


def _integer_in(bounds: Range) -> Callable[[str], int]:
    def convert(text: str) -> int:
        value = _integer(text)
        if not bounds.contains(value):
            raise ValueError(f"expected an integer in the range {bounds.text()}")
        return value

    return convert


def _boolean(text: str) -> bool:
    word = text.lower()
    if word in ("true", "yes", "1"):
        return True
    if word in ("false", "no", "0"):
        return False
    raise ValueError("expected true or false")


def _file(
    values: Mapping[str, str], name: str, base: Path, problems: list[str], *, required: bool = False
) -> Path | None:
    text = values.get(name, "")
    if not text:
        if required:
            problems.append(f"{name} is empty")
        return None
    path = Path(os.path.normpath(base / text))
    try:
        found = stat.S_ISREG(os.stat(path).st_mode)
    except (FileNotFoundError, NotADirectoryError):
        found = False
    except OSError as err:  # a name too long, a symlink loop, no permission
        problems.append(f"{name}: {path}: {err.strerror or err}")
        return path
    if not found:
        problems.append(f"{name}: file not found: {path}")
    return path


def placeholder_scenario(row: ScenarioRow) -> Scenario:
    """A scenario holding what a bad row's text says (NaN where a coordinate does not parse,
    the Scenario defaults where a cell is empty or bad), so that its summary row shows the id,
    DEM, planner, optimiser and seed the user wrote."""
    raw = row.raw or {}

    def number(name: str) -> float:
        try:
            return float(raw.get(name, ""))
        except ValueError:
            return math.nan

    extra: dict[str, Any] = {k: raw[k] for k in ("crs", "planner", "optimizer") if raw.get(k)}
    with contextlib.suppress(ValueError):
        extra["seed"] = max(0, int(raw.get("seed", "")))
    return Scenario(
        scenario_id=row.scenario_id,
        dem=Path(raw.get("dem", "")),
        start_x=number("start_x"),
        start_y=number("start_y"),
        goal_x=number("goal_x"),
        goal_y=number("goal_y"),
        **extra,
    )
