"""What every switching-point optimiser is: a :class:`Optimizer` run on a :class:`BudgetedFitness`.

An optimiser minimises a fitness over a box ``lower <= x <= upper`` and may call the fitness at
most ``budget`` times: the wrapper counts the calls and raises :class:`BudgetExhaustedError` on the
first call past the budget, which :func:`run_optimizer` catches. An optimiser that stops early
(converged, schedule finished) is restarted from the best point found with the remaining budget,
so every run uses exactly ``budget`` evaluations and comparisons are at equal cost.

The wrapper also keeps the best point, the best-so-far history, and the time spent inside the
fitness, so the optimiser's own overhead (time outside the fitness) can be measured.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agpipe.types import FloatArray

__all__ = [
    "BudgetExhaustedError",
    "BudgetedFitness",
    "OptimizeResult",
    "Optimizer",
    "run_optimizer",
]

Objective = Callable[[FloatArray], float]
BatchObjective = Callable[[FloatArray], FloatArray]


class BudgetExhaustedError(Exception):
    """Raised by :class:`BudgetedFitness` on the first call past the budget (control flow only)."""


class BudgetedFitness:
    """A fitness with an exact evaluation budget over the box ``[lower, upper]``.

    Points outside the box are clipped into it (and counted in ``out_of_bounds``: a correct
    optimiser leaves it at 0). ``resolution`` is the smallest step that changes the fitness in
    each dimension (one grid cell, say), for optimisers that schedule their steps.
    """

    def __init__(
        self,
        fn: Objective,
        budget: int,
        lower: FloatArray,
        upper: FloatArray,
        *,
        resolution: FloatArray | None = None,
        record: bool = False,
        fn_many: BatchObjective | None = None,
    ) -> None:
        if budget < 1:
            raise ValueError(f"evaluation budget must be at least 1, got {budget}")
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        if lo.shape != hi.shape or lo.ndim != 1 or not np.all(hi >= lo):
            raise ValueError("bounds must be 1-D arrays with upper >= lower")
        self.fn = fn
        self.fn_many = fn_many
        self.budget = budget
        self.lower = lo
        self.upper = hi
        self.resolution = (
            np.asarray(resolution, dtype=np.float64)
            if resolution is not None
            else np.maximum((hi - lo) * 1e-3, 1e-12)
        )
        self._lo = lo.tolist()
        self._hi = hi.tolist()
        self._span = hi - lo
        self.count = 0
        self.out_of_bounds = 0
        self.fitness_time_s = 0.0
        self.best_x: FloatArray | None = None
        self.best_f = math.inf
        self.history: list[float] = []  # best candidate fitness after each evaluation
        self.points: list[FloatArray] | None = [] if record else None  # as asked (unclipped)

    @property
    def dim(self) -> int:
        return int(self.lower.shape[0])

    @property
    def remaining(self) -> int:
        return self.budget - self.count

    @property
    def unit_resolution(self) -> float:
        """The coarsest dimension's ``resolution`` in box units (0 when every dimension is
        flat): the step below which a move changes nothing, where step schedules end."""
        span = self.upper - self.lower
        flat = span <= 0
        res = self.resolution / np.where(flat, 1.0, span)
        return float(np.max(np.where(flat, 0.0, res)))

    def __call__(self, x: FloatArray, candidate: bool = True) -> float:
        """Fitness of ``x``; ``candidate=False`` evaluations (BAS antennae) count towards the
        budget but are never returned as the optimum."""
        if self.count >= self.budget:
            raise BudgetExhaustedError
        self.count += 1
        xa = np.array(x, dtype=np.float64).reshape(-1)
        if self.points is not None:
            self.points.append(xa.copy())  # as asked, so tests can check the bounds
        # Plain-float bounds check: a few array operations here would cost more than a
        # cheap fitness, and this wrapper's time counts as optimiser overhead.
        outside = False
        for i, (v, lo, hi) in enumerate(zip(xa.tolist(), self._lo, self._hi, strict=True)):
            if v < lo or v > hi:
                # A tolerance for scipy's zero-width dimensions (widened by 1e-9: ga.py, sa.py).
                outside = outside or v < lo - 1e-8 or v > hi + 1e-8
                xa[i] = lo if v < lo else hi
        if outside:
            self.out_of_bounds += 1
        t0 = time.perf_counter()
        f = float(self.fn(xa))
        self.fitness_time_s += time.perf_counter() - t0
        if f != f:  # NaN: never a best point
            f = math.inf
        if candidate and f < self.best_f:
            self.best_f = f
            self.best_x = xa
        self.history.append(self.best_f)
        return f

    def many(self, xs: FloatArray) -> FloatArray:
        """Fitness of each row of ``xs`` (shape ``(m, dim)``), in order, within the budget.

        Rows past the budget are not evaluated: the ones that fit are counted and recorded,
        then :class:`BudgetExhaustedError` is raised. Population methods use this to avoid a Python
        round trip per member.
        """
        if self.count >= self.budget:
            raise BudgetExhaustedError
        xa = np.array(xs, dtype=np.float64).reshape(-1, self.dim)
        asked = xa.shape[0]
        take = min(asked, self.remaining)
        xa = xa[:take]
        clipped = np.minimum(np.maximum(xa, self.lower), self.upper)
        self.out_of_bounds += int(np.count_nonzero(np.max(np.abs(clipped - xa), axis=1) > 1e-8))
        if self.points is not None:
            self.points.extend(xa.copy())
        t0 = time.perf_counter()
        if self.fn_many is not None:
            values = np.asarray(self.fn_many(clipped), dtype=np.float64).reshape(-1)
        else:
            values = np.array([float(self.fn(row)) for row in clipped], dtype=np.float64)
        self.fitness_time_s += time.perf_counter() - t0
        values = np.where(np.isnan(values), np.inf, values)
        self.count += take
        i = int(np.argmin(values))
        if values[i] < self.best_f:
            self.best_f = float(values[i])
            self.best_x = clipped[i].copy()
        running = np.minimum.accumulate(values)
        self.history.extend(np.minimum(running, self.history[-1] if self.history else np.inf))
        if take < asked:
            raise BudgetExhaustedError
        return values

    def to_unit(self, x: FloatArray) -> FloatArray:
        """``x`` in box units (0 at ``lower``, 1 at ``upper``; 0 for a flat dimension)."""
        span = self.upper - self.lower
        return np.where(span > 0, (x - self.lower) / np.where(span > 0, span, 1.0), 0.0)

    def from_unit(self, u: FloatArray) -> FloatArray:
        """Box units back to the fitness's coordinates (clipped to the box)."""
        return self.lower + np.minimum(np.maximum(u, 0.0), 1.0) * self._span


