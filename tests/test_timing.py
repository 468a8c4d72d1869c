"""Energy-optimal time scaling: the spline path, the barrier method's derivatives, the trajectory's
limits and ends, and optimality against every feasible timing nearby (scored by the energy model,
not by the solver's own objective)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from host.energy import check_trajectory, window_energy
from host.errors import MotionInfeasibleError, TrajectoryError
from host.phase_plane import PhasePlane
from host.timing import SmoothPath, _positions, _stations, optimal_timing
from host.trajectory import from_path, from_positions
from protocol.robot import Robot


def straight(start_deg: tuple[float, float], goal_deg: tuple[float, float], moves: int) -> np.ndarray:
    return np.radians(np.linspace(start_deg, goal_deg, moves + 1))


def v_path() -> np.ndarray:
    """Fig. 8a's V: both joints to 45°, then θ2 back to 0° (90 moves of 1°)."""
    up = np.column_stack([np.arange(46), np.arange(46)])
    down = np.column_stack([np.arange(46, 91), 44 - np.arange(45)])
    return np.radians(np.vstack([up, down]).astype(float))


def test_the_spline_follows_a_smooth_curve_by_arc_length() -> None:
    x = np.linspace(0.0, 2.0, 4001)
    curve = np.column_stack([x, 0.3 * np.sin(x)])
    path = SmoothPath.through(curve, knots=200)
    s = np.linspace(0.0, path.length, 500)
    q, dq, ddq = path.evaluate(s)
    np.testing.assert_allclose(q[:, 1], 0.3 * np.sin(q[:, 0]), atol=5e-6)  # on the curve (natural ends: 1e-6)
    np.testing.assert_allclose(np.linalg.norm(dq, axis=1), 1.0, atol=1e-4)  # unit speed: arc length
    slope, bend = 0.3 * np.cos(q[:, 0]), -0.3 * np.sin(q[:, 0])
    curvature = np.abs(bend) / (1 + slope**2) ** 1.5
    inner = slice(25, -25)  # the natural ends force q'' = 0 at the very ends
    np.testing.assert_allclose(np.linalg.norm(ddq, axis=1)[inner], curvature[inner], atol=2e-3)
    np.testing.assert_array_equal(path.evaluate(np.array([0.0, path.length]))[0], curve[[0, -1]])


def test_the_barrier_methods_derivatives_are_the_objectives(robot: Robot) -> None:
    traj = from_path(v_path(), velocity_limit=2.1, acceleration_limit=15.0)
    st = _stations(robot, SmoothPath.through(traj.q), 12)
    problem = PhasePlane(robot, st, vmax=2.1, amax=20.0, t_max=2.0)
    b = problem.start()
    g_e, d_e, o_e, g_t, d_t, _ = problem._derivatives(b)
    eps = 1e-6
    inner = range(1, len(b) - 1)
    for i in inner:
        up, down = b.copy(), b.copy()
        up[i] += eps
        down[i] -= eps
        assert (problem.energy(up) - problem.energy(down)) / (2 * eps) == pytest.approx(
            g_e[i], rel=1e-5, abs=1e-9
        )
        assert (problem.time(up) - problem.time(down)) / (2 * eps) == pytest.approx(
            g_t[i], rel=1e-5, abs=1e-9
        )
        grad_up, grad_down = problem._derivatives(up), problem._derivatives(down)
        column = (grad_up[0] - grad_down[0]) / (2 * eps)
        assert column[i] == pytest.approx(d_e[i], rel=1e-4, abs=1e-7)
        if i + 1 < len(b) - 1:
            assert column[i + 1] == pytest.approx(o_e[i], rel=1e-4, abs=1e-7)
        column_t = (grad_up[3] - grad_down[3]) / (2 * eps)
        assert column_t[i] == pytest.approx(d_t[i], rel=1e-4, abs=1e-7)


@pytest.mark.parametrize("grid_path", [straight((0, 0), (90, 0), 90), v_path()], ids=["linear", "V"])
def test_the_timing_is_a_checked_trajectory_from_rest_to_rest_by_the_deadline(
    robot: Robot, grid_path: np.ndarray
) -> None:
    project = from_path(grid_path, velocity_limit=2.1, acceleration_limit=20.0)
    path = SmoothPath.through(from_path(grid_path, velocity_limit=2.1, acceleration_limit=15.0).q)
    result = optimal_timing(robot, path, acceleration_limit=20.0, deadline_s=project.duration_s)
    traj = result.trajectory
    assert traj.rate_hz == 1000.0
    assert traj.duration_s <= project.duration_s
    assert np.max(np.abs(traj.qd)) <= 2.1 and np.max(np.abs(traj.qdd)) <= 20.0
    for end in (0, -1):
        assert np.all(traj.qd[end] == 0) and np.all(traj.qdd[end] == 0)
    np.testing.assert_array_equal(traj.q[0], path.start)
    np.testing.assert_array_equal(traj.q[-1], path.goal)
    check_trajectory(robot, traj)
    assert result.energy.window_s == pytest.approx(1.25)
    # the timing pays: a few percent below the same grid path as armhost run times it
    assert result.energy.supply_j < 0.975 * window_energy(robot, project, 1.25).supply_j


