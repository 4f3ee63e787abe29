"""Calibration: learn the robot's energy model and M-index limits from its recorded runs."""

from agpipe.calibration.calibrate import (
    CalibrationResult,
    RunCalibration,
    calibrate_runs,
    prepare_run,
)
from agpipe.calibration.dataset import (
    collect_runs,
    is_ingested_folder,
    load_ingested,
    run_from_tables,
)
from agpipe.calibration.features.observations import (
    MeasuredPower,
    PowerObservations,
    SwitchObservation,
    measured_power,
    power_observations,
    switch_observations,
)
from agpipe.calibration.fit.energy import fit_energy
from agpipe.calibration.fit.estimates import (
    FIT_PARAMETERS,
    EnergyFit,
    ParamEstimate,
    RegimeStats,
)
from agpipe.calibration.fit.limits import (
    DriveTrack,
    LimitEstimate,
    LimitsFit,
    SwitchPlace,
    fit_limits,
)
from agpipe.calibration.fit.power_model import fly_power_w, predicted_power_w
from agpipe.calibration.paths import CalibrationOutput, calibrate_paths
from agpipe.calibration.records import (
    REGIMES,
    BatterySeries,
    CalibrationOptions,
    GnssSeries,
    ImuSeries,
    ModeSeries,
    PoseSeries,
    RunStreams,
)
from agpipe.calibration.report.markdown import render_markdown, write_report
from agpipe.calibration.report.robot_table import calibration_table
from agpipe.calibration.validate.crossval import leave_one_run_out
from agpipe.calibration.validate.heldout import RunEnergyCheck

__all__ = [
    "FIT_PARAMETERS",
    "REGIMES",
    "BatterySeries",
    "CalibrationOptions",
    "CalibrationOutput",
    "CalibrationResult",
    "DriveTrack",
    "EnergyFit",
    "GnssSeries",
    "ImuSeries",
    "LimitEstimate",
    "LimitsFit",
    "MeasuredPower",
    "ModeSeries",
    "ParamEstimate",
    "PoseSeries",
    "PowerObservations",
    "RegimeStats",
    "RunCalibration",
    "RunEnergyCheck",
    "RunStreams",
    "SwitchObservation",
    "SwitchPlace",
    "calibrate_paths",
    "calibrate_runs",
    "calibration_table",
    "collect_runs",
    "fit_energy",
    "fit_limits",
    "fly_power_w",
    "is_ingested_folder",
    "leave_one_run_out",
    "load_ingested",
    "measured_power",
    "power_observations",
    "predicted_power_w",
    "prepare_run",
    "render_markdown",
    "run_from_tables",
    "switch_observations",
    "write_report",
]
