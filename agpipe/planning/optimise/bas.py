"""Beetle Antennae Search: the paper's Steps 1-5 (``bas``) and a budget-aware variant
(``bas-budget``).

Both work in box units (each dimension scaled to [0, 1] over the search box), so the antennae
distance ``d`` and the step ``delta`` are fractions of the box. Faithful BAS (Jiang & Li 2017, as
the paper uses it), per iteration:

1. a random direction ``b = rands(k, 1) / ||rands(k, 1)||`` (components uniform in [-1, 1]);
2. (before the first iteration) the beetle starts at the searches' switching point;
3. antennae ``X_R = X + d*b/2`` and ``X_L = X - d*b/2``;
4. ``X <- X - delta * b * sign(F(X_R) - F(X_L))``, then ``d <- d_decay*d + d_floor`` and
   ``delta <- delta_decay*delta``;
5. every iterate ``X`` is evaluated and the best one is kept (the antennae are probes only).

Three evaluations per iteration. With the default decays the step falls below one grid cell after
a few dozen iterations and the beetle stops moving (it stalls), whatever budget remains.

``bas-budget`` keeps the antennae/step mechanics but ties the schedule to the budget: the step
falls geometrically from ``delta0`` to the fitness resolution (one cell) over exactly the
iterations the budget allows, the antennae distance is ``antenna_ratio`` times the step, the
antennae are candidates too, and after ``patience`` iterations without a new best the beetle
returns to the best point found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agpipe.planning.optimise.protocol import BudgetedFitness
from agpipe.types import FloatArray

__all__ = ["BAS", "BASParams", "BudgetBAS", "BudgetBASParams"]


def _direction(rng: np.random.Generator, k: int) -> FloatArray:
    # MATLAB's rands(k, 1): uniform in [-1, 1]; eps guards the (measure-zero) zero vector.
    b = rng.uniform(-1.0, 1.0, k)
    return b / (math.sqrt(float(b @ b)) + 1e-300)


def _sign(v: float) -> float:
    return 1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0)


@dataclass(frozen=True)
class BASParams:
    """Faithful BAS settings (box units): ``d_t = d_decay*d_{t-1} + d_floor``,
    ``delta_t = delta_decay*delta_{t-1}``."""

    d0: float = 0.5
    delta0: float = 0.3
    d_decay: float = 0.95
    d_floor: float = 0.01
    delta_decay: float = 0.95


class BAS:
    """The paper's Beetle Antennae Search (Steps 1-5)."""

    name = "bas"

    def __init__(self, params: BASParams | None = None) -> None:
        self.params = params or BASParams()

    def minimize(self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator) -> None:
        p = self.params
        k = fitness.dim
        x = fitness.to_unit(x0)
        d, delta = p.d0, p.delta0
        fitness(fitness.from_unit(x))  # Step 2: the initial point is the first iterate
        while True:
            b = _direction(rng, k)  # Step 1
            f_right = fitness(fitness.from_unit(x + 0.5 * d * b), candidate=False)  # Step 3
            f_left = fitness(fitness.from_unit(x - 0.5 * d * b), candidate=False)
            x = np.clip(x - delta * b * _sign(f_right - f_left), 0.0, 1.0)  # Step 4
            fitness(fitness.from_unit(x))  # Step 5: the wrapper keeps the best iterate
            d = p.d_decay * d + p.d_floor
            delta = p.delta_decay * delta


@dataclass(frozen=True)
class BudgetBASParams:
    """``bas-budget`` settings: initial step (box units), antennae distance / step, patience."""

    delta0: float = 0.3
    antenna_ratio: float = 2.0
    patience: int = 4


class BudgetBAS:
    """BAS with its step schedule spread over the evaluation budget, elitist restarts."""

    name = "bas-budget"

    def __init__(self, params: BudgetBASParams | None = None) -> None:
        self.params = params or BudgetBASParams()

    def minimize(self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator) -> None:
        p = self.params
        k = fitness.dim
        # The end step: the coarsest dimension's resolution, so the last moves are one cell.
        delta_end = min(fitness.unit_resolution, p.delta0)
        iterations = max((fitness.remaining - 1) // 3, 1)
        ratio = (delta_end / p.delta0) ** (1.0 / max(iterations - 1, 1)) if delta_end > 0 else 1.0
        x = fitness.to_unit(x0)
        f_x = fitness(fitness.from_unit(x))
        best_x, best_f = x, f_x
        delta = p.delta0
        stale = 0
        while True:
            b = _direction(rng, k)
            d = p.antenna_ratio * delta
            x_r = np.clip(x + 0.5 * d * b, 0.0, 1.0)
            x_l = np.clip(x - 0.5 * d * b, 0.0, 1.0)
            f_r = fitness(fitness.from_unit(x_r))
            f_l = fitness(fitness.from_unit(x_l))
            x = np.clip(x - delta * b * _sign(f_r - f_l), 0.0, 1.0)
            f_x = fitness(fitness.from_unit(x))
            improved = False
            for cand, f in ((x_r, f_r), (x_l, f_l), (x, f_x)):
                if f < best_f:
                    best_x, best_f, improved = cand, f, True
            stale = 0 if improved else stale + 1
            if stale >= p.patience:
                x, stale = best_x, 0
            delta *= ratio