class Optimizer(Protocol):
    """A minimiser over the box of a :class:`BudgetedFitness`.

    ``minimize`` calls ``fitness`` until it raises :class:`BudgetExhaustedError` (or returns when
    the method has nothing more to do); randomness comes only from ``rng``, so a seed fixes the
    run.
    """

    @property
    def name(self) -> str: ...

    def minimize(
        self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator
    ) -> None: ...


@dataclass(frozen=True)
class OptimizeResult:
    """Outcome of one budgeted run: the best candidate and where the time went (seconds)."""

    x: FloatArray
    f: float
    evaluations: int
    history: FloatArray
    restarts: int
    time_total_s: float
    time_fitness_s: float
    out_of_bounds: int

    @property
    def overhead_s(self) -> float:
        """Time spent in the optimiser itself, outside fitness evaluations."""
        return max(self.time_total_s - self.time_fitness_s, 0.0)


def run_optimizer(
    optimizer: Optimizer,
    fn: Objective,
    x0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    budget: int,
    seed: int | list[int],
    *,
    resolution: FloatArray | None = None,
    record: bool = False,
    fn_many: BatchObjective | None = None,
) -> tuple[OptimizeResult, BudgetedFitness]:
    """Minimise ``fn`` from ``x0`` with exactly ``budget`` evaluations; returns the result and
    the wrapper (its ``points`` hold every evaluated point when ``record``). ``fn_many``, when
    given, evaluates a batch of points at once (it must agree with ``fn`` row by row)."""
    fitness = BudgetedFitness(
        fn, budget, lower, upper, resolution=resolution, record=record, fn_many=fn_many
    )
    rng = np.random.default_rng(seed)
    start = np.minimum(np.maximum(np.asarray(x0, dtype=np.float64), fitness.lower), fitness.upper)
    restarts = 0
    t0 = time.perf_counter()
    while fitness.remaining > 0:
        before = fitness.count
        try:
            optimizer.minimize(fitness, start, rng)
        except BudgetExhaustedError:
            break
        if fitness.count == before:
            raise RuntimeError(f"optimiser {optimizer.name} returned without evaluating anything")
        restarts += 1
        start = fitness.best_x if fitness.best_x is not None else start
    total = time.perf_counter() - t0
    best_x = fitness.best_x if fitness.best_x is not None else start
    result = OptimizeResult(
        x=best_x,
        f=fitness.best_f,
        evaluations=fitness.count,
        history=np.asarray(fitness.history, dtype=np.float64),
        restarts=restarts,
        time_total_s=total,
        time_fitness_s=fitness.fitness_time_s,
        out_of_bounds=fitness.out_of_bounds,
    )
    return result, fitness
