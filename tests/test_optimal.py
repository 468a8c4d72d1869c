"""The energy-optimal motion: the paper's move 5% below the straight line, never above the
optimally timed straight line on moves across the workspace, more saving with more time, and the
predictions measured on the rig's power analyzer."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest
from rig_energy import measured_energy

from host.energy import check_trajectory
from host.errors import MotionInfeasibleError
from host.grid import Grid
from host.optimal import JOINTLY, SEQUENCED, OptimalMotion, optimal_motion, time_optimally
from host.planning import plan
from host.powermap import power_map
from host.shaping import sequenced
from host.trajectory import Trajectory, from_path
from host.window import window_for
from protocol.robot import Robot


@pytest.fixture(scope="module")
def costs(robot: Robot, grid_1deg: Grid) -> np.ndarray:
    return power_map(robot, grid_1deg)


def motion(
    robot: Robot, grid: Grid, costs: np.ndarray, start: tuple[int, int], goal: tuple[int, int],
    *, deadline_s: float | None = None,
) -> OptimalMotion:  # fmt: skip
    start_i, goal_i = grid.index_of(start, "start"), grid.index_of(goal, "goal")
    return optimal_motion(robot, grid, costs, start_i, goal_i, acceleration_limit=20.0, deadline_s=deadline_s)


def straight_line(
    robot: Robot, grid: Grid, costs: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> Trajectory:
    """The baseline: the straight path as the paper times it (every move at the velocity limit,
    FIR-smoothed), whose duration is the default deadline."""
    start_i, goal_i = grid.index_of(start, "start"), grid.index_of(goal, "goal")
    found = plan(costs, grid, start_i, goal_i, "linear", velocity_limit_rad_s=robot.limits.velocity_rad_s)
    vmax = robot.limits.velocity_rad_s
    return from_path(np.radians(found.path_deg), velocity_limit=vmax, acceleration_limit=20.0)


Move = tuple[tuple[int, int], tuple[int, int]]


@pytest.fixture(scope="module")
def planned(robot: Robot, grid_1deg: Grid, costs: np.ndarray) -> Callable[[Move], OptimalMotion]:
    """The default motion of a move (start, goal), planned once for every test that reads it: the
    moves below are each planned by two or three tests."""
    done: dict[Move, OptimalMotion] = {}

    def get(move: Move) -> OptimalMotion:
        if move not in done:
            done[move] = motion(robot, grid_1deg, costs, *move)
        return done[move]

    return get


@pytest.fixture(scope="module")
def paper(planned: Callable[[Move], OptimalMotion]) -> OptimalMotion:
    return planned(((0, 0), (90, 0)))


def test_the_energy_window_is_the_deadline_plus_the_hold_in_whole_updates() -> None:
    assert window_for(1.01) == pytest.approx(1.25)
    assert window_for(2.0) == pytest.approx(2.2)


def test_the_papers_move_saves_five_percent_against_the_straight_line(paper: OptimalMotion) -> None:
    assert paper.deadline_s == pytest.approx(1.01)  # the straight line as armhost run times it
    assert paper.window_s == pytest.approx(1.25)
    assert paper.saving_pct >= 5.0
    assert paper.energy.supply_j <= paper.linear_optimal_j
    assert paper.trajectory.duration_s <= paper.deadline_s
    assert not paper.chosen.startswith("linear")
    names = " = ".join(c.name for c in paper.candidates)
    for method in ("exact", "paper", "equal-time", "linear", "reversed", "reflected"):
        assert method in names
    assert set(paper.timings_ms) >= {"plan", "screen", "refine", "timing", "total"}
    # the straight line timed optimally: most of the gap is timing, not path (the issue's 3.5%)
    assert 100 * (1 - paper.linear_optimal_j / paper.baseline_j) >= 3.3


MOVES = [
    ((90, 0), (0, 0)),  # lowering
    ((0, 0), (45, 45)),
    ((30, -60), (120, 40)),  # crossing θ2 = 0
    ((120, 40), (30, -60)),
    ((0, -90), (90, 90)),
    ((10, 30), (170, -30)),
    ((180, 0), (0, 0)),  # from the limit θ1 = 180°
    ((0, 0), (180, 0)),
    ((90, -180), (90, 180)),  # θ2 from limit to limit
    ((45, -170), (135, 170)),
    ((60, 20), (60, -20)),
    ((0, 90), (90, -90)),
    ((150, -45), (20, 60)),
    ((90, 90), (90, -90)),
    ((0, 180), (180, -180)),  # corner to corner
    ((20, 0), (160, 0)),
    ((100, -120), (40, 10)),
    ((5, 5), (175, -175)),
    ((70, -10), (110, 10)),
    ((135, 0), (20, -40)),
    ((0, -45), (0, 45)),
]


@pytest.mark.parametrize(("start", "goal"), MOVES, ids=[f"{s}->{g}" for s, g in MOVES])
def test_never_above_the_optimally_timed_straight_line(
    robot: Robot, planned: Callable[[Move], OptimalMotion], start: tuple[int, int], goal: tuple[int, int]
) -> None:
    m = planned((start, goal))
    assert math.isfinite(m.linear_optimal_j)
    assert m.energy.supply_j <= m.linear_optimal_j
    assert m.linear_optimal_j < m.baseline_j  # timing alone pays
    assert m.trajectory.duration_s <= m.deadline_s
    check_trajectory(robot, m.trajectory)
    traj = m.trajectory
    assert np.max(np.abs(traj.qd)) <= robot.limits.velocity_rad_s and np.max(np.abs(traj.qdd)) <= 20.0
    np.testing.assert_allclose(np.degrees(traj.q[[0, -1]]), [start, goal], atol=1e-9)
    assert np.all(traj.qd[[0, -1]] == 0) and np.all(traj.qdd[[0, -1]] == 0)


@pytest.mark.parametrize(("start", "goal"), MOVES, ids=[f"{s}->{g}" for s, g in MOVES])
def test_on_the_rig_never_above_the_optimally_timed_straight_line(
    robot: Robot,
    grid_1deg: Grid,
    costs: np.ndarray,
    planned: Callable[[Move], OptimalMotion],
    start: tuple[int, int],
    goal: tuple[int, int],
) -> None:
    """The judge is the rig's power analyzer, not the model the motion was chosen by: over the
    comparison's window the default motion spends no more than the straight line timed for the least
    energy (and less than the straight line as the paper times it), arriving by the deadline."""
    m = planned((start, goal))
    assert m.trajectory.duration_s <= m.deadline_s
    baseline = straight_line(robot, grid_1deg, costs, start, goal)
    timed = time_optimally(
        robot, baseline, acceleration_limit=20.0, deadline_s=m.deadline_s, window_s=m.window_s
    )
    ours = measured_energy(robot, m.trajectory, m.window_s)
    assert ours <= measured_energy(robot, timed.trajectory, m.window_s) + 1e-6
    assert ours < measured_energy(robot, baseline, m.window_s)


@pytest.mark.parametrize("deadline", [3.1, 3.145, 3.3])
def test_never_above_a_grid_method_as_the_paper_times_it(
    robot: Robot, grid_1deg: Grid, costs: np.ndarray, deadline: float
) -> None:
    """A deadline the paper's long path meets as it times it (3.063 s) but its energy-optimal timing
    cannot (3.145 s) once left the optimal motion with the straight line alone, 30% above the
    paper's method: a candidate that cannot be timed no longer excludes the others, and every
    candidate as planned is itself a motion that arrives."""
    m = motion(robot, grid_1deg, costs, (3, 90), (11, -79), deadline_s=deadline)
    assert m.trajectory.duration_s <= deadline
    planned = [c.project_energy_j for c in m.candidates if c.project_energy_j is not None]
    assert len(planned) >= 3
    assert m.energy.supply_j <= min(planned)
    assert m.saving_pct > 25


def test_more_time_never_saves_less(robot: Robot, grid_1deg: Grid, costs: np.ndarray) -> None:
    """With a later deadline the motion may take longer where that pays, never losing what it saved
    (in joules: the window grows with the deadline, so the same joules are a smaller percentage)."""
    saved = []
    for deadline in (1.01, 1.25, 1.5, 2.0):
        m = motion(robot, grid_1deg, costs, (0, 0), (90, 0), deadline_s=deadline)
        assert m.window_s == pytest.approx(window_for(deadline))
        assert m.trajectory.duration_s <= deadline
        saved.append(m.baseline_j - m.energy.supply_j)
    assert all(later >= earlier - 2e-5 for earlier, later in itertools.pairwise(saved))


@pytest.mark.parametrize(("start", "goal"), [((90, 0), (0, 0)), ((0, -45), (0, 45))])
def test_on_the_rig_a_later_deadline_saves_more_where_the_start_is_cheaper_to_hold(
    robot: Robot, grid_1deg: Grid, costs: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> None:
    """Where the goal costs more to hold than the poses before it, a motion allowed to arrive later
    stays there longer and arrives just in time; the straight line, arriving at its own pace, holds
    the goal for the rest of the window. Measured on the rig's analyzer, the saving grows."""
    saving = []
    motions = []
    baseline = straight_line(robot, grid_1deg, costs, start, goal)
    for factor in (1.0, 1.5, 2.0):
        m = motion(robot, grid_1deg, costs, start, goal, deadline_s=baseline.duration_s * factor)
        assert m.trajectory.duration_s <= m.deadline_s
        ours, theirs = (
            measured_energy(robot, m.trajectory, m.window_s),
            measured_energy(robot, baseline, m.window_s),
        )
        saving.append(100 * (1 - ours / theirs))
        motions.append((m, ours))
    assert saving[0] > 2.0
    assert saving[1] > saving[0] + 2.0, saving  # waiting where holding is cheap pays
    # and a later deadline never costs more than the earlier deadline's motion, then holding the
    # goal (which it could do): measured on the rig, to within the model's accuracy (0.5%)
    for (earlier, _), (later, spent) in itertools.pairwise(motions):
        assert spent <= 1.005 * measured_energy(robot, earlier.trajectory, later.window_s), saving


