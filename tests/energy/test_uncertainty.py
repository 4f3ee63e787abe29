"""The predictive energy distribution: quantiles, intervals and breach probabilities against
independent oracles (scipy.stats for one mode, a large seeded Monte Carlo for two), the per-mode
split of a path, and the predictive distribution from held-out log errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from agpipe.energy.uncertainty import (
    EnergyUncertainty,
    energy_exceedance_probability,
    energy_interval,
    energy_quantile,
    energy_quantiles,
    mode_energies,
    mode_quantile_factors,
    predictive_from_log_errors,
    reserve_breach_probability,
    soc_band,
)
from agpipe.errors import ConfigError

T5 = EnergyUncertainty(0.2, 0.3, fly_log_bias=0.05, drive_log_bias=-0.1, dof=5.0, source="t")
NORMAL = EnergyUncertainty(0.15, 0.25, source="fit", runs=12)
HEAVY = EnergyUncertainty(0.35, 0.35, dof=3.0)  # three runs' worth: heavy tails


def _draws(unc: EnergyUncertainty, n: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Mode factors exp(z) drawn independently (the oracle)."""
    rng = np.random.default_rng(7)

    def t(size: int) -> np.ndarray:
        if math.isinf(unc.dof):
            return rng.standard_normal(size)
        return rng.standard_t(unc.dof, size) * math.sqrt((unc.dof - 2.0) / unc.dof)

    return (
        np.exp(unc.fly_log_bias + unc.fly_log_sigma * t(n)),
        np.exp(unc.drive_log_bias + unc.drive_log_sigma * t(n)),
    )


@pytest.mark.parametrize("unc", [T5, NORMAL])
def test_one_mode_quantiles_are_scipys(unc: EnergyUncertainty) -> None:
    scale = 1.0 if math.isinf(unc.dof) else math.sqrt((unc.dof - 2.0) / unc.dof)
    dist = stats.norm() if math.isinf(unc.dof) else stats.t(unc.dof)
    for p in (0.05, 0.5, 0.95, 0.999):
        z = dist.ppf(p) * scale
        fly = 1000.0 * math.exp(unc.fly_log_bias + unc.fly_log_sigma * z)
        drive = 400.0 * math.exp(unc.drive_log_bias + unc.drive_log_sigma * z)
        assert energy_quantile(1000.0, 0.0, unc, p) == pytest.approx(fly, rel=1e-10)
        assert energy_quantile(0.0, 400.0, unc, p) == pytest.approx(drive, rel=1e-10)
        kf, kd = mode_quantile_factors(unc, p)
        assert (kf * 1000.0, kd * 400.0) == pytest.approx((fly, drive), rel=1e-10)
    # sigma is a standard deviation whatever the dof: the t is scaled to unit variance.
    f, _ = _draws(unc)
    assert np.std(np.log(f)) == pytest.approx(unc.fly_log_sigma, rel=0.01)


@pytest.mark.parametrize("unc", [T5, NORMAL, HEAVY])
@pytest.mark.parametrize(("e_fly", "e_drive"), [(3000.0, 1000.0), (500.0, 4500.0), (1.0, 1.0)])
def test_two_modes_match_a_monte_carlo(
    unc: EnergyUncertainty, e_fly: float, e_drive: float
) -> None:
    f, d = _draws(unc)
    energy = e_fly * f + e_drive * d
    for p in (0.05, 0.5, 0.95):
        assert energy_quantile(e_fly, e_drive, unc, p) == pytest.approx(
            float(np.quantile(energy, p)), rel=5e-3
        )
    budget = float(np.quantile(energy, 0.9))
    mc = float(np.mean(energy > budget))
    assert energy_exceedance_probability(e_fly, e_drive, unc, budget) == pytest.approx(mc, abs=2e-3)
    lo, mid, hi = energy_interval(e_fly, e_drive, unc)
    assert lo < mid < hi and mid == energy_quantile(e_fly, e_drive, unc, 0.5)
    assert float(np.mean((energy >= lo) & (energy <= hi))) == pytest.approx(0.9, abs=2e-3)


def test_independent_modes_are_narrower_than_one_shared_factor() -> None:
    """Two independent factors partly cancel: the 95 % energy is below the sum of each mode's
    95 % (what one factor for both modes would give) and above the larger one alone."""
    kf, kd = mode_quantile_factors(NORMAL, 0.95)
    q = energy_quantile(1000.0, 1000.0, NORMAL, 0.95)
    assert max(kf, kd) * 1000.0 < q < (kf + kd) * 1000.0


