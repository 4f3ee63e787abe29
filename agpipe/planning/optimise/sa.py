"""``sa``: classic simulated annealing (Kirkpatrick et al. 1983) with a budget-tied schedule.

One state in box units. A neighbour is the state plus a Gaussian step whose scale shrinks
geometrically from ``step0`` to the fitness resolution (one cell) over the budget; it is accepted
when better, or with probability ``exp(-dF / T)`` when worse (Metropolis). The temperature falls
geometrically from ``T0`` to ``T0 * final_temperature_ratio`` over the budget, with ``T0`` set
from the first ``probes`` neighbours so that an average worsening is accepted with probability
``initial_acceptance`` (which makes the method independent of the fitness's scale).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agpipe.planning.optimise.protocol import BudgetedFitness
from agpipe.types import FloatArray

__all__ = ["SimulatedAnnealing", "SimulatedAnnealingParams"]


@dataclass(frozen=True)
class SimulatedAnnealingParams:
    """Initial step (box units), acceptance of an average worsening at the start, cooling."""

    step0: float = 0.3
    initial_acceptance: float = 0.8
    final_temperature_ratio: float = 1e-3
    probes: int = 8


class SimulatedAnnealing:
    name = "sa"

    def __init__(self, params: SimulatedAnnealingParams | None = None) -> None:
        self.params = params or SimulatedAnnealingParams()

    def minimize(self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator) -> None:
        p = self.params
        k = fitness.dim
        step_end = min(fitness.unit_resolution, p.step0) or p.step0
        steps = max(fitness.remaining - 1, 1)
        step_ratio = (step_end / p.step0) ** (1.0 / steps)
        temp_ratio = p.final_temperature_ratio ** (1.0 / steps)
        x = fitness.to_unit(x0)
        f = fitness(fitness.from_unit(x))
        step = p.step0
        worse: list[float] = []
        temp = math.nan  # set from the probes
        i = 0
        while True:
            cand = np.clip(x + rng.normal(0.0, step, k), 0.0, 1.0)
            f_cand = fitness(fitness.from_unit(cand))
            delta = f_cand - f
            if math.isnan(temp):
                if delta > 0.0 and math.isfinite(delta):
                    worse.append(delta)
                if i + 1 >= p.probes:
                    mean = float(np.mean(worse)) if worse else 1.0
                    temp = -mean / math.log(p.initial_acceptance)
                accept = delta <= 0.0
            else:
                accept = delta <= 0.0 or rng.uniform() < math.exp(-delta / temp)
                temp *= temp_ratio
            if accept:
                x, f = cand, f_cand
            step *= step_ratio
            i += 1
