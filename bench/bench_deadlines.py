"""The saving as the deadline grows, against both straight lines, measured on the rig.

Each move and deadline is one ``armhost run --compare linear --deadline D`` (the same
:class:`host.experiment.Experiment` on the in-process virtual controller): the default motion,
the paper's straight line (at the velocity limit, then holding at the goal) and, where the deadline
is later than that line needs, the straight line slowed uniformly to arrive at the deadline. Prints
one Markdown row per run, the supply energies the power analyzer measured::

    .venv/bin/python bench/bench_deadlines.py
"""

from __future__ import annotations

from host.baselines import LINEAR, SLOWED
from host.devices import VirtualController
from host.experiment import Experiment, plan_comparison
from host.grid import Grid
from host.optimal import OPTIMAL
from protocol.robot import load_robot

CURVES = [
    ((0.0, 0.0), (90.0, 0.0), "the paper's", (None, 1.25, 1.5, 2.0, 3.0)),
    ((90.0, 0.0), (0.0, 0.0), "lowering", (None, 1.25, 1.5, 2.0, 3.0)),
    ((20.0, -120.0), (160.0, 30.0), "issue 19's", (None, 2.264)),
]


def main() -> None:
    robot = load_robot()
    grid = Grid.for_robot(robot)
    print(
        "| move | deadline (s) | window (s) | optimal arrives | optimal (J) | linear (J) | linear-slowed (J) "
        "| saving against the cheaper line | against the other | prediction, worst |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for start, goal, name, deadlines in CURVES:
        for deadline in deadlines:
            experiment = Experiment(plan_comparison(
                robot, grid, grid.index_of(start), grid.index_of(goal), [OPTIMAL, LINEAR], deadline_s=deadline
            ))  # fmt: skip
            comparison = experiment.run(VirtualController(robot))
            by = {s.method: s for s in comparison.summaries}
            best, line = by[OPTIMAL], comparison.baseline
            other = SLOWED if line == LINEAR else LINEAR
            against = comparison.saving_pct(baseline=other)
            slowed = f"{by[SLOWED].energy_j:.4f}" if SLOWED in by else "—"
            worst = max(
                abs(p.supply_j / s.energy_j - 1) * 100
                for s, p in zip(comparison.summaries, comparison.predicted, strict=True)
            )
            saving = comparison.saving_pct()
            assert saving is not None
            print(
                f"| ({start[0]:g}°,{start[1]:g}°) → ({goal[0]:g}°,{goal[1]:g}°), {name} "
                f"| {comparison.deadline_s:.3f}{' (default)' if deadline is None else ''} "
                f"| {comparison.window_s:.2f} | {best.duration_s:.3f} s | {best.energy_j:.4f} "
                f"| {by[LINEAR].energy_j:.4f} | {slowed} | {saving:.1f}% ({line}) "
                f"| {'—' if against is None else f'{against:.1f}% ({other})'} | {worst:.2f}% |",
                flush=True,
            )


if __name__ == "__main__":
    main()
