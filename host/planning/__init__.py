"""Planners on the 8-connected (θ1, θ2) grid, where a diagonal move takes as long as an axial one.

Methods (``METHODS``): ``exact`` (minimum ΣW, start and goal included), ``paper`` (the paper's flow
chart literally), ``equal-time`` (minimum ΣW among paths with as many moves as the straight one)
and ``linear`` (the straight joint path). :func:`plan` runs one and returns a :class:`PlanResult`.
``KERNEL`` says whether the grid search runs compiled or in pure Python (see :mod:`host.planning.search`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from host.errors import GridError
from host.grid import Grid
from host.planning.equal_time import equal_time
from host.planning.linear import linear
from host.planning.result import PlanResult
from host.planning.search import KERNEL, search

__all__ = ["KERNEL", "METHODS", "PlanResult", "plan"]

Index = tuple[int, int]
Planner = Callable[[np.ndarray, Index, Index], tuple[np.ndarray, float, int]]


def _exact(costs: np.ndarray, start: Index, goal: Index) -> tuple[np.ndarray, float, int]:
    return search(costs, start, goal)


def _paper(costs: np.ndarray, start: Index, goal: Index) -> tuple[np.ndarray, float, int]:
    return search(costs, start, goal, stop_on_discovery=True)


METHODS: dict[str, Planner] = {
    "exact": _exact,
    "paper": _paper,
    "equal-time": equal_time,
    "linear": linear,
}


def plan(
    costs: np.ndarray,
    grid: Grid,
    start: Index,
    goal: Index,
    method: str = "exact",
    *,
    velocity_limit_rad_s: float,
    clock: Callable[[], float] = time.perf_counter,
) -> PlanResult:
    """Plan from ``start`` to ``goal`` (grid indices) on ``costs`` (shape ``grid.shape``).

    Raises ``ValueError`` for an unknown method, a cost map of the wrong shape or with negative or
    non-finite values, and :class:`GridError` for a point outside the grid.
    """
    try:
        planner = METHODS[method]
    except KeyError:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}") from None
    if costs.shape != grid.shape:
        raise ValueError(f"cost map has shape {costs.shape}, the grid {grid.shape}")
    for name, (i, j) in (("start", start), ("goal", goal)):
        if not (0 <= i < grid.shape[0] and 0 <= j < grid.shape[1]):
            raise GridError(f"{name}: index ({i}, {j}) is outside the grid {grid.shape}")
    checked_in_kernel = planner is _exact or planner is _paper
    if not checked_in_kernel and (not np.all(np.isfinite(costs)) or np.any(costs < 0)):
        raise ValueError("costs must be finite and non-negative")
    began = clock()
    path, cost, expanded = planner(costs, start, goal)
    plan_ms = (clock() - began) * 1e3
    inner = path[1:-1]
    return PlanResult(
        method=method,
        grid=grid,
        path=path,
        cost=cost,
        intermediate_cost=float(costs[inner[:, 0], inner[:, 1]].sum()),
        duration_s=(len(path) - 1) * grid.step_rad / velocity_limit_rad_s,
        nodes_expanded=expanded,
        plan_ms=plan_ms,
    )
