"""The label-setting planners, ``exact`` and ``paper``, on the compiled kernel ``_gridsearch``.

``exact`` is A* with a consistent lower bound (per-row and per-column minima of W; see the C
source) and stops when the goal is popped: the true minimum of ΣW. ``paper`` follows the paper's
flow chart and stops when the goal enters the open list. With node costs the two find the same
minimum: the first time a node is discovered it is from its cheapest settled neighbour, so its
cost is already final. They differ in the nodes they expand and, among equal-cost paths, in which
one they return.
"""

from __future__ import annotations

import numpy as np

import host.planning._gridsearch as _gridsearch
from host.errors import NoPathError

__all__ = ["search"]

Index = tuple[int, int]


def search(
    costs: np.ndarray, start: Index, goal: Index, *, stop_on_discovery: bool = False, heuristic: bool = True
) -> tuple[np.ndarray, float, int]:
    """Minimum-ΣW path on the 8-connected grid of ``costs`` (finite, non-negative float64).

    Returns ``(path, cost, nodes_expanded)`` with ``path`` an ``(n, 2)`` int64 array of indices.
    ``stop_on_discovery`` selects the paper's stopping rule (which also disables the heuristic).
    Raises ``ValueError`` for a negative or non-finite cost, ``IndexError`` for a point off the array.
    """
    costs = np.ascontiguousarray(costs, dtype=np.float64)
    found = _gridsearch.search(
        costs,
        start[0],
        start[1],
        goal[0],
        goal[1],
        1 if stop_on_discovery else 0,
        heuristic and not stop_on_discovery,
    )
    if found is None:
        raise NoPathError("no path joins start and goal")
    cost, expanded, raw = found
    flat = np.frombuffer(raw, dtype=np.int64)
    path = np.stack(np.divmod(flat, costs.shape[1]), axis=1)
    return path, cost, expanded
