"""Battery, time and frame conventions (agpipe.logs.conventions) and mode inference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from agpipe.logs.conventions import (
    choose_time,
    interp_angle,
    ned_to_enu_attitude,
    normalise_current,
    normalise_soc,
    order_by_time,
    quat_to_euler,
    rotate_by_quat,
)
from agpipe.logs.modes import (
    ModeInference,
    mode_from_armed,
    mode_from_labels,
    mode_from_landed,
    mode_from_motion,
)

any_floats = arrays(
    np.float64,
    st.integers(0, 40),
    elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
)
fractions = arrays(np.float64, st.integers(1, 40), elements=st.floats(0.0, 1.0))


@given(any_floats, st.sampled_from(["auto", "fraction", "percent"]))
def test_soc_is_a_fraction_or_nan(soc: np.ndarray, scale: str) -> None:
    out, notes = normalise_soc(soc, scale)
    finite = out[np.isfinite(out)]
    assert out.shape == soc.shape and notes
    assert ((finite >= 0) & (finite <= 1)).all()
    assert not np.isinf(out).any()


@given(fractions)
def test_soc_fractions_are_kept(soc: np.ndarray) -> None:
    out, notes = normalise_soc(soc)
    np.testing.assert_array_equal(out, soc)
    assert "0-1 scale" in notes[-1]


@given(fractions.filter(lambda a: a.max() > 0.011))
def test_soc_percentages_are_divided(soc: np.ndarray) -> None:
    out, notes = normalise_soc(soc * 100)
    np.testing.assert_allclose(out, soc, atol=1e-12)
    assert "0-100 scale" in notes[-1]


def test_soc_unmeasured_and_nan() -> None:
    out, notes = normalise_soc(np.array([-1.0, 0.5, np.nan, 250.0]), "percent", unmeasured=-1.0)
    np.testing.assert_array_equal(out, [np.nan, 0.005, np.nan, np.nan])
    assert any("not measured" in n for n in notes) and any("above 100 %" in n for n in notes)
    out, notes = normalise_soc(np.full(3, np.nan))
    assert np.isnan(out).all() and notes == ["soc not reported (NaN or missing throughout)"]


@given(
    arrays(np.float64, st.integers(1, 40), elements=st.floats(0.01, 100.0)),
    st.sampled_from([-1.0, 1.0]),
)
def test_current_sign_is_found(discharge: np.ndarray, sign: float) -> None:
    out, notes = normalise_current(sign * discharge)
    np.testing.assert_array_equal(out, discharge)
    assert ("negative while discharging" in notes[-1]) == (sign < 0)


@given(any_floats, st.sampled_from(["auto", "discharge_positive", "discharge_negative"]))
def test_current_keeps_magnitudes(current: np.ndarray, sign: str) -> None:
    out, notes = normalise_current(current, sign, unmeasured=-1.0)
    finite = np.isfinite(current) & (current != -1.0)
    np.testing.assert_array_equal(np.abs(out[finite]), np.abs(current[finite]))
    assert np.isnan(out[~finite]).all() and notes


def test_current_sign_from_discharging_status() -> None:
    # charging at +5 A, then discharging at -2 A (ROS convention): the status decides
    current = np.array([5.0, 5.0, 5.0, -2.0, -2.0])
    status = np.array([1.0, 1.0, 1.0, 2.0, 2.0])
    out, notes = normalise_current(current, status=status)
    np.testing.assert_array_equal(out, [-5.0, -5.0, -5.0, 2.0, 2.0])
    assert "power_supply_status=DISCHARGING" in notes[-1]
    out, notes = normalise_current(np.zeros(3))
    assert "not determined" in notes[-1]


def test_choose_time() -> None:
    log = np.array([100, 200, 300, 400], dtype=np.int64) + 10**18
    stamp = log - 5
    t, note = choose_time(log, stamp, "auto", 10**9)
    np.testing.assert_array_equal(t, stamp)
    assert note == "header stamps"
    stamp[1] = 0
    stamp[2] = 7  # another clock
    t, note = choose_time(log, stamp, "auto", 10**9)
    np.testing.assert_array_equal(t, [log[0] - 5, log[1], log[2], log[3] - 5])
    assert "log time for 2 messages" in note
    t, _ = choose_time(log, stamp, "header", 10**9)
    assert t[1] == 0
    t, note = choose_time(log, None, "auto", 10**9, "ULog timestamp")
    assert note == "ULog timestamp" and t is log


@given(arrays(np.int64, st.integers(0, 60), elements=st.integers(-5, 30)))
def test_order_by_time(t: np.ndarray) -> None:
    order = order_by_time(t)
    kept = t[order.rows]
    assert (np.diff(kept) > 0).all() and (kept > 0).all()
    assert set(kept) == set(t[t > 0])
    assert order.missing == int((t <= 0).sum())
    assert order.duplicates == int((t > 0).sum()) - len(set(t[t > 0]))
    assert len(order.warnings("imu")) == sum(
        bool(n) for n in (order.missing, order.out_of_order, order.duplicates)
    )


quaternions = arrays(
    np.float64, (8, 4), elements=st.floats(-1, 1) | st.sampled_from([0.0, 0.5, -0.5, 1.0])
).filter(lambda q: (np.linalg.norm(q, axis=1) > 0.1).all())


@settings(max_examples=50)
@given(quaternions)
def test_quat_to_euler_matches_scipy(q: np.ndarray) -> None:
    w, x, y, z = q.T
    roll, pitch, yaw = quat_to_euler(w, x, y, z)
    rebuilt = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    expected = Rotation.from_quat(np.column_stack([x, y, z, w]))
    assert np.allclose((rebuilt * expected.inv()).magnitude(), 0, atol=1e-6)


@settings(max_examples=50)
@given(quaternions)
def test_ned_to_enu_matches_the_frame_change(q: np.ndarray) -> None:
    w, x, y, z = q.T
    r_ned = Rotation.from_quat(np.column_stack([x, y, z, w]))  # FRD body -> NED world
    ned_to_enu = Rotation.from_matrix([[0, 1, 0], [1, 0, 0], [0, 0, -1]])
    flu_to_frd = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))
    expected = ned_to_enu * r_ned * flu_to_frd
    roll, pitch, yaw = ned_to_enu_attitude(*quat_to_euler(w, x, y, z))
    got = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    assert np.allclose((got * expected.inv()).magnitude(), 0, atol=1e-6)
    assert ((yaw > -np.pi - 1e-12) & (yaw <= np.pi + 1e-12)).all()


def test_rotate_by_quat_and_bad_quaternions() -> None:
    yaw = np.array([0.0, np.pi / 2])
    q = (np.cos(yaw / 2), np.zeros(2), np.zeros(2), np.sin(yaw / 2))
    vx, vy, vz = rotate_by_quat(q, (np.ones(2), np.zeros(2), np.zeros(2)))
    np.testing.assert_allclose(np.column_stack([vx, vy, vz]), [[1, 0, 0], [0, 1, 0]], atol=1e-12)
    zero = (np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(1))
    assert np.isnan(quat_to_euler(*zero)).all()
    assert np.isnan(rotate_by_quat(zero, (np.ones(1),) * 3)).all()


def test_interp_angle_unwraps_yaw() -> None:
    t_src = np.array([0, 10], dtype=np.int64)
    yaw = np.array([np.pi - 0.1, -np.pi + 0.1])  # across +-pi, 0.2 rad apart
    out = interp_angle(t_src, yaw, np.array([5, 11, -1], dtype=np.int64), True)
    assert abs(abs(out[0]) - np.pi) < 1e-9
    assert np.isnan(out[1:]).all()


def test_modes_from_labels_land_detector_arming_and_height() -> None:
    t = np.arange(5, dtype=np.int64) + 1
    trace, unknown = mode_from_labels(t, ["Drive", " FLY", "hover", "transition", "air"])
    assert trace.modes == ("drive", "fly", "transition", "fly") and unknown == {"hover": 1}
    trace, unknown = mode_from_labels(t[:1], ["hover"], {"hover": "fly"})
    assert trace.modes == ("fly",) and not unknown
    landed = mode_from_landed(t, np.array([1.0, 1.0, 0.0, 0.0, 1.0]), "EV")
    assert landed.modes == ("drive", "fly", "drive") and list(landed.t_ns) == [1, 3, 5]
    assert landed.note == "inferred from the land detector (EV)"
    armed = mode_from_armed(t, np.array([0.0, 1.0, 1.0, 0.0, np.nan]), "armed")
    assert armed.modes == ("drive", "fly", "drive")
    dense = np.arange(200, dtype=np.int64) * 100_000_000  # 20 s at 10 Hz
    z = 100.0 + np.interp(dense / 1e9, [0, 5, 7, 13, 15, 20], [0, 0, 3, 3, 0, 0])
    nan, quiet = np.full(dense.size, np.nan), np.zeros(dense.size, dtype=bool)
    flight = mode_from_motion(dense, z, nan, quiet, ModeInference())
    assert flight.modes == ("drive", "fly", "drive")
    assert list(flight.t_ns / 1e9) == pytest.approx([0.0, 5.0, 15.0], abs=0.11)
    ground = mode_from_motion(dense, z, nan, quiet, ModeInference(fly_height_m=5.0))
    assert ground.modes == ("drive",) and "drive throughout" in ground.note


@pytest.mark.parametrize("landed", [np.array([np.nan]), np.array([])])
def test_modes_without_data(landed: np.ndarray) -> None:
    t = np.arange(landed.size, dtype=np.int64) + 1
    assert mode_from_landed(t, landed, "landed").modes == ()
    none = np.zeros(landed.size, dtype=bool)
    assert mode_from_motion(t, landed, landed, none, ModeInference()).modes == ()
