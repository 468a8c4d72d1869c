"""The label-setting planners, ``exact`` and ``paper``, on the grid-search kernel.

``exact`` is A* with a consistent lower bound (per-row and per-column minima of W; see the C
source) and stops when the goal is popped: the true minimum of ΣW. ``paper`` follows the paper's
flow chart and stops when the goal enters the open list. With node costs the two find the same
minimum: the first time a node is discovered it is from its cheapest settled neighbour, so its
cost is already final. They differ in the nodes they expand and, among equal-cost paths, in which
one they return.

The kernel is compiled (``_gridsearch.c``) where the package was built with its extensions, and
otherwise the pure-Python port ``_gridsearch_py``, which returns the same results about 20 times
more slowly. :data:`KERNEL` says which is in use (``"compiled"`` or ``"python"``); the environment
variable ``ARMSIM_NO_EXTENSIONS=1`` selects the Python kernel even where the compiled one is
installed (at install time it skips building it).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Literal

import numpy as np

import host.planning._gridsearch_py as _gridsearch_py
from host.errors import NoPathError

__all__ = ["KERNEL", "Kernel", "search"]

log = logging.getLogger(__name__)

Index = tuple[int, int]
Kernel = Literal["compiled", "python"]
KernelFunction = Callable[[np.ndarray, int, int, int, int, int, bool], tuple[float, int, bytes] | None]


def _compiled() -> KernelFunction | None:
    try:
        import host.planning._gridsearch as _gridsearch
    except ImportError:
        return None
    return _gridsearch.search


_SWITCHED_OFF = os.environ.get("ARMSIM_NO_EXTENSIONS", "") not in ("", "0")
_COMPILED = None if _SWITCHED_OFF else _compiled()
KERNEL: Kernel = "python" if _COMPILED is None else "compiled"
_warned = False


def _kernel(kernel: Kernel | None) -> KernelFunction:
    global _warned
    chosen = KERNEL if kernel is None else kernel
    if chosen == "compiled":
        if _COMPILED is None:
            raise ValueError("the compiled grid-search kernel is not installed (see host.planning.KERNEL)")
        return _COMPILED
    if chosen != "python":
        raise ValueError(f"unknown kernel {kernel!r}; choose 'compiled' or 'python'")
    if kernel is None and not _warned:
        _warned = True
        why = "ARMSIM_NO_EXTENSIONS is set" if _SWITCHED_OFF else "no compiled search kernel is installed"
        log.warning(f"{why}: the planner searches in pure Python, about 20 times slower")
    return _gridsearch_py.search


def search(
    costs: np.ndarray,
    start: Index,
    goal: Index,
    *,
    stop_on_discovery: bool = False,
    heuristic: bool = True,
    kernel: Kernel | None = None,
) -> tuple[np.ndarray, float, int]:
    """Minimum-ΣW path on the 8-connected grid of ``costs`` (finite, non-negative float64).

    Returns ``(path, cost, nodes_expanded)`` with ``path`` an ``(n, 2)`` int64 array of indices.
    ``stop_on_discovery`` selects the paper's stopping rule (which also disables the heuristic).
    ``kernel`` picks one (default: :data:`KERNEL`); both return the same results.
    Raises ``ValueError`` for a negative or non-finite cost or an unavailable kernel, ``IndexError``
    for a point off the array, :class:`NoPathError` when no path joins them.
    """
    costs = np.ascontiguousarray(costs, dtype=np.float64)
    found = _kernel(kernel)(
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
