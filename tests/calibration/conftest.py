"""Fixtures of the calibration tests: short runs simulated once with the true robot (motor
efficiency 0.52 and rolling friction 0.075 against the prior's 0.58 and 0.06), with the default
sensor noise, for three seeds, and ingested; plus a held-out run."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from agpipe.config import RobotParams, load_robot
from agpipe.simulate import SimulationResult
from tests.calibration.simulated import PATH_A, PATH_B, PATH_C, simulate_and_ingest, write_dem

REPO = Path(__file__).resolve().parents[2]
TRUE_ROBOT = REPO / "sample_data" / "robots" / "true_robot.toml"
PAPER_ROBOT = REPO / "sample_data" / "robots" / "paper.toml"
PX4_PRIOR = REPO / "sample_data" / "robots" / "px4_quad_prior.toml"
SEEDS = (1, 2, 3)


@dataclass(frozen=True)
class SimulatedCampaign:
    """Ingested training runs per seed (paths A and B), one held-out run (path C), the DEM."""

    dem: Path
    training: dict[int, Path]
    held_out: Path
    results: dict[str, SimulationResult]
    truth: RobotParams

    def calibrate_args(self, seed: int, out: Path, *extra: str) -> list[str]:
        """``agpipe calibrate`` of seed ``seed``'s training runs with the paper prior and the
        DEM, writing ``out/robot.toml`` and ``out/report``, plus ``extra`` options."""
        return [
            "calibrate", str(self.training[seed]), "--prior", str(PAPER_ROBOT),
            "--dem", str(self.dem), "--out", str(out / "robot.toml"),
            "--report", str(out / "report"), *extra,
        ]  # fmt: skip


@pytest.fixture(scope="session")
def true_robot() -> RobotParams:
    return load_robot(TRUE_ROBOT)


@pytest.fixture(scope="session")
def campaign(
    tmp_path_factory: pytest.TempPathFactory, true_robot: RobotParams
) -> SimulatedCampaign:
    root = tmp_path_factory.mktemp("calibration-sim")
    dem = write_dem(root / "plane.tif")
    training: dict[int, Path] = {}
    results: dict[str, SimulationResult] = {}
    for seed in SEEDS:
        folder = root / f"seed{seed}"
        folder.mkdir()
        runs = [(f"a{seed}", PATH_A, seed), (f"b{seed}", PATH_B, 100 + seed)]
        training[seed], res = simulate_and_ingest(runs, true_robot, dem, folder)
        results.update(res)
    folder = root / "held_out"
    folder.mkdir()
    held_out, res = simulate_and_ingest([("c", PATH_C, 7)], true_robot, dem, folder)
    results.update(res)
    return SimulatedCampaign(dem, training, held_out, results, true_robot)
