"""The grid search in pure Python: the fallback for ``_gridsearch.c`` where it was not compiled.

The same function, the same arguments, the same results, the same errors: it is a line-by-line
port of the C kernel (see ``_gridsearch.c`` for the search and its lower bound), down to the binary
heap, whose sift-up and sift-down are written out here rather than taken from :mod:`heapq`. Among
entries of equal key a heap's pop order depends on how it sifts, and that order decides which of
several equal-cost paths is returned and how many nodes are expanded; with the same heap the two
kernels agree exactly, which the tests check. It is about 20 times slower than the C kernel (the
paper's move at 0.1°, 303,917 nodes expanded: 2.5 s of CPU against 0.12 s).

Memory: dictionaries hold a cost and a parent for every node the search reaches, so a search that
stays near the straight line touches little of a large map, as the C kernel does.
"""

from __future__ import annotations

import operator

import numpy as np

__all__ = ["search"]

_MOVES = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))  # the C kernel's order


def _axis_bounds(minima: list[float], g: int, goal_cost: float) -> list[float]:
    """bound[k] = W(goal) + the sum of the axis minima strictly between k and g (bound[g] = W(goal)),
    accumulated in the C kernel's order, so that the sums are the same doubles."""
    n = len(minima)
    bound = [0.0] * n
    bound[g] = goal_cost
    acc = goal_cost
    for k in range(g - 1, -1, -1):
        if k + 1 < g:
            acc += minima[k + 1]
        bound[k] = acc
    acc = goal_cost
    for k in range(g + 1, n):
        if k - 1 > g:
            acc += minima[k - 1]
        bound[k] = acc
    return bound


def search(
    costs: np.ndarray,
    start_row: int,
    start_col: int,
    goal_row: int,
    goal_col: int,
    mode: int,
    heuristic: bool,
    /,
) -> tuple[float, int, bytes] | None:
    """``(cost, nodes_expanded, path)`` with ``path`` the bytes of an int64 array of flat indices, or
    ``None`` when no path joins start and goal. ``mode`` 0 stops when the goal is popped (exact), 1
    when it is discovered (the paper's rule). Raises ``ValueError`` for costs that are not a
    C-contiguous 2-D float64 array or not all finite and non-negative, or a bad ``mode``;
    ``IndexError`` for a start or goal off the array."""
    rows, cols, sr, sc, gr, gc = _checked(costs, start_row, start_col, goal_row, goal_col, mode)
    w = costs.data.cast("B").cast("d")  # flat, Python floats on indexing, no copy of the map
    start, goal = sr * cols + sc, gr * cols + gc
    hrow, hcol = _bounds(costs, gr, gc, w[goal]) if heuristic and mode == 0 else ([0.0] * rows, [0.0] * cols)
    stop_on_discovery = mode == 1
    last_row, last_col = rows - 1, cols - 1
    interior = [(dr * cols + dc, dr, dc) for dr, dc in _MOVES]  # flat offset, row and column steps

    g: dict[int, float] = {start: w[start]}
    parent: dict[int, int] = {}
    closed: set[int] = set()
    expanded = 0
    found = stop_on_discovery and start == goal
    # the binary heap as two parallel arrays, sifted exactly as in C
    keys = [] if found else [w[start] + (0.0 if start == goal else max(hrow[sr], hcol[sc]))]
    nodes = [] if found else [start]
    while keys and not found:
        # pop: the root out, the last entry sifted down from the root (ties go to the left child)
        u = nodes[0]
        last_key, last_node = keys.pop(), nodes.pop()
        n = len(keys)
        if n:
            i = 0
            while True:
                child = 2 * i + 1
                if child >= n:
                    break
                child_key = keys[child]
                if child + 1 < n and keys[child + 1] < child_key:
                    child += 1
                    child_key = keys[child]
                if child_key >= last_key:
                    break
                keys[i] = child_key
                nodes[i] = nodes[child]
                i = child
            keys[i] = last_key
            nodes[i] = last_node
        if u in closed:
            continue  # a stale duplicate
        closed.add(u)
        expanded += 1
        if u == goal and not stop_on_discovery:
            found = True
            break
        ur, uc = divmod(u, cols)
        gu = g[u]
        if 0 < ur < last_row and 0 < uc < last_col:
            moves = interior
        else:
            moves = [m for m in interior if 0 <= ur + m[1] < rows and 0 <= uc + m[2] < cols]
        for offset, dr, dc in moves:
            v = u + offset
            if v in closed:
                continue
            cand = gu + w[v]
            old = g.get(v)
            if old is not None and (stop_on_discovery or cand >= old):
                continue
            g[v] = cand
            parent[v] = u
            if v == goal:
                if stop_on_discovery:
                    found = True
                    break
                key = cand
            else:
                hr, hc = hrow[ur + dr], hcol[uc + dc]
                key = cand + (hr if hr >= hc else hc)
            # push: appended, then sifted up while the parent's key is larger
            i = len(keys)
            keys.append(key)
            nodes.append(v)
            while i > 0:
                up = (i - 1) >> 1
                up_key = keys[up]
                if up_key <= key:
                    break
                keys[i] = up_key
                nodes[i] = nodes[up]
                i = up
            keys[i] = key
            nodes[i] = v
    return None if not found else (g[goal], expanded, _path_bytes(parent, start, goal))


def _bounds(costs: np.ndarray, gr: int, gc: int, goal_cost: float) -> tuple[list[float], list[float]]:
    """The heuristic's lower bounds per row and per column (:func:`_axis_bounds`)."""
    return (
        _axis_bounds(costs.min(axis=1).tolist(), gr, goal_cost),
        _axis_bounds(costs.min(axis=0).tolist(), gc, goal_cost),
    )


def _path_bytes(parent: dict[int, int], start: int, goal: int) -> bytes:
    """The path from ``start`` to ``goal`` by ``parent``, as the bytes of an int64 array."""
    path = [goal]
    while path[-1] != start:
        path.append(parent[path[-1]])
    path.reverse()
    return np.array(path, dtype=np.int64).tobytes()


def _checked(
    costs: np.ndarray, start_row: int, start_col: int, goal_row: int, goal_col: int, mode: int
) -> tuple[int, int, int, int, int, int]:
    """(rows, columns, start and goal row and column) once the arguments are what the C checks they
    are, raising as it does."""
    if (
        not isinstance(costs, np.ndarray)
        or costs.ndim != 2
        or costs.dtype != np.float64
        or not costs.flags.c_contiguous
    ):
        raise ValueError("costs must be a C-contiguous 2-D float64 array")
    rows, cols = costs.shape
    if rows < 1 or cols < 1:
        raise ValueError("costs must not be empty")
    sr, sc, gr, gc = (operator.index(k) for k in (start_row, start_col, goal_row, goal_col))
    if not (0 <= sr < rows and 0 <= sc < cols and 0 <= gr < rows and 0 <= gc < cols):
        raise IndexError("start or goal lies outside the cost array")
    if mode not in (0, 1):
        raise ValueError("mode must be 0 (exact) or 1 (paper)")
    valid = np.isfinite(costs) & (costs >= 0.0)
    if not valid.all():
        bad = int(np.argmin(valid.ravel()))  # the first bad node in row-major order, as in C
        raise ValueError(f"costs must be finite and non-negative; node ({bad // cols}, {bad % cols}) is not")
    return rows, cols, sr, sc, gr, gc
