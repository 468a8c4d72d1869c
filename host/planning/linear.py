"""The ``linear`` planner: the conventional straight joint path, the baseline the paper compares to.

Both joints move together from start to goal; on the grid that is K = max(|Δθ1|, |Δθ2|) moves, node
k at start + round(k·Δ/K) (halves rounded away from the start), so every move is one of the eight
neighbour moves.
"""

from __future__ import annotations

import numpy as np

__all__ = ["linear"]

Index = tuple[int, int]


def linear(costs: np.ndarray, start: Index, goal: Index) -> tuple[np.ndarray, float, int]:
    """Returns ``(path, cost, nodes)`` for the straight path; ``cost`` is ΣW over its nodes."""
    delta = np.array(goal, dtype=np.int64) - np.array(start, dtype=np.int64)
    steps = int(np.max(np.abs(delta)))
    k = np.arange(steps + 1, dtype=np.int64)[:, None]
    if steps == 0:
        offsets = np.zeros((1, 2), dtype=np.int64)
    else:  # round(k·|Δ|/K) exactly, in integers
        offsets = np.sign(delta) * ((2 * k * np.abs(delta) + steps) // (2 * steps))
    path = np.array(start, dtype=np.int64) + offsets
    return path, float(np.asarray(costs, dtype=np.float64)[path[:, 0], path[:, 1]].sum()), steps + 1
