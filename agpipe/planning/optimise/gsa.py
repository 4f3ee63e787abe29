"""``gsa``: scipy's dual annealing without its local search (generalised simulated annealing).

``scipy.optimize.dual_annealing(no_local_search=True)`` is generalised simulated annealing
(Tsallis & Stariolo 1996) with its default visiting and acceptance parameters. Its acceptance rule
depends on the scale of the fitness, so it sees the fitness relative to the initial point's,
``1000 * (F - F0) / |F0|`` (an order-preserving affine map: the same minimiser). The budget is
enforced by the :class:`BudgetedFitness`; when annealing ends early the runner restarts it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agpipe.planning.optimise.protocol import BudgetedFitness
from agpipe.types import FloatArray

__all__ = ["DualAnnealing", "DualAnnealingParams"]


@dataclass(frozen=True)
class DualAnnealingParams:
    """scipy's defaults: initial temperature, visiting and acceptance parameters."""

    initial_temp: float = 5230.0
    visit: float = 2.62
    accept: float = -5.0
    relative_scale: float = 1000.0


class DualAnnealing:
    name = "gsa"

    def __init__(self, params: DualAnnealingParams | None = None) -> None:
        self.params = params or DualAnnealingParams()

    def minimize(self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator) -> None:
        p = self.params
        f0 = fitness(x0)
        scale = p.relative_scale / max(abs(f0), 1e-12) if math.isfinite(f0) else 1.0

        def relative(x: FloatArray) -> float:
            f = fitness(x)
            return (f - f0) * scale if math.isfinite(f) else math.inf

        lo, hi = fitness.lower, fitness.upper
        hi_eff = np.where(hi > lo, hi, lo + 1e-9)
        # scipy.optimize costs ~0.2 s to import; only runs that use it pay for it.
        from scipy.optimize import dual_annealing

        dual_annealing(
            relative,
            bounds=list(zip(lo.tolist(), hi_eff.tolist(), strict=True)),
            x0=np.minimum(x0, hi_eff),
            maxiter=10**6,
            maxfun=max(fitness.remaining, 1),
            initial_temp=p.initial_temp,
            visit=p.visit,
            accept=p.accept,
            no_local_search=True,
            rng=rng,
        )
