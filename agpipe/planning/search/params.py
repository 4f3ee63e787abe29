"""The search kernels' constants: parameter-vector slots, heuristic kinds and status codes.

Plain integers with no numba behind them, so the modules that build the parameter vectors or
read a search's status (:mod:`agpipe.planning.graph`, the planners) import them without loading
the compiled kernels; the kernels read them as module globals (numba freezes them in).
"""

from __future__ import annotations

__all__ = [
    "F_ALLOW_DRIVE",
    "F_CLEARANCE",
    "F_CLIMB",
    "F_C_ESCAPE",
    "F_C_LANDING",
    "F_DOWN",
    "F_DZ",
    "F_EPSILON",
    "F_H2D_TAKEOFF",
    "F_HMODE",
    "F_H_SCALE",
    "F_LAND_MIN",
    "F_LEAST_EDGE",
    "F_NODE_W",
    "F_PER_M",
    "F_SIZE",
    "F_SOC_REF_J",
    "F_STEP",
    "F_TRANSFORM",
    "F_UP",
    "GROUND_BUDGET",
    "GROUND_GOAL",
    "GROUND_OPEN_EMPTY",
    "GROUND_TAKEOFF",
    "GROUND_TARGETS",
    "G_CELL",
    "G_COS_TURN",
    "G_HKIND",
    "G_H_SCALE",
    "G_LEAST_EDGE",
    "G_SIZE",
    "G_THRESHOLD",
    "HMODE_ADMISSIBLE",
    "HMODE_TRAP",
    "H_CHEBYSHEV",
    "H_MANHATTAN",
    "H_OCTILE",
    "H_ZERO",
    "LAYER_BUDGET",
    "LAYER_FOUND",
    "LAYER_NONE",
    "LAYER_TARGETS",
]

# Grid distance kinds of the heuristics (horizontal, in cells).
H_OCTILE = 0
H_MANHATTAN = 1
H_CHEBYSHEV = 2
H_ZERO = 3

# Ground parameter vector (the edge energies themselves come from the drive-edge table).
G_H_SCALE = 0  # heuristic J per metre
G_HKIND = 1  # H_OCTILE | H_MANHATTAN | H_CHEBYSHEV | H_ZERO
G_THRESHOLD = 2  # take-off decision threshold (0 disables)
G_CELL = 3  # cell size in metres
G_COS_TURN = 4  # cos(max turn); -1 disables the turn check
G_LEAST_EDGE = 5  # J: no edge costs less (> 0: the bucket queue where exact; 0: the heap)
G_SIZE = 6

# Flight parameter vector (layered search). F_STEP, F_PER_M, F_UP and F_DOWN are the flight
# mode's four coefficients of the affine edge energy (agpipe.energy.model.EdgeCoefficients).
F_PER_M = 0  # J per metre of 3D flight
F_UP = 1  # J per metre climbed in flight
F_CLEARANCE = 2  # metres above the flight base for level 0
F_DZ = 3  # metres between levels
F_TRANSFORM = 4  # J per take-off or landing
F_H_SCALE = 5  # heuristic J per metre
F_HMODE = 6  # HMODE_ADMISSIBLE | HMODE_TRAP
F_C_ESCAPE = 7  # metres
F_C_LANDING = 8  # metres
F_EPSILON = 9  # metres
F_SOC_REF_J = 10  # flight energy that forces the landing stage (inf disables)
F_ALLOW_DRIVE = 11  # 1: ground edges allowed
F_H2D_TAKEOFF = 12  # H2D at the take-off node (trap mode progress guard), metres
F_NODE_W = 13  # weight of mean flight-node cost x 3D length (benchmarks)
F_CLIMB = 14  # admissible J per metre the goal is above a node (least climb cost of any edge)
F_LAND_MIN = 15  # admissible J still due from a flight node: the least landing edge
F_STEP = 16  # J per flight edge
F_DOWN = 17  # J per metre descended in flight (<= 0: a credit)
F_LEAST_EDGE = 18  # J: no flight edge costs less (> 0: a Dijkstra runs on the bucket queue)
F_SIZE = 19

HMODE_ADMISSIBLE = 0
HMODE_TRAP = 1

# Ground loop status (agpipe.planning.search.ground.drive_search_ws).
GROUND_GOAL = 0  # the goal was settled
GROUND_TAKEOFF = 1  # the take-off decision counter passed its threshold
GROUND_OPEN_EMPTY = 2  # the open list ran empty
GROUND_BUDGET = 3  # more than max_expansions nodes settled
GROUND_TARGETS = 4  # every target was settled

# Layered loop status (agpipe.planning.search.layered.layered_search_ws).
LAYER_FOUND = 0
LAYER_NONE = 1
LAYER_BUDGET = 2
LAYER_TARGETS = 3
