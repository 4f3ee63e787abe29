"""Switching-point optimisers behind one protocol, each run at an exact evaluation budget."""

from agpipe.planning.optimise.bas import BAS, BASParams, BudgetBAS, BudgetBASParams
from agpipe.planning.optimise.de import DifferentialEvolution, DifferentialEvolutionParams
from agpipe.planning.optimise.ga import GeneticAlgorithm, GeneticAlgorithmParams
from agpipe.planning.optimise.gsa import DualAnnealing, DualAnnealingParams
from agpipe.planning.optimise.protocol import (
    BudgetedFitness,
    BudgetExhaustedError,
    Optimizer,
    OptimizeResult,
    run_optimizer,
)
from agpipe.planning.optimise.pso import PSO, PSOParams
from agpipe.planning.optimise.registry import OPTIMIZER_CHOICES, OPTIMIZERS, make_optimizer
from agpipe.planning.optimise.sa import SimulatedAnnealing, SimulatedAnnealingParams

__all__ = [
    "BAS",
    "OPTIMIZERS",
    "OPTIMIZER_CHOICES",
    "PSO",
    "BASParams",
    "BudgetBAS",
    "BudgetBASParams",
    "BudgetExhaustedError",
    "BudgetedFitness",
    "DifferentialEvolution",
    "DifferentialEvolutionParams",
    "DualAnnealing",
    "DualAnnealingParams",
    "GeneticAlgorithm",
    "GeneticAlgorithmParams",
    "OptimizeResult",
    "Optimizer",
    "PSOParams",
    "SimulatedAnnealing",
    "SimulatedAnnealingParams",
    "make_optimizer",
    "run_optimizer",
]
