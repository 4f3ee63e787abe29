"""Alignment in time (motion onset, start, offset) and space (map odometry, local odometry) and
the pure metric helpers, on synthetic runs built from a real plan."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from agpipe.compare.align import AlignParams, PositionSource, TimeRequest, align_run
from agpipe.compare.inputs import PlannedPath, RunStreams, read_planned_path
from agpipe.compare.metrics import compute_metrics, cumulative_energy_j, track_progress
from agpipe.errors import ConfigError, LogError
from tests.compare.conftest import Scene

T0_NS = 1_700_000_000 * 1_000_000_000


def synthetic_run(
    plan: PlannedPath,
    idle_s: float,
    shift: tuple[float, float, float] = (0.0, 0.0, 0.0),
    frame: str = "map",
    rate_hz: float = 10.0,
    yaw_deg: float = 0.0,
) -> RunStreams:
    """A noise-free run that waits ``idle_s`` seconds, then follows the plan exactly (positions
    rotated by ``yaw_deg`` about the plan's start and moved by ``shift``, in a frame ``frame``),
    drawing the plan's power, logging its modes."""
    t = np.arange(0.0, idle_s + plan.duration_s + 1e-9, 1.0 / rate_hz)
    tp = np.clip(t - idle_s, 0.0, plan.duration_s)
    t_ns = T0_NS + np.rint(t * 1e9).astype(np.int64)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    dx = np.interp(tp, plan.t_s, plan.x) - plan.x[0]
    dy = np.interp(tp, plan.t_s, plan.y) - plan.y[0]
    pose = pd.DataFrame(
        {
            "t_ns": t_ns,
            "x_m": plan.x[0] + c * dx - s * dy + shift[0],
            "y_m": plan.y[0] + s * dx + c * dy + shift[1],
            "z_m": np.interp(tp, plan.t_s, plan.z) + shift[2],
            "frame": frame,
        }
    )
    energy = np.interp(tp, plan.t_s, plan.energy_j)
    power = np.diff(energy, prepend=0.0) * rate_hz
    battery = pd.DataFrame(
        {"t_ns": t_ns, "power_w": power, "soc": np.interp(tp, plan.t_s, plan.soc)}
    )
    edges = np.flatnonzero(np.diff(plan.fly.astype(int)) != 0)
    mode_t = [0.0, *(idle_s + plan.t_s[i] for i in edges)]
    names = ["drive" if not plan.fly[1] else "fly"]
    names += ["fly" if plan.fly[i + 1] else "drive" for i in edges]
    mode = pd.DataFrame(
        {
            "t_ns": T0_NS + np.rint(np.array(mode_t) * 1e9).astype(np.int64),
            "mode": names,
            "inferred": False,
        }
    )
    return RunStreams("synthetic", "synthetic", pose, None, battery, mode)


@pytest.fixture(scope="module")
def plan(scene: Scene) -> PlannedPath:
    return read_planned_path(scene.plan_dir, "S1")


def test_auto_finds_the_motion_onset_after_an_idle_start(plan: PlannedPath) -> None:
    run = synthetic_run(plan, idle_s=30.0)
    auto = align_run(plan, run, TimeRequest.parse("auto"))
    assert auto.time.offset_s == pytest.approx(30.0, abs=0.1)
    m = compute_metrics(plan, auto).metrics
    assert m.complete and abs(m.duration_error_s) < 0.2
    assert m.cross_track_max_m < 1e-6
    assert abs(m.energy_error_pct) < 0.1 and m.soc_rmse < 1e-4
    assert m.switch_distance_max_m < 0.1 and abs(m.switch_time_error_s) < 0.2
    start = align_run(plan, run, TimeRequest.parse("start"))
    assert start.time.offset_s == 0.0
    m_start = compute_metrics(plan, start).metrics
    assert m_start.duration_error_s == pytest.approx(30.0, abs=0.2)
    assert m_start.soc_rmse > 10 * m.soc_rmse
    given = align_run(plan, run, TimeRequest.parse("30"))
    assert given.time.t0_ns == T0_NS + 30 * 1_000_000_000


def test_local_odometry_is_fitted_onto_the_plan(plan: PlannedPath) -> None:
    """Odometry in its own frame (origin and heading unknown) is moved onto the plan by the
    rigid 2D fit; the rotation it reports undoes the frame's."""
    run = synthetic_run(
        plan, idle_s=5.0, shift=(-1234.0, 567.0, -200.0), frame="odom", yaw_deg=30.0
    )
    aligned = align_run(plan, run)
    assert aligned.source is PositionSource.LOCAL
    assert any("rotated by -30.0 deg" in n for n in aligned.notes)
    m = compute_metrics(plan, aligned).metrics
    assert m.complete and m.cross_track_max_m < 1e-6
    with pytest.raises(LogError, match="GNSS"):
        align_run(plan, run, params=AlignParams(position="gnss"))


def test_bad_alignment_requests_are_errors(plan: PlannedPath) -> None:
    for text in ("soon", "nan", "inf"):
        with pytest.raises(ConfigError, match="align"):
            TimeRequest.parse(text)
    with pytest.raises(ConfigError, match="position"):
        AlignParams(position="lidar")
    empty = RunStreams("r", "nowhere.bag", None, None, None, None)
    with pytest.raises(LogError, match="no pose or GNSS"):
        align_run(plan, empty)
    late = align_run(plan, synthetic_run(plan, 0.0), TimeRequest.parse("100000"))
    with pytest.raises(ConfigError, match="check --align"):
        compute_metrics(plan, late)


def test_progress_is_monotone_on_a_path_that_comes_back_beside_itself() -> None:
    """Out along y = 0 and back along y = 2: the return leg's samples match the return leg,
    not the (equally near) outbound one."""
    verts = np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 2.0], [0.0, 2.0]])
    out = np.column_stack([np.linspace(0, 100, 51), np.full(51, 0.3)])
    back = np.column_stack([np.linspace(100, 0, 51), np.full(51, 1.2)])
    progress = track_progress(verts, np.vstack([out, back]), window_m=20.0, back_m=5.0)
    assert np.all(np.diff(progress) >= 0.0)
    assert progress[-1] == pytest.approx(202.0, abs=0.5)
    assert progress[50] == pytest.approx(100.0, abs=1.0)


def test_measured_energy_rules() -> None:
    t = np.arange(0.0, 10.01, 0.1)
    e, how = cumulative_energy_j(t, np.full(len(t), 100.0), np.full(len(t), np.nan), math.nan)
    assert e[-1] == pytest.approx(1000.0) and how == "integrated battery power"
    soc = np.linspace(1.0, 0.9, len(t))
    e, how = cumulative_energy_j(t, np.full(len(t), np.nan), soc, 1e6)
    assert e[-1] == pytest.approx(1e5) and "SOC drop" in how
    e, how = cumulative_energy_j(t, np.full(len(t), np.nan), np.full(len(t), np.nan), 1e6)
    assert np.all(np.isnan(e)) and "neither" in how
