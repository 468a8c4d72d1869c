"""The ``equal-time`` planner: the minimum-ΣW path with exactly as many moves as the straight one.

With K = max(|Δθ1|, |Δθ2|) moves (the Chebyshev distance, in grid steps), every move must advance
the dominant axis by one step; only the other axis is free, by −1, 0 or +1 per move. The minimum
is therefore a dynamic programme over K layers (one per step of the dominant axis), each a vector
over the free axis: O(K × width), vectorised per layer. At 1° from (0°, 0°) to (90°, 0°) this is
Fig. 8a's path, up the diagonal to (45°, 45°) and back down.
"""

from __future__ import annotations

import numpy as np

__all__ = ["equal_time"]

Index = tuple[int, int]


def equal_time(costs: np.ndarray, start: Index, goal: Index) -> tuple[np.ndarray, float, int]:
    """Returns ``(path, cost, states_evaluated)``; ``path`` is ``(K + 1, 2)`` int64 indices."""
    costs = np.asarray(costs, dtype=np.float64)
    transpose = abs(goal[1] - start[1]) > abs(goal[0] - start[0])
    if transpose:  # make rows the dominant axis
        costs = costs.T
        start, goal = (start[1], start[0]), (goal[1], goal[0])
    (r0, c0), (r1, c1) = start, goal
    steps = abs(r1 - r0)
    direction = 1 if r1 >= r0 else -1
    rows = r0 + direction * np.arange(steps + 1)
    width = costs.shape[1]

    best = np.full(width, np.inf)
    best[c0] = costs[r0, c0]
    # choice[k, c]: the free-axis move (0, +1 or −1 in column) that reached column c at layer k+1.
    choice = np.empty((steps, width), dtype=np.int8)
    shifts = np.array([0, 1, -1], dtype=np.int8)  # candidates: straight, from c−1, from c+1
    candidates = np.empty((3, width))
    evaluated = 1
    for k in range(1, steps + 1):
        candidates[0] = best
        candidates[1, 0], candidates[1, 1:] = np.inf, best[:-1]
        candidates[2, -1], candidates[2, :-1] = np.inf, best[1:]
        pick = np.argmin(candidates, axis=0)
        best = np.take_along_axis(candidates, pick[None, :], axis=0)[0] + costs[rows[k]]
        choice[k - 1] = shifts[pick]
        evaluated += int(np.count_nonzero(np.isfinite(best)))

    cols = np.empty(steps + 1, dtype=np.int64)
    cols[steps] = c1
    for k in range(steps, 0, -1):
        cols[k - 1] = cols[k] - choice[k - 1, cols[k]]
    path = np.stack([rows.astype(np.int64), cols], axis=1)
    if transpose:
        path = path[:, ::-1].copy()
    return path, float(best[c1]), evaluated
