"""The front door for Python: plan a move, run it on a controller, read the energies, with the
library's defaults wherever ``armhost run`` has them (the packaged paper arm, its grid, its velocity
and acceleration limits, the straight path's duration as the deadline, 100 setpoints/s, an
in-process controller on a python-can ``virtual`` bus)::

    from host import compare

    result = compare((0, 0), (90, 0), "optimal", "linear")
    for e in result.energies:
        print(e.method, e.measured.supply_j, e.predicted.supply_j)

Planning is a step of its own: :func:`plan_move` returns a frozen
:class:`~host.experiment.ComparisonPlan` (every motion planned, the deadline resolved, each motion's
predicted energy), without I/O. Running it is another: :func:`run_plan` streams it to a controller
(:mod:`host.devices`) and returns the :class:`~host.experiment.Comparison`, whose
:attr:`~host.experiment.Comparison.energies` give each motion's measured and predicted energies under
the same names. :func:`compare` does both. ``armhost run`` plans through :func:`plan_move` too.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from host.baselines import LINEAR
from host.devices import Controller, FirmwareName, VirtualController
from host.experiment import Comparison, ComparisonPlan, Experiment, Progress, plan_comparison
from host.grid import Grid, Point, pose_index
from host.optimal import OPTIMAL
from protocol.robot import Robot, load_robot

__all__ = ["DEFAULT_METHODS", "compare", "plan_move", "run_plan"]

DEFAULT_METHODS = (OPTIMAL, LINEAR)  # the motion judged, and the paper's baseline it is judged against

RobotLike = Robot | str | Path | None


def plan_move(
    start_deg: Point,
    goal_deg: Point,
    methods: Sequence[str] = DEFAULT_METHODS,
    *,
    robot: RobotLike = None,
    step_deg: float | str | None = None,
    acceleration_limit: float | None = None,
    deadline_s: float | None = None,
    stream_rate: int = 100,
) -> ComparisonPlan:
    """Plan the comparison of ``methods`` (the first is judged; ``linear`` among them brings the
    straight line slowed to the deadline beside it) from ``start_deg`` to ``goal_deg`` (θ1, θ2 in
    degrees, on the grid). ``robot`` is a :class:`~protocol.robot.Robot` or the path of a robot file
    (default: the packaged paper arm); ``step_deg`` the grid step (default: the robot's);
    ``acceleration_limit`` rad/s² (default: the robot's); ``deadline_s`` (default: the straight path's
    duration); ``stream_rate`` setpoints/s. Raises what
    :func:`~host.experiment.plan_comparison` raises, and :class:`~host.errors.GridError` for a pose
    off the grid or outside the joint limits (its ``setting`` ``"start"`` or ``"goal"``)."""
    arm = robot if isinstance(robot, Robot) else load_robot(robot)
    grid = Grid.for_robot(arm, step_deg)
    return plan_comparison(
        arm,
        grid,
        pose_index(arm, grid, start_deg, "start"),
        pose_index(arm, grid, goal_deg, "goal"),
        [methods] if isinstance(methods, str) else list(methods),
        acceleration_limit=acceleration_limit,
        stream_rate=stream_rate,
        deadline_s=deadline_s,
    )


def run_plan(
    plan: ComparisonPlan,
    controller: Controller | None = None,
    *,
    transport: str = "can",
    firmware: FirmwareName | None = None,
    progress: Progress | None = None,
) -> Comparison:
    """Stream every motion of ``plan`` to ``controller`` and measure it over the plan's window. With
    no ``controller``, one is started in-process for the run and closed after it
    (:class:`~host.devices.VirtualController` on ``transport``, ``"can"`` or ``"serial"``, with
    ``firmware``: ``"c"`` or ``"python"``, default the C one where it is built). Raises
    :class:`~host.errors.StreamError`."""
    if controller is not None:
        return Experiment(plan).run(controller, progress)
    with VirtualController(plan.robot, transport, firmware=firmware) as started:
        return Experiment(plan).run(started, progress)


def compare(
    start_deg: Point,
    goal_deg: Point,
    *methods: str,
    robot: RobotLike = None,
    step_deg: float | str | None = None,
    acceleration_limit: float | None = None,
    deadline_s: float | None = None,
    stream_rate: int = 100,
    controller: Controller | None = None,
) -> Comparison:
    """Plan ``methods`` (default: :data:`DEFAULT_METHODS`) from ``start_deg`` to ``goal_deg``
    (:func:`plan_move`) and run them (:func:`run_plan`, by default on an in-process controller)."""
    plan = plan_move(
        start_deg,
        goal_deg,
        methods or DEFAULT_METHODS,
        robot=robot,
        step_deg=step_deg,
        acceleration_limit=acceleration_limit,
        deadline_s=deadline_s,
        stream_rate=stream_rate,
    )
    return run_plan(plan, controller)
