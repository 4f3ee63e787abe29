"""The leak test: a held-out prediction is blind to its run's battery.

Every held-out run's battery stream is replaced with random values (the same sample times,
voltage and current drawn uniformly over the run's own ranges); every ``energy_heldout_j`` must
stay bit-identical, and so must the ends of its 90 % interval. For leave-one-run-out, run
``i``'s battery is randomised and only run ``i``'s own held-out energy is compared (the other
folds train on it); for ``--holdout``, every held-out run is randomised at once. On the
simulated campaign and on the shared real PX4 flights.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from agpipe.calibration import RunStreams, calibrate_runs, load_ingested
from agpipe.config import RobotParams, load_robot
from agpipe.logs import ingest_paths
from tests.calibration.conftest import PAPER_ROBOT, SimulatedCampaign

REPO = Path(__file__).resolve().parents[2]
ROBOTS = REPO / "sample_data" / "robots"
FLIGHTS = ("px4_quad_8s_flight_86s.ulg", "px4_x500_4s_mission_89s.ulg", "px4_quad_6s_esc_39s.ulg")


def randomised(run: RunStreams, seed: int) -> RunStreams:
    """``run`` with random battery values at the same sample times."""
    battery = run.battery
    assert battery is not None
    rng = np.random.default_rng(seed)

    def noise(values: np.ndarray) -> np.ndarray:
        finite = values[np.isfinite(values)]
        if finite.size == 0:
            return values.copy()
        lo, hi = float(finite.min()), float(finite.max())
        out = rng.uniform(lo, hi if hi > lo else lo + 1.0, values.shape)
        return np.where(np.isfinite(values), out, np.nan)

    random = dataclasses.replace(
        battery,
        voltage_v=noise(battery.voltage_v),
        current_a=noise(battery.current_a),
        soc=noise(battery.soc),
    )
    return dataclasses.replace(run, battery=random)


def heldout(
    runs: Sequence[RunStreams], prior: RobotParams, holdout: Sequence[RunStreams] = ()
) -> dict[str, tuple[float, float, float]]:
    """Per held-out run: its ``energy_heldout_j`` and the ends of its interval."""
    result = calibrate_runs(runs, prior, holdout=holdout)
    roles = {"holdout"} if holdout else {"fit"}
    return {
        c.run_id: (c.held_out_j, c.held_out_p05_j, c.held_out_p95_j)
        for c in result.validation
        if c.role in roles
    }


def assert_loo_blind(runs: list[RunStreams], prior: RobotParams, intervals: bool = False) -> None:
    reference = heldout(runs, prior)
    assert any(np.isfinite(v[0]) for v in reference.values()), reference
    if intervals:  # the interval is checked too, not only NaN = NaN
        assert all(np.isfinite(v).all() for v in reference.values()), reference
    for i, run in enumerate(runs):
        if run.battery is None or run.run_id not in reference:
            continue
        changed = [randomised(r, 17 + i) if j == i else r for j, r in enumerate(runs)]
        again = heldout(changed, prior)
        # Bit-identical (NaN where there is nothing to fit on, in both).
        assert np.array_equal(again[run.run_id], reference[run.run_id], equal_nan=True), (
            run.run_id,
            reference[run.run_id],
            again[run.run_id],
        )


def assert_holdout_blind(
    runs: list[RunStreams], held: list[RunStreams], prior: RobotParams, intervals: bool = False
) -> None:
    reference = heldout(runs, prior, held)
    assert reference and any(np.isfinite(v[0]) for v in reference.values()), reference
    if intervals:
        assert all(np.isfinite(v).all() for v in reference.values()), reference
    again = heldout(runs, prior, [randomised(r, 5 + i) for i, r in enumerate(held)])
    for run_id, value in reference.items():
        assert np.array_equal(again[run_id], value, equal_nan=True), (run_id, value, again)


def test_simulated_leave_one_run_out_is_blind_to_the_held_out_battery(
    campaign: SimulatedCampaign,
) -> None:
    # Seven runs (paths A and B of three seeds, path C): enough for every fold (six training
    # runs) to have an interval.
    runs = [r for seed in sorted(campaign.training) for r in load_ingested(campaign.training[seed])]
    runs += load_ingested(campaign.held_out)
    assert_loo_blind(runs, load_robot(PAPER_ROBOT), intervals=True)


def test_simulated_holdout_is_blind_to_the_held_out_battery(campaign: SimulatedCampaign) -> None:
    runs = [r for seed in sorted(campaign.training) for r in load_ingested(campaign.training[seed])]
    # Path C and renamed copies of seed 1's runs (a copy held out is another run to predict).
    held = [*load_ingested(campaign.held_out), *load_ingested(campaign.training[1])]
    held = [dataclasses.replace(r, run_id=f"h{i}") for i, r in enumerate(held)]
    assert_holdout_blind(runs, held, load_robot(PAPER_ROBOT), intervals=True)


@pytest.fixture(scope="module")
def real_flights(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> list[RunStreams]:
    folder = tmp_path_factory.mktemp("leak-real") / "ingested"
    ingest_paths([shared_data / "logs" / f for f in FLIGHTS], folder).raise_for_failures()
    runs = load_ingested(folder)
    assert len(runs) == 3 and all(r.battery is not None for r in runs)
    return runs


def test_real_leave_one_run_out_is_blind_to_the_held_out_battery(
    real_flights: list[RunStreams],
) -> None:
    # Three airframes calibrated as one fleet (the energies mean little): the question is only
    # whether a held-out prediction sees its battery. The 8S quad's prior holds for none exactly.
    assert_loo_blind(real_flights, load_robot(ROBOTS / "px4_quad_8s_prior.toml"))


def test_real_holdout_is_blind_to_the_held_out_battery(real_flights: list[RunStreams]) -> None:
    first, *rest = real_flights
    assert_holdout_blind([first], rest, load_robot(ROBOTS / "px4_quad_8s_prior.toml"))
