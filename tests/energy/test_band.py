"""A plan's band and risk (agpipe.energy.band) on hand-made plans: pricing scales each mode's
edges by its quantile factor and comes back exactly, the band brackets the SOC, and a risk turns
only a plan above it infeasible."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agpipe.config import RobotParams
from agpipe.energy.band import (
    NO_BAND_NOTE,
    at_model_energy,
    band_note,
    check_risk,
    priced_robot,
    with_band,
)
from agpipe.energy.model import drive_coefficients, fly_coefficients, joules_per_soc
from agpipe.energy.uncertainty import EnergyUncertainty, energy_quantile, mode_quantile_factors
from agpipe.errors import ConfigError
from agpipe.types import Plan, PlanStatus, Waypoints

UNC = EnergyUncertainty(0.3, 0.1, source="unit", runs=9)


def robot() -> RobotParams:
    return RobotParams().with_uncertainty(UNC)


def plan_of(steps: list[float], fly: list[bool], r: RobotParams) -> Plan:
    e = np.cumsum(np.asarray(steps, dtype=np.float64))
    n = len(e)
    soc = r.battery.soc0 - e / joules_per_soc(r.energy)
    wp = Waypoints(
        x=np.arange(n, dtype=np.float64), y=np.zeros(n), z=np.zeros(n),
        fly=np.asarray(fly), t_s=np.arange(n, dtype=np.float64), energy_j=e, soc=soc,
        row=np.zeros(n, np.int64), col=np.zeros(n, np.int64), level=np.full(n, -1, np.int64),
    )  # fmt: skip
    return Plan(
        PlanStatus.OK, "optimal", waypoints=wp, energy_j=float(e[-1]), soc_final=float(soc[-1])
    )


def test_pricing_scales_each_mode_and_comes_back_exactly() -> None:
    r = robot()
    priced = priced_robot(r, 0.05)
    k_fly, k_drive = mode_quantile_factors(UNC, 0.95)
    assert k_fly == pytest.approx(math.exp(1.6448536 * 0.3))
    f0, f1 = fly_coefficients(r.energy), fly_coefficients(priced.energy)
    d0, d1 = drive_coefficients(r.energy), drive_coefficients(priced.energy)
    assert f1.per_m_j == pytest.approx(k_fly * f0.per_m_j) and f1.up_per_m_j == pytest.approx(
        k_fly * f0.up_per_m_j
    )
    assert (d1.step_j, d1.per_m_j) == pytest.approx((k_drive * d0.step_j, k_drive * d0.per_m_j))
    assert priced.energy.transform_energy_j == pytest.approx(k_fly * r.energy.transform_energy_j)
    assert priced.battery.soc_reserve == 0.0
    # The search's SOC is never below the model's: the battery grows with the larger factor.
    assert priced.energy.battery_capacity_wh == pytest.approx(k_fly * r.energy.battery_capacity_wh)
    fly = [False, False, True, True, False]
    model = plan_of([0.0, 300.0, 5000.0, 2000.0, 300.0], fly, r)
    assert model.waypoints is not None
    steps = np.diff(model.waypoints.energy_j, prepend=0.0)
    searched = plan_of(list(steps * np.where(fly, k_fly, k_drive)), fly, priced)
    back = at_model_energy(searched, r, priced)
    assert back.waypoints is not None
    assert np.allclose(back.waypoints.energy_j, model.waypoints.energy_j)
    assert np.allclose(back.waypoints.soc, model.waypoints.soc)
    assert back.energy_j == pytest.approx(model.energy_j)
    with pytest.raises(ConfigError, match=r"r\.toml \(paper-hexacopter\) has no \[uncertainty\]"):
        priced_robot(RobotParams(), 0.05, "r.toml")


def test_the_band_brackets_the_soc_and_the_risk_judges_the_plan() -> None:
    r = robot()
    q = joules_per_soc(r.energy)
    fly = [False, True, True, False]
    plan = plan_of([0.0, 0.3 * q, 0.3 * q, 0.05 * q], fly, r)  # ends at SOC 0.35, reserve 0.1
    banded = with_band(plan, r)
    wp = banded.waypoints
    assert wp is not None and wp.soc_p05 is not None and wp.soc_p95 is not None
    assert np.all(wp.soc_p05 <= wp.soc) and np.all(wp.soc <= wp.soc_p95)
    assert banded.energy_j_p95 == pytest.approx(energy_quantile(0.6 * q, 0.05 * q, UNC, 0.95))
    assert 0.0 < banded.reserve_breach_probability < 1.0
    assert banded.metadata["uncertainty"] == "unit" and banded.ok
    p = banded.reserve_breach_probability
    assert with_band(plan, r, risk=min(1.0, 1.5 * p)).ok
    judged = with_band(plan, r, risk=0.5 * p)
    assert judged.status is PlanStatus.INFEASIBLE
    assert judged.reason.startswith(f"reserve breach probability {p:.3f} exceeds --risk")
    assert "below the reserve 0.10" in judged.reason and "median SOC 0.350" in judged.reason
    assert band_note(banded, r).startswith("SOC p05 ") and f"breach {100 * p:.1f} %" in band_note(
        banded, r
    )


def test_a_robot_without_uncertainty_has_no_band() -> None:
    plain = RobotParams()
    plan = plan_of([0.0, 1000.0], [False, False], plain)
    assert with_band(plan, plain, risk=None) is plan
    assert band_note(plan, plain) == NO_BAND_NOTE == "no uncertainty calibrated"
    assert band_note(Plan(PlanStatus.ERROR, "optimal", reason="x"), robot()) == ""


@pytest.mark.parametrize("bad", [0.0, 1.0, -0.1, math.nan, math.inf])
def test_a_risk_is_a_probability_strictly_inside_0_1(bad: float) -> None:
    with pytest.raises(ValueError, match="--risk"):
        check_risk(bad)
    assert check_risk(None) is None and check_risk(0.05) == 0.05
