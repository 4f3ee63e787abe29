"""The optimisers on known functions: BAS's steps, exact budgets, bounds, seeds."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from agpipe.config import OptimiserParams
from agpipe.errors import PlanningError
from agpipe.planning.optimise import (
    BAS,
    OPTIMIZERS,
    BASParams,
    BudgetedFitness,
    BudgetExhaustedError,
    make_optimizer,
    run_optimizer,
)
from agpipe.types import FloatArray

LOWER = np.array([-2.0, -1.0, 0.0])
UPPER = np.array([2.0, 3.0, 9.0])
CENTRE = np.array([0.7, 1.9, 4.0])
X0 = np.array([-1.9, -0.9, 8.5])


def bowl(x: FloatArray) -> float:
    # Scaled per dimension so that the box is a unit cube for the bowl.
    u = (x - CENTRE) / (UPPER - LOWER)
    return float(u @ u)


def test_bas_moves_towards_lower_fitness_on_a_bowl_and_stays_inside_the_bounds() -> None:
    for seed in range(5):
        result, fitness = run_optimizer(BAS(), bowl, X0, LOWER, UPPER, 300, seed, record=True)
        points = np.array(fitness.points)
        assert result.out_of_bounds == 0
        assert np.all(points >= LOWER - 1e-12) and np.all(points <= UPPER + 1e-12)
        # Iterates are every third evaluation after the first (antennae in between).
        iterates = points[0::3]
        f_iter = np.array([bowl(x) for x in iterates])
        assert f_iter[0] == pytest.approx(bowl(X0))
        assert result.f < 0.02 * bowl(X0)
        assert f_iter[-20:].mean() < 0.1 * f_iter[:5].mean()
        np.testing.assert_allclose(result.x, iterates[np.argmin(f_iter)])
        assert np.all(np.diff(result.history) <= 0.0)


def test_a_bas_step_never_goes_uphill_on_a_linear_function() -> None:
    """Step 4: X - delta*b*sign(F(X_R) - F(X_L)) always lowers a linear fitness."""
    w = np.array([0.3, -1.0, 0.5])

    def linear(x: FloatArray) -> float:
        return float(w @ x)

    lower, upper = np.full(3, -100.0), np.full(3, 100.0)
    # delta0 = 0.01 box: the whole walk (at most 0.2 box) never reaches a wall and gets clipped.
    bas = BAS(BASParams(delta0=0.01))
    _, fitness = run_optimizer(bas, linear, np.zeros(3), lower, upper, 91, 4, record=True)
    values = [linear(x) for x in np.array(fitness.points)[0::3]]
    assert all(b < a for a, b in itertools.pairwise(values))


def test_faithful_bas_stalls_once_its_step_has_decayed() -> None:
    """The paper's decays shrink delta below 1e-3 of the box after ~135 iterations: with a large
    budget the beetle stops moving whatever budget is left."""
    _, fitness = run_optimizer(BAS(), bowl, X0, LOWER, UPPER, 1000, 1, record=True)
    iterates = np.array(fitness.points)[0::3]
    late = (iterates[-100:] - LOWER) / (UPPER - LOWER)
    assert np.ptp(late, axis=0).max() < 1e-3


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
@pytest.mark.parametrize("budget", [1, 2, 7, 58, 200])
def test_every_optimiser_uses_exactly_the_budget(name: str, budget: int) -> None:
    calls = [0]

    def counted(x: FloatArray) -> float:
        calls[0] += 1
        return bowl(x)

    def counted_many(xs: FloatArray) -> FloatArray:
        calls[0] += len(xs)
        return np.array([bowl(x) for x in xs])

    for many in (None, counted_many):
        calls[0] = 0
        result, _ = run_optimizer(
            make_optimizer(name), counted, X0, LOWER, UPPER, budget, 3, fn_many=many
        )
        assert calls[0] == budget
        assert result.evaluations == budget == len(result.history)
        assert result.out_of_bounds == 0
        assert result.f <= bowl(X0) or name == "bas"  # BAS may spend 1 evaluation on X0 only
        assert math.isfinite(result.f)


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_a_seed_fixes_the_run_and_the_best_is_the_least_value_seen(name: str) -> None:
    runs = [
        run_optimizer(make_optimizer(name), bowl, X0, LOWER, UPPER, 120, seed, record=True)
        for seed in (11, 11, 12)
    ]
    a, b, c = (np.array(f.points) for _, f in runs)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)
    for result, fitness in runs:
        assert fitness.points is not None
        values = [bowl(x) for x in fitness.points]
        assert result.f == pytest.approx(min(values)) or name == "bas"
        assert result.f <= bowl(X0) + 1e-12


def test_every_optimiser_improves_on_a_bowl_at_200_evaluations() -> None:
    for name in OPTIMIZERS:
        result, _ = run_optimizer(make_optimizer(name), bowl, X0, LOWER, UPPER, 200, 0)
        assert result.f < 0.2 * bowl(X0), name


def test_the_budget_wrapper_raises_past_the_budget_and_clips_into_the_box() -> None:
    fitness = BudgetedFitness(bowl, 3, LOWER, UPPER, record=True)
    fitness(np.array([5.0, 0.0, 1.0]))
    assert fitness.out_of_bounds == 1
    assert fitness.points is not None and fitness.points[0][0] == 5.0  # recorded as asked
    assert fitness.best_x is not None and fitness.best_x[0] == 2.0  # evaluated clipped
    with pytest.raises(BudgetExhaustedError):
        fitness.many(np.array([X0, X0, X0]))  # only two rows fit: evaluated, then the stop
    assert fitness.count == 3 and len(fitness.points) == 3
    with pytest.raises(BudgetExhaustedError):
        fitness(X0)
    with pytest.raises(ValueError, match="at least 1"):
        BudgetedFitness(bowl, 0, LOWER, UPPER)


def test_an_antenna_is_never_returned_as_the_faithful_optimum() -> None:
    seen: list[tuple[FloatArray, bool]] = []

    class Spy(BudgetedFitness):
        def __call__(self, x: FloatArray, candidate: bool = True) -> float:
            seen.append((np.array(x), candidate))
            return super().__call__(x, candidate)

    fitness = Spy(bowl, 40, LOWER, UPPER)
    with pytest.raises(BudgetExhaustedError):
        BAS().minimize(fitness, X0, np.random.default_rng(0))
    candidates = [x for x, c in seen if c]
    assert [c for _, c in seen[:4]] == [True, False, False, True]
    assert fitness.best_x is not None
    assert any(np.array_equal(fitness.best_x, x) for x in candidates)


def test_unknown_optimiser_is_a_planning_error() -> None:
    with pytest.raises(PlanningError, match="unknown optimiser 'nelder'"):
        make_optimizer("nelder")
    bas = make_optimizer("bas", OptimiserParams(bas_delta0=0.05))
    assert isinstance(bas, BAS) and bas.params.delta0 == 0.05
