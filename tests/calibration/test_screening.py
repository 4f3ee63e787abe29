"""Mode episodes whatever the message rate, the one battery power function, screening rules,
configurations and report file modes (fast, no simulation)."""

from __future__ import annotations

import stat
from pathlib import Path

import numpy as np
import pandas as pd

from agpipe.calibration.dataset import run_from_tables
from agpipe.calibration.features.observations import MeasuredPower
from agpipe.calibration.fleet.configurations import RunHover, configurations
from agpipe.calibration.records import RunStreams
from agpipe.calibration.report.markdown import _atomic
from agpipe.calibration.screening import screen_run
from agpipe.config import RobotKind
from agpipe.energy.measured import battery_power_w, table_power_w
from agpipe.logs.modes import mode_from_labels
from agpipe.types import Mode


def _string_topic_1hz() -> tuple[np.ndarray, list[str]]:
    labels = ["drive"] * 10 + ["transition"] * 10 + ["fly"] * 10 + ["transition"] * 10
    return np.arange(len(labels), dtype=np.int64) * 1_000_000_000, labels


def test_a_1hz_string_mode_topic_gives_one_row_per_episode() -> None:
    t, labels = _string_topic_1hz()
    trace, unknown = mode_from_labels(t, labels)
    assert not unknown
    assert trace.modes == ("drive", "transition", "fly", "transition")
    assert (trace.t_ns / 1e9).tolist() == [0.0, 10.0, 20.0, 30.0]
    # An ingested folder written before the merge is merged when calibration reads it.
    run = run_from_tables("r", {"mode": pd.DataFrame({"t_ns": t, "mode": labels})})
    assert run.modes is not None
    assert run.modes.codes.tolist() == [
        m.code for m in (Mode.DRIVE, Mode.TRANSITION, Mode.FLY, Mode.TRANSITION)
    ]


def test_mode_codes_are_one_enum() -> None:
    assert [m.code for m in Mode] == [0, 1, 2]
    assert all(Mode.from_code(m.code) is m for m in Mode)


def test_battery_power_is_one_function() -> None:
    v, i = np.array([12.0, 12.5, np.nan]), np.array([2.0, -1.0, 3.0])
    assert battery_power_w(v, i)[:2].tolist() == [24.0, -12.5]
    assert np.isnan(battery_power_w(v, i)[2])
    frame = pd.DataFrame({"t_ns": [0, 1, 2], "voltage_v": v, "current_a": i})
    np.testing.assert_array_equal(table_power_w(frame), battery_power_w(v, i))
    only = pd.DataFrame({"t_ns": [0, 1], "power_w": [5.0, 6.0]})
    assert table_power_w(only).tolist() == [5.0, 6.0]


def _flight(power: np.ndarray) -> tuple[RunStreams, MeasuredPower]:
    t = np.arange(power.size, dtype=np.float64) * 0.5
    modes = pd.DataFrame(
        {"t_ns": [0, int(5e9), int((t[-1] - 5) * 1e9)], "mode": ["drive", "fly", "drive"]}
    )
    battery = pd.DataFrame(
        {"t_ns": (t * 1e9).astype(np.int64), "voltage_v": 12.0, "current_a": power / 12.0}
    )
    run = run_from_tables("r", {"mode": modes, "battery": battery})
    return run, MeasuredPower(t, t, power, np.full(t.size, 0.5), "V*I")


def test_screening_excludes_zero_and_constant_power_flights_and_bench_logs() -> None:
    rng = np.random.default_rng(1)
    run, power = _flight(200.0 + rng.normal(0.0, 5.0, 80))
    assert screen_run(run, power, "V*I", RobotKind.MULTIROTOR).used_for_energy
    run, power = _flight(np.zeros(80))
    screen = screen_run(run, power, "V*I", RobotKind.MULTIROTOR)
    assert not screen.used_for_energy and screen.reason.startswith("zero power while flying")
    run, power = _flight(np.full(80, 150.0))
    screen = screen_run(run, power, "V*I", RobotKind.MULTIROTOR)
    assert not screen.used_for_energy and screen.reason.startswith("constant power")
    bench = run_from_tables(
        "b",
        {
            "mode": pd.DataFrame({"t_ns": [0], "mode": ["drive"]}),
            "battery": pd.DataFrame({"t_ns": [0, int(1e9)], "voltage_v": 12.0, "current_a": 1.0}),
        },
    )
    t = np.array([0.0, 1.0])
    p = MeasuredPower(t, t, np.array([12.0, 12.0]), np.ones(2), "V*I")
    screen = screen_run(bench, p, "V*I", RobotKind.MULTIROTOR)
    assert not screen.used_for_energy and screen.reason.startswith("bench log")
    # A hybrid that only drove is not a bench log.
    assert screen_run(bench, p, "V*I", RobotKind.HYBRID).used_for_energy


def test_configurations_split_where_intervals_do_not_overlap() -> None:
    hovers = [
        RunHover("a", 100.0, 98.0, 102.0),
        RunHover("b", 101.0, 99.0, 103.0),
        RunHover("c", 130.0, 127.0, 133.0),
    ]
    configs = configurations(hovers)
    assert [c.runs for c in configs] == [("a", "b"), ("c",)]


def test_report_files_are_0644_whatever_the_umask(tmp_path: Path) -> None:
    import os

    old = os.umask(0o077)
    try:
        _atomic(tmp_path / "x.md", lambda p: p.write_text("x"))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "x.md").stat().st_mode) == 0o644


def test_a_clock_that_goes_backwards_excludes_the_run() -> None:
    rng = np.random.default_rng(2)
    run, power = _flight(200.0 + rng.normal(0.0, 5.0, 80))
    t = (np.arange(80) * 0.5e9).astype(np.int64)
    t[40:] -= int(5e9)  # the clock steps back 5 s
    battery = pd.DataFrame({"t_ns": t, "voltage_v": 12.0, "current_a": 1.0})
    modes = pd.DataFrame({"t_ns": [0], "mode": ["fly"]})
    jumped = run_from_tables("j", {"battery": battery, "mode": modes})
    screen = screen_run(jumped, power, "V*I", RobotKind.MULTIROTOR)
    assert not screen.used_for_energy
    assert screen.reason == "clock jump: the battery times go backwards"
    assert run.battery is not None
