"""agpipe compare on runs simulated from a plan: the same robot, weaker motors, a run stopped
halfway; the metrics files read back against their schema."""

from __future__ import annotations

import json
import math
import os
import stat

import numpy as np
import pyarrow.parquet as pq
import pytest

from agpipe.energy.model import hover_power_w
from agpipe.outputs.schema import check_table
from tests.compare import scenes
from tests.compare.conftest import Compared, Scene


def test_same_robot_matches_the_plan(scene: Scene, same_robot: Compared) -> None:
    m = same_robot.result.metrics
    print(f"same robot: {m.scalars()}")
    assert m.complete and m.completed_fraction == 1.0
    assert abs(m.energy_error_pct) < 2.0
    assert m.cross_track_max_m < scenes.CELL_M
    assert m.cross_track_rmse_m < 0.1 * scenes.CELL_M
    assert m.soc_rmse < 0.002
    assert abs(m.duration_error_s) < 1.0
    assert abs(m.drive_energy_error_pct) < 2.0 and abs(m.fly_energy_error_pct) < 2.0
    assert m.n_switches_planned == m.n_switches_real == 2
    assert m.switch_distance_max_m < 1.0
    assert abs(m.switch_time_error_s) < 1.0
    plan = scene.planned.plan
    assert m.energy_predicted_j == pytest.approx(plan.energy_j)
    assert m.energy_measured_j == pytest.approx(same_robot.sim.energy_j, rel=2e-3)


def test_weaker_motors_give_the_flight_energy_error_physics_predicts(
    scene: Scene, weaker_motors: Compared
) -> None:
    """Hover power is induced power / motor efficiency: 20% less efficiency costs 1/0.8 = 1.25
    times the hover energy; drag (not through the efficiency here), climb and folding do not
    change."""
    m = weaker_motors.result.metrics
    wp = scene.planned.plan.waypoints
    assert wp is not None
    d = np.diff(np.column_stack([wp.x, wp.y, wp.z]), axis=0)
    flown = wp.fly[1:]
    seconds_flown = float((np.linalg.norm(d, axis=1)[flown] / scene.robot.energy.v_fly_mps).sum())
    hover_j = hover_power_w(scene.robot.energy) * seconds_flown
    expected_pct = 100.0 * (1.0 / 0.8 - 1.0) * hover_j / m.fly_energy_predicted_j
    print(
        f"eta -20%: fly error {m.fly_energy_error_pct:.3f}% (physics {expected_pct:.3f}%), "
        f"drive {m.drive_energy_error_pct:.3f}%, total {m.energy_error_pct:.3f}%"
    )
    assert 20.0 < expected_pct < 25.0
    assert m.fly_energy_error_pct == pytest.approx(expected_pct, abs=0.5)
    assert abs(m.drive_energy_error_pct) < 2.0
    assert m.energy_error_pct > 15.0
    assert m.complete and m.cross_track_max_m < scenes.CELL_M


def test_run_stopped_halfway_is_incomplete_with_the_metrics_of_the_part_flown(
    scene: Scene, halfway: Compared
) -> None:
    m = halfway.result.metrics
    plan = scene.planned.plan
    wp = plan.waypoints
    assert wp is not None
    print(f"halfway: {m.scalars()}")
    assert not m.complete
    assert 0.3 < m.completed_fraction < 0.7
    assert any(n.startswith("incomplete") for n in m.notes)
    # The part flown: the plan up to where the run stopped, half of the run's time line.
    assert m.duration_plan_s == pytest.approx(halfway.sim.duration_s, abs=1.0)
    assert m.energy_predicted_j == pytest.approx(
        float(np.interp(m.duration_plan_s, wp.t_s, wp.energy_j))
    )
    assert m.energy_predicted_j < 0.8 * plan.energy_j
    assert abs(m.energy_error_pct) < 2.0
    assert m.cross_track_max_m < scenes.CELL_M
    assert abs(m.duration_error_s) < 1.0
    # It stopped in the air: the take-off is compared, the landing was never reached.
    assert (m.n_switches_planned, m.n_switches_real) == (1, 1)
    assert m.switch_distance_m < 1.0


def test_metrics_files_read_back(same_robot: Compared, halfway: Compared) -> None:
    for compared in (same_robot, halfway):
        out = compared.result.out_dir
        table = pq.read_table(out / "metrics.parquet")
        assert check_table(table, "compare_metrics") == []
        row = table.to_pylist()[0]
        m = compared.result.metrics
        assert row["status"] == "ok" and row["scenario_id"] == "S1"
        assert row["complete"] == m.complete
        assert row["energy_error_pct"] == pytest.approx(m.energy_error_pct)
        assert row["position_source"] == "odometry"
        data = json.loads((out / "metrics.json").read_text())
        (pair,) = data["pairs"]
        assert pair["cross_track_max_m"] == pytest.approx(m.cross_track_max_m)
        assert len(pair["switches"]) == len(m.switches)
        assert pair["notes"] == list(m.notes)
        report = (out / "report.md").read_text()
        assert ("incomplete" in report) != m.complete
        for png in ("path.png", "soc.png", "power.png", "cross_track.png"):
            assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert f"]({png})" in report
        assert not [p.name for p in out.iterdir() if p.name.startswith(".")]


def test_compare_files_take_the_umask_mode_not_0600(same_robot: Compared) -> None:
    umask = os.umask(0)
    os.umask(umask)
    files = [p for p in same_robot.result.out_dir.iterdir() if p.is_file()]
    assert {"report.md", "metrics.json", "compare.mcap", "compare.rrd"} <= {p.name for p in files}
    modes = {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in files}
    assert set(modes.values()) == {oct(0o666 & ~umask)}, modes


def test_gnss_positions_give_cross_track_of_the_fix_noise(
    scene: Scene, same_robot: Compared, tmp_path: object
) -> None:
    """The same run located by its /fix messages (projected into the plan CRS) instead of its
    map-frame odometry: 0.5 m GNSS noise, still well within a cell."""
    from agpipe.compare import AlignParams, CompareOptions, compare_pair

    options = CompareOptions(align_params=AlignParams(position="gnss"))
    pair = compare_pair(scene.plan_dir, "S1", same_robot.run, options=options)
    m = pair.comparison.metrics
    print(f"gnss: cross-track rmse {m.cross_track_rmse_m:.3f} m max {m.cross_track_max_m:.3f} m")
    assert pair.run.source.value == "gnss"
    assert 0.2 < m.cross_track_rmse_m < 1.5
    assert m.cross_track_max_m < scenes.CELL_M
    assert m.complete and abs(m.energy_error_pct) < 2.0
    assert math.isfinite(m.switch_distance_m) and m.switch_distance_m < 3.0
