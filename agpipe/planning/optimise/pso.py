"""Particle swarm optimisation (global-best PSO with Clerc's constriction coefficients).

Positions live in box units; particle 0 starts at the initial point, the others uniformly in the
box. Velocities are clamped to ``v_max`` (box units per iteration); a particle that hits a wall
stops there (its velocity component is zeroed). The swarm is evaluated as one batch per
iteration (synchronous PSO); when the budget ends inside a sweep, the members evaluated count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agpipe.planning.optimise.protocol import BudgetedFitness
from agpipe.types import FloatArray

__all__ = ["PSO", "PSOParams"]


@dataclass(frozen=True)
class PSOParams:
    """Swarm size, inertia and acceleration coefficients (Clerc & Kennedy 2002), speed limit."""

    swarm_size: int = 10
    inertia: float = 0.7298
    c_personal: float = 1.49618
    c_social: float = 1.49618
    v_max: float = 0.2


class PSO:
    name = "pso"

    def __init__(self, params: PSOParams | None = None) -> None:
        self.params = params or PSOParams()

    def minimize(self, fitness: BudgetedFitness, x0: FloatArray, rng: np.random.Generator) -> None:
        p = self.params
        k = fitness.dim
        n = p.swarm_size
        pos = rng.uniform(0.0, 1.0, (n, k))
        pos[0] = fitness.to_unit(x0)
        vel = rng.uniform(-p.v_max, p.v_max, (n, k))
        pbest = pos.copy()
        pbest_f = fitness.many(fitness.from_unit(pos))
        g = int(np.argmin(pbest_f))
        while True:
            r1 = rng.uniform(0.0, 1.0, (n, k))
            r2 = rng.uniform(0.0, 1.0, (n, k))
            vel = np.clip(
                p.inertia * vel
                + p.c_personal * r1 * (pbest - pos)
                + p.c_social * r2 * (pbest[g] - pos),
                -p.v_max,
                p.v_max,
            )
            pos = pos + vel
            wall = (pos < 0.0) | (pos > 1.0)
            vel[wall] = 0.0  # a particle that hits a wall stops there
            pos = np.clip(pos, 0.0, 1.0)
            f = fitness.many(fitness.from_unit(pos))
            better = f < pbest_f
            pbest[better] = pos[better]
            pbest_f[better] = f[better]
            g = int(np.argmin(pbest_f))
