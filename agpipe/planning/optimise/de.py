"""``de``: scipy's differential evolution (Storn & Price 1997), the well-kept evolutionary method.

``scipy.optimize.differential_evolution`` with the initial point in the first population, no
convergence tolerance (``tol = atol = 0``: it stops only when the population has collapsed onto
one fitness value) and no gradient polish (the fitness is piecewise constant on grid cells).
DE runs vectorised (one fitness call per generation, ``updating="deferred"``), so its Python
overhead per member stays small. The budget is enforced by the :class:`BudgetedFitness` it
calls; when DE stops early the runner restarts it from the best point with the remaining budget.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agpipe.planning.optimise.protocol import BudgetedFitness
from agpipe.types import FloatArray

__all__ = ["DifferentialEvolution", "DifferentialEvolutionParams"]


@dataclass(frozen=True)
class DifferentialEvolutionParams:
    """Population multiplier (members = popsize * dimensions), mutation range, crossover."""

    popsize: int = 5
    mutation: tuple[float, float] = (0.5, 1.0)
    recombination: float = 0.7
    strategy: str = "best1bin"


class DifferentialEvolution:
    name = "de"

    def __init__(self, params: DifferentialEvolutionParams | None = None) -> None:
        self.params = params or DifferentialEvolutionParams()

    def minimize(self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator) -> None:
        p = self.params
        lo, hi = fitness.lower, fitness.upper
        # A flat dimension (zero-width bounds) is not allowed by scipy: widen it harmlessly,
        # the wrapper clips it back.
        hi_eff = np.where(hi > lo, hi, lo + 1e-9)
        # scipy.optimize costs ~0.2 s to import; only runs that use it pay for it.
        from scipy.optimize import differential_evolution

        differential_evolution(
            lambda xs: fitness.many(np.asarray(xs).T),  # scipy passes (dim, members)
            bounds=list(zip(lo.tolist(), hi_eff.tolist(), strict=True)),
            x0=np.minimum(x0, hi_eff),
            strategy=p.strategy,
            popsize=p.popsize,
            mutation=p.mutation,
            recombination=p.recombination,
            maxiter=10**9,
            tol=0.0,
            atol=0.0,
            polish=False,
            init="latinhypercube",
            updating="deferred",
            vectorized=True,
            rng=rng,
        )
