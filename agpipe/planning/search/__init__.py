"""agpipe.planning.search: the search kernels every planner and cost field runs (numba).

* :mod:`.ground`: the ground loop (8-connected A* or Dijkstra on a drive-edge table, forward or
  reverse, with the paper's take-off decision counter and the turn limit);
* :mod:`.layered`: the layered loop (the ground grid plus the flight levels, with take-off and
  landing edges; forward or reverse, targets, a source cost; admissible or trap-escape
  heuristic);
* :mod:`.fields`: cost fields (one start, many cells) run by those two loops;
* :mod:`.edges`: the drive-edge table; :mod:`.heap`: the priority queue; :mod:`.neighbours`:
  the one neighbour order;
* :mod:`.calls`: the planners' calls of the loops; :mod:`.compiled`: the lazy handles that load
  numba on a process's first search.

Importing this package loads nothing: its modules are imported by name (numba loads with them).
"""

__all__: list[str] = []
