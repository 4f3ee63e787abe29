"""Run simulator: re-time a planned path with a "true" robot (:mod:`agpipe.simulate.kinematics`)
and write it as a real ROS bag with noise (:mod:`agpipe.simulate.simulator`).

See ``docs/simulate.md``.
"""

from agpipe.simulate.kinematics import (
    Kinematics,
    MotionParams,
    TerrainSampler,
    Timeline,
    build_timeline,
    sample_kinematics,
)
from agpipe.simulate.simulator import (
    BagFormat,
    NoiseParams,
    PlannedRun,
    SensorRates,
    SimulationResult,
    read_planned_run,
    simulate_run,
    start_time_ns,
    terrain_sampler,
)

__all__ = [
    "BagFormat",
    "Kinematics",
    "MotionParams",
    "NoiseParams",
    "PlannedRun",
    "SensorRates",
    "SimulationResult",
    "TerrainSampler",
    "Timeline",
    "build_timeline",
    "read_planned_run",
    "sample_kinematics",
    "simulate_run",
    "start_time_ns",
    "terrain_sampler",
]
