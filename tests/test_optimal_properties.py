"""Properties of the default motion over random moves and deadlines (issue 19, item 5): whatever the
start, goal and deadline, the model never prices it above the straight line timed optimally (nor
above the straight line slowed to the deadline), it arrives by the deadline, starts and ends at rest
where it should, and keeps every limit on its samples; on a couple of them the rig's analyzer
agrees. Seeded (``derandomize``) and few examples: the planner takes a good fraction of a second a
move, and CI's time is tight."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from rig_energy import measured_energy

from host.energy import check_trajectory, window_energy
from host.errors import MotionInfeasibleError
from host.grid import Grid
from host.optimal import OptimalMotion, optimal_motion, time_optimally
from host.planning import plan
from host.powermap import power_map
from host.trajectory import Trajectory, from_path
from protocol.robot import Robot, load_robot

ROBOT = load_robot()
GRID = Grid.for_robot(ROBOT)
COSTS = power_map(ROBOT, GRID)
LIMITS = ROBOT.limits
ACCELERATION = LIMITS.acceleration_rad_s2

# a pose on the grid (whole degrees within the joint limits), and the deadline as a multiple of the
# straight line's own duration (at least that: the straight line as the paper times it must arrive)
poses = st.tuples(
    st.integers(int(LIMITS.theta1_deg[0]), int(LIMITS.theta1_deg[1])),
    st.integers(int(LIMITS.theta2_deg[0]), int(LIMITS.theta2_deg[1])),
)
factors = st.floats(1.0, 2.0, allow_nan=False)


def straight_line(start: tuple[int, int], goal: tuple[int, int]) -> Trajectory:
    """The straight joint line as the paper times it (``armhost run``'s ``linear``)."""
    found = plan(
        COSTS,
        GRID,
        GRID.index_of(start),
        GRID.index_of(goal),
        "linear",
        velocity_limit_rad_s=LIMITS.velocity_rad_s,
    )
    return from_path(
        np.radians(found.path_deg), velocity_limit=LIMITS.velocity_rad_s, acceleration_limit=ACCELERATION
    )


def planned(start: tuple[int, int], goal: tuple[int, int], factor: float) -> tuple[OptimalMotion, Trajectory]:
    """The default motion at ``factor`` times the straight line's duration, and that line; skips a
    move the arm cannot follow even as the straight line (then neither can anything be checked)."""
    line = straight_line(start, goal)
    deadline = math.ceil(round(line.duration_s * factor * 1000, 6)) / 1000
    try:
        m = optimal_motion(ROBOT, GRID, COSTS, GRID.index_of(start), GRID.index_of(goal), deadline_s=deadline)
    except MotionInfeasibleError:  # then the straight line is beyond the actuators too
        with pytest.raises(MotionInfeasibleError):
            check_trajectory(ROBOT, line)
        pytest.skip("beyond the actuators")
    return m, line


def assert_follows_the_rules(m: OptimalMotion, start: tuple[int, int], goal: tuple[int, int]) -> None:
    traj = m.trajectory
    assert traj.duration_s <= m.deadline_s + 1e-9
    np.testing.assert_allclose(np.degrees(traj.q[0]), start, atol=1e-9)
    np.testing.assert_allclose(np.degrees(traj.q[-1]), goal, atol=1e-9)
    assert np.all(traj.qd[0] == 0) and np.all(traj.qd[-1] == 0)  # rest to rest
    assert np.max(np.abs(traj.qd)) <= LIMITS.velocity_rad_s * (1 + 1e-9)
    assert np.max(np.abs(traj.qdd)) <= ACCELERATION * (1 + 1e-9)
    # the joint limits, to within one encoder count at the joint (the arm cannot tell less): the
    # timing's spline through a grid path along a limit may round past it by a few microdegrees
    count_deg = 360.0 / (ROBOT.actuator.encoder_counts_per_rev * ROBOT.actuator.gear_ratio)
    deg = np.degrees(traj.q)
    for j, (lo, hi) in enumerate((LIMITS.theta1_deg, LIMITS.theta2_deg)):
        assert lo - count_deg <= deg[:, j].min() and deg[:, j].max() <= hi + count_deg
    check_trajectory(ROBOT, traj)  # duty and current on every sample


@settings(
    max_examples=10,
    deadline=None,
    derandomize=True,
    database=None,
    phases=[Phase.explicit, Phase.generate],  # no shrinking: a failure prints its example as drawn
    suppress_health_check=[HealthCheck.too_slow],
)
@given(start=poses, goal=poses, factor=factors)
def test_the_default_is_never_above_the_straight_line_and_keeps_every_limit(
    start: tuple[int, int], goal: tuple[int, int], factor: float
) -> None:
    if start == goal:
        return  # holding still: tests/test_optimal.py
    m, line = planned(start, goal, factor)
    assert_follows_the_rules(m, start, goal)
    # the model's price of the motion, recomputed from its samples, against the straight line timed
    # optimally over the same window (computed here afresh) and slowed to the deadline
    spent = window_energy(ROBOT, m.trajectory, m.window_s).supply_j
    assert spent == pytest.approx(m.energy.supply_j, rel=1e-12)
    timed = time_optimally(
        ROBOT, line, acceleration_limit=ACCELERATION, deadline_s=m.deadline_s, window_s=m.window_s
    )
    assert spent <= timed.energy.supply_j + 1e-9
    assert spent <= m.baseline_j + 1e-9
    if m.slowed_j is not None:
        assert spent <= m.slowed_j + 1e-9


# two moves the draw above did not pick, one at the default deadline and one later: on the rig
@pytest.mark.parametrize(
    ("start", "goal", "factor"), [((150, -40), (35, 110), 1.0), ((10, 60), (120, -90), 1.6)]
)
def test_on_the_rig_the_default_is_as_predicted_and_below_the_straight_line(
    robot: Robot, start: tuple[int, int], goal: tuple[int, int], factor: float
) -> None:
    m, line = planned(start, goal, factor)
    assert_follows_the_rules(m, start, goal)
    ours = measured_energy(robot, m.trajectory, m.window_s)
    theirs = measured_energy(robot, line, m.window_s)
    # the analyzer agrees with the model to within issue 19's bound (1%), and so the default is
    # below the straight line on the rig too, by what the model says less that bound
    assert abs(m.energy.supply_j / ours - 1) < 0.01, (m.energy.supply_j, ours)
    assert ours < theirs * (m.energy.supply_j / m.baseline_j + 0.01)