def test_per_sample_quantiles_match_the_exact_ones_and_end_exactly() -> None:
    rng = np.random.default_rng(3)
    steps_f = rng.uniform(0.0, 50.0, 300) * (rng.random(300) < 0.5)
    steps_d = rng.uniform(0.0, 30.0, 300) * (steps_f == 0.0)
    f, d = np.cumsum(steps_f), np.cumsum(steps_d)
    got = energy_quantiles(f, d, T5, 0.95)
    exact = np.array([energy_quantile(a, b, T5, 0.95) for a, b in zip(f, d, strict=True)])
    assert np.allclose(got, exact, rtol=3e-4, atol=1e-9)
    assert got[-1] == pytest.approx(exact[-1], rel=1e-9)
    assert np.all(np.diff(got) >= -1e-9)  # energy never falls along a path


def test_breach_probability_is_that_of_the_whole_path() -> None:
    q = 1.0e6
    f, d = 500_000.0, 200_000.0
    p = reserve_breach_probability(f, d, T5, soc0=1.0, soc_reserve=0.2, battery_j=q)
    assert p == pytest.approx(energy_exceedance_probability(f, d, T5, 0.8 * q))
    fd, dd = _draws(T5)
    assert p == pytest.approx(float(np.mean(f * fd + d * dd > 0.8 * q)), abs=2e-3)
    exact = EnergyUncertainty(0.0, 0.0, source="exact")
    assert reserve_breach_probability(f, d, exact, soc0=1.0, soc_reserve=0.2, battery_j=q) == 0.0
    assert reserve_breach_probability(f, d, exact, soc0=0.75, soc_reserve=0.2, battery_j=q) == 1.0


def test_mode_split_counts_transforms_as_fly_and_the_band_brackets_soc() -> None:
    energy = np.array([0.0, 100.0, 1100.0, 1300.0, 2300.0, 2400.0])
    fly = np.array([False, False, True, True, True, False])  # take-off, fly, landing, drive
    f, d = mode_energies(energy, fly)
    assert f.tolist() == [0.0, 0.0, 1000.0, 1200.0, 2200.0, 2200.0]
    assert d.tolist() == [0.0, 100.0, 100.0, 100.0, 100.0, 200.0]
    q = 10_000.0
    soc = 1.0 - energy / q
    lo, hi = soc_band(energy, fly, NORMAL, soc0=1.0, battery_j=q)
    assert lo[0] == hi[0] == 1.0
    assert np.all(lo[1:] < soc[1:]) and np.all(soc[1:] < hi[1:])
    assert lo[-1] == pytest.approx(1.0 - energy_quantile(f[-1], d[-1], NORMAL, 0.95) / q)
    assert hi[-1] == pytest.approx(1.0 - energy_quantile(f[-1], d[-1], NORMAL, 0.05) / q)


def test_predictive_from_log_errors_is_a_student_t_of_n_degrees() -> None:
    """Three errors 0.15, -0.19, 0.25: scale sqrt(mean(e^2)) = 0.199, n = 3 degrees of freedom,
    standard deviation 0.199 * sqrt(3); the 90 % interval of one mode is scipy's t's."""
    sigma, dof = predictive_from_log_errors([0.15, -0.19, 0.25])
    scale = math.sqrt((0.15**2 + 0.19**2 + 0.25**2) / 3.0)
    assert (sigma, dof) == (pytest.approx(scale * math.sqrt(3.0)), 3.0)
    unc = EnergyUncertainty(sigma, 0.0, dof=dof, source="three runs", runs=3)
    lo, mid, hi = energy_interval(1000.0, 0.0, unc)
    t95 = float(stats.t(3).ppf(0.95)) * scale
    assert (lo, mid, hi) == (
        pytest.approx(1000.0 * math.exp(-t95)),
        pytest.approx(1000.0),
        pytest.approx(1000.0 * math.exp(t95)),
    )
    with pytest.raises(ValueError, match="at least 3"):
        predictive_from_log_errors([0.1, 0.2])


@pytest.mark.parametrize(
    ("values", "match"),
    [
        ({"fly_log_sigma": -0.1}, r"fly_log_sigma = -0.1 is out of range"),
        ({"drive_log_sigma": math.nan}, r"drive_log_sigma = nan is not finite"),
        ({"fly_log_bias": math.inf}, r"fly_log_bias = inf is not finite"),
        ({"dof": 2.0}, r"dof = 2.0 is out of range"),
        ({"dof": math.nan}, r"dof = nan is out of range"),
        ({"runs": -1}, r"runs = -1"),
        ({"source": ""}, r"source = ''"),
    ],
)
def test_bad_values_are_config_errors_naming_the_key(values: dict[str, object], match: str) -> None:
    args: dict[str, object] = {"fly_log_sigma": 0.1, "drive_log_sigma": 0.1, **values}
    with pytest.raises(ConfigError, match=match):
        EnergyUncertainty(**args)  # type: ignore[arg-type]