def test_start_at_the_goal_holds_still(robot: Robot, grid_1deg: Grid, costs: np.ndarray) -> None:
    m = motion(robot, grid_1deg, costs, (30, 30), (30, 30))
    assert np.all(m.trajectory.qd == 0)
    assert m.energy.supply_j == pytest.approx(m.baseline_j)


RIG_MOVES = [
    ((0, 0), (90, 0)),
    ((0, 0), (45, 45)),
    ((30, -60), (120, 40)),
    ((0, -90), (90, 90)),
    ((90, 90), (90, -90)),  # lowering the forearm
    ((135, 0), (20, -40)),  # lowering both
    # lowering into the pose held against the most gravity: while the firmware's velocity estimate
    # lagged, the arm stopped ~0.1° short and crept, and the model read 2.2% above the rig
    ((90, 0), (0, 0)),
]


@pytest.mark.parametrize(("start", "goal"), RIG_MOVES)
def test_the_rig_measures_what_the_model_predicts(
    robot: Robot, planned: Callable[[Move], OptimalMotion], start: tuple[int, int], goal: tuple[int, int]
) -> None:
    m = planned((start, goal))
    assert m.energy.supply_j == pytest.approx(measured_energy(robot, m.trajectory, m.window_s), rel=0.01)


@pytest.mark.parametrize(("deadline", "most_j"), [(None, 0.2729), (2.264, 0.3395)])
def test_issue_19s_move_on_the_rig_within_its_done_when(
    robot: Robot, grid_1deg: Grid, costs: np.ndarray, deadline: float | None, most_j: float
) -> None:
    """(20°, −120°) → (160°, 30°), whose best path dips the elbow further than any grid path: issue
    19 asks at most 0.2729 J by its default deadline and 0.3395 J by 2.264 s on the rig (its
    reference optimum's energy plus half a point of the straight line's; the reference itself is
    bench/bench_reference.py's, 0.2722 and 0.3337 J on this rig), which path and timing refined
    together reach and the grid's paths timed optimally did not (0.2757 J)."""
    m = motion(robot, grid_1deg, costs, (20, -120), (160, 30), deadline_s=deadline)
    assert m.chosen.endswith("refined jointly")
    assert measured_energy(robot, m.trajectory, m.window_s) <= most_j


