"""Moves off the paper's beaten path: between the grid's corner and edge-midpoint poses
(θ1 ∈ {0, 90, 180}°, θ2 ∈ {−180, 0, 180}°), every method runs on the rig and the arm follows every
motion within its tracking bound. Moves to a joint limit were refused once (π on the 1 µrad wire is
above a limit computed from π itself); exact paths along the grid's edge too.

CI runs a cycle through the nine poses, forwards and backwards (every pose a start and a goal of
both kinds of neighbour); ``python bench/workspace_moves.py`` runs all 72 ordered pairs.
"""

from __future__ import annotations

import pytest

from host.devices import VirtualController
from host.experiment import Experiment, plan_comparison
from host.grid import Grid
from host.planning import METHODS
from protocol.robot import Robot

POSES = [(a, b) for a in (0, 90, 180) for b in (-180, 0, 180)]
CYCLE = [(POSES[k], POSES[(k + 4) % 9]) for k in range(9)]  # a step of 4 visits all nine
MOVES = CYCLE + [(goal, start) for start, goal in CYCLE]


@pytest.mark.parametrize(("start", "goal"), MOVES, ids=[f"{s}->{g}" for s, g in MOVES])
def test_every_method_follows_between_limit_poses(
    robot: Robot, grid_1deg: Grid, start: tuple[int, int], goal: tuple[int, int]
) -> None:
    experiment = Experiment(
        plan_comparison(
            robot,
            grid_1deg,
            grid_1deg.index_of(start, "start"),
            grid_1deg.index_of(goal, "goal"),
            list(METHODS),
            acceleration_limit=20.0,
        )
    )
    with VirtualController(robot) as controller:
        comparison = experiment.run(controller)
    for s in comparison.summaries:
        assert s.applied == s.setpoints > 0, s.method
        assert s.tracking_ok is True, (s.method, s.max_tracking_error_rad, s.tracking_bound_rad)
