"""Every method between every two of the grid's corner and edge-midpoint poses (θ1 ∈ {0, 90, 180}°,
θ2 ∈ {−180, 0, 180}°: 72 ordered moves), on the in-process rig: each must stream completely and
be followed within its tracking bound.

    python bench/workspace_moves.py

Prints one line per move that fails and a summary; exit status 1 if any failed. (CI runs 18 of these
moves: tests/test_workspace_moves.py.)
"""

from __future__ import annotations

import itertools
import sys
import time

from host.devices import VirtualController
from host.experiment import Experiment, plan_comparison
from host.grid import Grid
from host.planning import METHODS
from protocol.robot import load_robot


def main() -> int:
    robot = load_robot()
    grid = Grid.for_robot(robot, "1")
    poses = [(a, b) for a in (0, 90, 180) for b in (-180, 0, 180)]
    began = time.perf_counter()
    failures, runs, worst = [], 0, 0.0
    for start, goal in itertools.permutations(poses, 2):
        try:
            experiment = Experiment(
                plan_comparison(robot, grid, grid.index_of(start), grid.index_of(goal), list(METHODS))
            )
            with VirtualController(robot) as controller:
                comparison = experiment.run(controller)
        except Exception as exc:  # a failure of this move is what is being counted
            failures.append(f"{start} → {goal}: {exc}")
            continue
        for s in comparison.summaries:
            runs += 1
            worst = max(worst, s.max_tracking_error_rad / s.tracking_bound_rad)
            if s.tracking_ok is not True or s.applied != s.setpoints:
                failures.append(
                    f"{start} → {goal} {s.method}: error {s.max_tracking_error_rad:.4f} rad, bound "
                    f"{s.tracking_bound_rad:.4f} rad, applied {s.applied}/{s.setpoints}"
                )
    print("\n".join(failures))
    print(
        f"{runs} motions ({', '.join(METHODS)}) on 72 moves in {time.perf_counter() - began:.0f} s: "
        f"{len(failures)} failed; the largest tracking error was {worst:.0%} of its bound"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