def test_move_10_folds_the_elbow_first_and_on_the_rig_comes_within_half_a_point_of_the_reference(
    robot: Robot, grid_1deg: Grid, costs: np.ndarray
) -> None:
    """(150°, 20°) → (100°, −140°), bench move #10: its optimum holds the shoulder high while the
    elbow folds and lowers it after, which no grid path does (each moves the shoulder first, and
    the refinement from them stays there, 0.2319 J on the rig). The joints in sequence, refined,
    reach it: at most the reference optimum's 0.2226 J on the rig (bench/bench_reference.py) plus
    half a point of the straight line's 0.2507 J, with the shoulder near 150° a quarter of the way."""
    m = motion(robot, grid_1deg, costs, (150, 20), (100, -140))
    assert m.chosen == SEQUENCED + JOINTLY
    quarter = np.degrees(m.trajectory.q[len(m.trajectory.q) // 4])
    assert abs(quarter[0] - 150) < 10 and quarter[1] < -10  # the elbow folding, the shoulder high
    assert m.energy.supply_j <= m.linear_optimal_j
    assert measured_energy(robot, m.trajectory, m.window_s) <= 0.2226 + 0.005 * 0.2507


@pytest.mark.parametrize(
    ("start", "goal"), [((150, 20), (100, -140)), ((45, 90), (45, -90)), ((0, 0), (90, 30))]
)
def test_the_joints_in_sequence_one_throughout_the_other_in_the_second_half(
    robot: Robot, start: tuple[float, float], goal: tuple[float, float]
) -> None:
    """The second start of the joint refinement: rest to rest within the limits, arriving at the
    goal at its duration; the joint that travels further moves from the first samples, the other
    rests until half way and then moves."""
    a, b = np.radians(start), np.radians(goal)
    traj = sequenced(robot, a, b, 1.8, 1000.0, 20.0)
    assert traj is not None
    assert traj.duration_s == pytest.approx(1.8)
    np.testing.assert_allclose(traj.q[0], a)
    np.testing.assert_allclose(traj.q[-1], b, atol=1e-12)
    assert np.max(np.abs(traj.qd)) <= robot.limits.velocity_rad_s
    assert np.max(np.abs(traj.qdd)) <= 20.0 * (1 + 1e-9)
    first = int(np.argmax(np.abs(b - a)))
    half = len(traj.q) // 2
    assert np.all(traj.q[: half - 1, 1 - first] == a[1 - first])
    assert abs(traj.q[half, first] - a[first]) > 0.3 * abs(b[first] - a[first])
    assert sequenced(robot, a, b, 0.5, 1000.0, 20.0) is None  # too fast for the velocity limit


def test_an_arm_too_heavy_for_its_motors_is_refused_with_the_figure(robot: Robot, grid_1deg: Grid) -> None:
    heavy = dataclasses.replace(robot, m1=0.15, m2=0.15)
    with pytest.raises(
        MotionInfeasibleError, match=r"θ1 needs 0\.397 N·m, the actuator gives at most 0\.168"
    ):
        motion(heavy, grid_1deg, power_map(heavy, grid_1deg), (0, 0), (90, 0))


def test_an_acceleration_limit_beyond_the_motors(robot: Robot, grid_1deg: Grid, costs: np.ndarray) -> None:
    """At 1e9 rad/s² the straight line as planned (the default deadline, 0.75 s) needs a duty far
    beyond the bridge: refused, naming the joint and the largest acceleration limit the path allows.
    Given time, the same limit yields a motion the motors can drive."""
    start, goal = grid_1deg.index_of((0, 0), "start"), grid_1deg.index_of((90, 0), "goal")
    with pytest.raises(MotionInfeasibleError, match=r"θ1 needs a duty of .*largest acceleration limit"):
        optimal_motion(robot, grid_1deg, costs, start, goal, acceleration_limit=1e9)
    m = optimal_motion(robot, grid_1deg, costs, start, goal, acceleration_limit=1e9, deadline_s=1.01)
    check_trajectory(robot, m.trajectory)
    assert m.energy.supply_j <= m.linear_optimal_j
