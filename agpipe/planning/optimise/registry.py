"""Optimisers by name: ``bas`` (the paper's), ``bas-budget``, ``pso``, ``ga``, ``sa`` (the paper's
three comparators), and scipy's ``de`` (differential evolution) and ``gsa`` (dual annealing).

``none`` is not an optimiser: it means "keep the searches' own switching points" and is handled
by the callers (:func:`agpipe.planning.switching.optimise_switch_points` and the scenario hook).
"""

from __future__ import annotations

from collections.abc import Callable

from agpipe.config import OptimiserParams
from agpipe.errors import PlanningError
from agpipe.planning.names import OptimizerName
from agpipe.planning.optimise.bas import BAS, BASParams, BudgetBAS
from agpipe.planning.optimise.de import DifferentialEvolution
from agpipe.planning.optimise.ga import GeneticAlgorithm
from agpipe.planning.optimise.gsa import DualAnnealing
from agpipe.planning.optimise.protocol import Optimizer
from agpipe.planning.optimise.pso import PSO
from agpipe.planning.optimise.sa import SimulatedAnnealing

__all__ = ["OPTIMIZERS", "OPTIMIZER_CHOICES", "make_optimizer"]


def _bas(params: OptimiserParams) -> Optimizer:
    return BAS(
        BASParams(
            d0=params.bas_d0,
            delta0=params.bas_delta0,
            d_decay=params.bas_d_decay,
            d_floor=params.bas_d_floor,
            delta_decay=params.bas_delta_decay,
        )
    )


OPTIMIZERS: dict[OptimizerName, Callable[[OptimiserParams], Optimizer]] = {
    OptimizerName.BAS: _bas,
    OptimizerName.BAS_BUDGET: lambda params: BudgetBAS(),
    OptimizerName.PSO: lambda params: PSO(),
    OptimizerName.GA: lambda params: GeneticAlgorithm(),
    OptimizerName.SA: lambda params: SimulatedAnnealing(),
    OptimizerName.DE: lambda params: DifferentialEvolution(),
    OptimizerName.GSA: lambda params: DualAnnealing(),
}

OPTIMIZER_CHOICES: tuple[str, ...] = tuple(OptimizerName)


def make_optimizer(name: str, params: OptimiserParams | None = None) -> Optimizer:
    """The optimiser called ``name``, set up from the robot's ``[optimiser]`` section."""
    factory = OPTIMIZERS.get(OptimizerName(name)) if name in OPTIMIZER_CHOICES else None
    if factory is None:
        raise PlanningError(
            f"unknown optimiser {name!r} (choose from {', '.join(OPTIMIZER_CHOICES)})"
        )
    return factory(params or OptimiserParams())
