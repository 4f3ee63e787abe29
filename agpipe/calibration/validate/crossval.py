"""Leave-one-run-out folds (pure).

Every fold is :func:`~agpipe.calibration.validate.folds.fit_fold` on the training runs without
one run, then :func:`~agpipe.calibration.validate.folds.predict` of that run's blind view: the
structure, the fit, the hover powers, the proxy and the spread of the interval all come from
the other runs. What does not depend on the left-out run is computed once: every run's
observations and blind view, and the starting values of the fits. A fold's starting values are
the estimates of the fit on the half of the runs that does not hold its left-out run (runs
alternate between the halves), so they never carry that run's battery either.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from agpipe.calibration.records import CalibrationOptions
from agpipe.calibration.validate.folds import (
    BlindRun,
    FoldModel,
    Prediction,
    TrainingRun,
    fit_fold,
    predict,
)
from agpipe.config import EnergyParams, RobotKind

__all__ = ["FoldOutcome", "FoldProblem", "leave_one_run_out"]

# Below this many training runs the folds start from the prior (the halves would be too small
# to give useful starting values).
_MIN_RUNS_FOR_WARM_START = 6


@dataclass(frozen=True)
class FoldProblem:
    """Everything the folds need: training runs, blind views of the runs to predict, the
    prior's energy parameters and the settings."""

    training: tuple[TrainingRun, ...]
    blinds: tuple[BlindRun, ...]
    prior: EnergyParams
    options: CalibrationOptions
    step_m: float | None
    kind: RobotKind


@dataclass(frozen=True)
class FoldOutcome:
    """The fold of one left-out run: its prediction (None: no other run to fit on) and the
    fold's model (None likewise)."""

    run_id: str
    prediction: Prediction | None
    model: FoldModel | None = None


def _fold(
    problem: FoldProblem, blind: BlindRun, starts: Mapping[str, dict[str, float]]
) -> FoldOutcome:
    training = [t for t in problem.training if t.run_id != blind.run_id]
    if not training:
        return FoldOutcome(blind.run_id, None)
    model = fit_fold(
        training,
        problem.prior,
        problem.options,
        problem.step_m,
        problem.kind,
        start=starts.get(blind.run_id),
    )
    return FoldOutcome(blind.run_id, predict(model, blind), model)


def _warm_starts(problem: FoldProblem) -> dict[str, dict[str, float]]:
    """Per left-out run, the estimates of the fit on the half of the runs without it."""
    runs = problem.training
    if len(runs) < _MIN_RUNS_FOR_WARM_START:
        return {}
    half_of = {t.run_id: i % 2 for i, t in enumerate(runs)}
    start_of: list[dict[str, float]] = []
    for half in (0, 1):
        others = [t for t in runs if half_of[t.run_id] != half]
        model = fit_fold(others, problem.prior, problem.options, problem.step_m, problem.kind)
        start_of.append(
            {
                e.name: e.value
                for e in model.fit.estimates
                if e.status == "fitted" and math.isfinite(e.value)
            }
        )
    # A run predicted but never trained on (screened out) is in neither half: its fold holds
    # every training run, and either half's fit is a start without its battery.
    return {b.run_id: start_of[half_of.get(b.run_id, 0)] for b in problem.blinds}


def leave_one_run_out(problem: FoldProblem) -> dict[str, FoldOutcome]:
    """One fold per blind run of ``problem``, by run id."""
    starts = _warm_starts(problem)
    return {b.run_id: _fold(problem, b, starts) for b in problem.blinds}
