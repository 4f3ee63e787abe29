"""Planner and switching-point optimiser names: one StrEnum each, used wherever a name is checked.

A ``StrEnum`` member equals its string (``PlannerName.OPTIMAL == "optimal"``), so CSV cells,
CLI options and Parquet columns keep plain strings while the code compares against members.
"""

from __future__ import annotations

from enum import StrEnum

__all__ = ["DEFAULT_PLANNER", "OptimizerName", "PlannerName"]


class PlannerName(StrEnum):
    """The planners of :mod:`agpipe.planning.planners`."""

    HYBRID_ENERGY = "hybrid-energy"  # the default: the paper's shape, energy-aware decisions
    HYBRID = "hybrid"  # the paper's method, reproduced faithfully (agpipe evaluate)
    OPTIMAL = "optimal"  # exact minimum energy on the layered graph (the yardstick)
    GROUND = "ground"  # drive only
    AIR = "air"  # take off at the start, fly, land at the goal

    @property
    def optimises_switches(self) -> bool:
        """Whether the switching-point optimiser runs on this planner's plans (the two
        paper-shaped planners; the others' switching points are already optimal or absent)."""
        return self in (PlannerName.HYBRID, PlannerName.HYBRID_ENERGY)


DEFAULT_PLANNER = PlannerName.HYBRID_ENERGY


class OptimizerName(StrEnum):
    """Switching-point optimisers (:mod:`agpipe.planning.optimise.registry`) and ``none``."""

    NONE = "none"  # keep the searches' own switching points
    BAS = "bas"  # the paper's Beetle Antennae Search
    BAS_BUDGET = "bas-budget"
    PSO = "pso"
    GA = "ga"
    SA = "sa"
    DE = "de"
    GSA = "gsa"
