"""What every planner returns: the path and the figures that describe it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from host.grid import Grid

__all__ = ["PlanResult"]


@dataclass(frozen=True, slots=True, eq=False)
class PlanResult:
    """A planned grid path and its figures.

    ``path`` is an ``(n, 2)`` int64 array of grid indices (row = θ1, column = θ2) from start to goal;
    ``cost`` is ΣW over every node of it, start and goal included (N²·m²); ``intermediate_cost`` is
    eq. 11's E, the same sum without start and goal; ``duration_s`` is the time the path takes when
    every move, axial or diagonal, runs at the joint velocity limit; ``nodes_expanded`` counts the
    search states the method settled; ``plan_ms`` is the planning time.
    """

    method: str
    grid: Grid
    path: np.ndarray
    cost: float
    intermediate_cost: float
    duration_s: float
    nodes_expanded: int
    plan_ms: float

    @property
    def moves(self) -> int:
        return len(self.path) - 1

    @property
    def path_deg(self) -> np.ndarray:
        """The path in degrees, shape ``(n, 2)``: columns θ1, θ2."""
        return self.grid.degrees_of(self.path)

    def peak_deg(self) -> tuple[float, float]:
        """The node of the path farthest from the straight line θ2 = const, i.e. with max |θ2 − θ2(start)|."""
        deg = self.path_deg
        k = int(np.argmax(np.abs(deg[:, 1] - deg[0, 1])))
        return float(deg[k, 0]), float(deg[k, 1])

    def to_json(self) -> dict[str, Any]:
        """The result as plain JSON types (the ``armhost plan --json`` object)."""
        deg = self.path_deg
        return {
            "method": self.method,
            "step_deg": self.grid.step_deg,
            "start_deg": [float(v) for v in deg[0]],
            "goal_deg": [float(v) for v in deg[-1]],
            "moves": self.moves,
            "cost": self.cost,
            "intermediate_cost": self.intermediate_cost,
            "duration_s": self.duration_s,
            "nodes_expanded": self.nodes_expanded,
            "plan_ms": self.plan_ms,
            "peak_deg": list(self.peak_deg()),
            "path_deg": deg.tolist(),
        }