def test_no_feasible_timing_nearby_costs_less(robot: Robot) -> None:
    """Move time along the path: slow the optimal speed profile by a smooth bump at one place and
    speed it up by another at a second place, so that it still arrives by the deadline. Every such
    timing that stays within the limits costs at least as much, as the energy model scores the
    sampled trajectories (the solver's own objective is not used)."""
    path = SmoothPath.through(from_path(v_path(), velocity_limit=2.1, acceleration_limit=15.0).q)
    stations = 60
    result = optimal_timing(robot, path, acceleration_limit=20.0, deadline_s=1.01, stations=stations)
    best = result.energy.supply_j
    st = _stations(robot, path, stations)
    speed = np.linalg.norm(result.trajectory.qd, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(result.trajectory.q, axis=0), axis=1))])
    b = np.interp(st.s, arc * path.length / arc[-1], speed) ** 2  # the solver's profile, from the samples
    b[0] = b[-1] = 0.0

    def sampled(profile: np.ndarray) -> np.ndarray:
        return _positions(path, st, profile, rate_hz=1000.0, jerk_samples=2, stretch=1.0)

    duration = len(sampled(b))
    tried = 0
    centres = np.linspace(0.05, 0.95, 10)
    for slow in centres:
        for fast in centres:
            if slow == fast:
                continue
            bump = [np.exp(-((((st.s / path.length) - c) / 0.06) ** 2)) for c in (slow, fast)]
            lo, hi = 0.0, 0.2  # the speed-up that gives the time back, by bisection
            for _ in range(25):
                mid = (lo + hi) / 2
                lo, hi = (
                    (lo, mid)
                    if len(sampled(b * (1 - 0.03 * bump[0] + mid * bump[1]))) <= duration
                    else (mid, hi)
                )
            q = sampled(b * (1 - 0.03 * bump[0] + hi * bump[1]))
            try:
                traj = from_positions(q, rate_hz=1000.0, velocity_limit=2.1, acceleration_limit=20.0)
            except TrajectoryError:
                continue
            if traj.duration_s > 1.01:
                continue
            tried += 1
            assert window_energy(robot, traj, 1.25).supply_j >= best * (1 - 1e-4)
    assert tried >= 10


def test_a_deadline_the_path_cannot_meet_is_refused(robot: Robot) -> None:
    path = SmoothPath.through(
        from_path(straight((0, 0), (90, 0), 90), velocity_limit=2.1, acceleration_limit=20.0).q
    )
    with pytest.raises(TrajectoryError, match="deadline"):
        optimal_timing(robot, path, acceleration_limit=20.0, deadline_s=0.5)
    with pytest.raises(TrajectoryError, match="deadline"):
        optimal_timing(robot, path, acceleration_limit=20.0, deadline_s=-1.0)


def test_a_timing_stays_within_the_bridge_whatever_the_acceleration_limit(robot: Robot) -> None:
    """At 1e9 rad/s² the straight line as from_path times it needs a duty far beyond the bridge's
    (test_energy); the optimal timing of the same path never does."""
    path = SmoothPath.through(
        from_path(straight((0, 0), (90, 0), 90), velocity_limit=2.1, acceleration_limit=20.0).q
    )
    result = optimal_timing(robot, path, acceleration_limit=1e9, deadline_s=1.01)
    check_trajectory(robot, result.trajectory)
    weak = dataclasses.replace(robot, actuator=dataclasses.replace(robot.actuator, max_duty=0.39))
    with pytest.raises(MotionInfeasibleError):
        check_trajectory(
            weak, from_path(straight((0, 0), (90, 0), 90), velocity_limit=2.1, acceleration_limit=20.0)
        )
    result = optimal_timing(weak, path, acceleration_limit=20.0, deadline_s=1.5)
    check_trajectory(weak, result.trajectory)


def test_a_goal_that_costs_to_hold_is_reached_later(robot: Robot) -> None:
    """Holding at (0°, 0°) costs copper; arriving early would hold there longer: the optimal timing
    of a lowering move takes all the time it has, and the model says that pays."""
    path = SmoothPath.through(
        from_path(straight((90, 0), (0, 0), 90), velocity_limit=2.1, acceleration_limit=20.0).q
    )
    result = optimal_timing(robot, path, acceleration_limit=20.0, deadline_s=1.5)
    assert result.trajectory.duration_s == pytest.approx(1.5, abs=0.005)
    assert math.isfinite(result.energy.supply_j)
