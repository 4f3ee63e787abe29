"""``ga``: a real-coded genetic algorithm (the paper's "traditional" GA comparator).

Generational GA in box units: the initial population is the initial point plus uniform random
members; each generation keeps the ``elites`` best, fills the rest with children of binary
tournament winners by blend crossover (BLX-alpha, with probability ``crossover_rate``) and
Gaussian mutation of each gene with probability ``mutation_rate`` (default 1/k), clipped to the
box. A generation is evaluated as one batch. scipy has no GA (its differential evolution is the
``de`` comparator); this one is written for low per-evaluation overhead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agpipe.planning.optimise.protocol import BudgetedFitness
from agpipe.types import FloatArray

__all__ = ["GeneticAlgorithm", "GeneticAlgorithmParams"]


@dataclass(frozen=True)
class GeneticAlgorithmParams:
    """Population size, elites, crossover (BLX-alpha) and Gaussian mutation (box units)."""

    population: int = 12
    elites: int = 2
    crossover_rate: float = 0.9
    blend_alpha: float = 0.5
    mutation_rate: float | None = None  # None: 1 / dimensions
    mutation_sigma: float = 0.1


class GeneticAlgorithm:
    name = "ga"

    def __init__(self, params: GeneticAlgorithmParams | None = None) -> None:
        self.params = params or GeneticAlgorithmParams()

    def minimize(self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator) -> None:
        p = self.params
        k = fitness.dim
        n = p.population
        rate = p.mutation_rate if p.mutation_rate is not None else 1.0 / k
        pop = rng.uniform(0.0, 1.0, (n, k))
        pop[0] = fitness.to_unit(x0)
        f = fitness.many(fitness.from_unit(pop))
        n_children = n - p.elites
        while True:
            order = np.argsort(f, kind="stable")
            # Binary tournaments: the fitter of two random members, twice per child.
            a = rng.integers(0, n, (2, n_children))
            b = rng.integers(0, n, (2, n_children))
            winners = np.where(f[a] <= f[b], a, b)
            mum, dad = pop[winners[0]], pop[winners[1]]
            lo, hi = np.minimum(mum, dad), np.maximum(mum, dad)
            span = hi - lo
            u = rng.uniform(0.0, 1.0, (n_children, k))
            blend = lo - p.blend_alpha * span + u * (1.0 + 2.0 * p.blend_alpha) * span
            cross = rng.uniform(0.0, 1.0, (n_children, 1)) < p.crossover_rate
            children = np.where(cross, blend, mum)
            mutate = rng.uniform(0.0, 1.0, (n_children, k)) < rate
            children = children + mutate * rng.normal(0.0, p.mutation_sigma, (n_children, k))
            children = np.clip(children, 0.0, 1.0)
            f_children = fitness.many(fitness.from_unit(children))
            elite = order[: p.elites]
            pop = np.concatenate([pop[elite], children])
            f = np.concatenate([f[elite], f_children])
