"""The host's energy model: its inverse dynamics against the simulator's, the gearbox law's power
balance, its predictions against the rig's power analyzer, and the feasibility check's messages."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from rig_energy import measured_energy

from firmware_sim.analyzer import AnalyzerConfig
from firmware_sim.plant import ArmParameters, ArmPlant
from host.energy import (
    check_motion,
    checked_from_path,
    electrical,
    gearbox_efficiency,
    hold_power,
    joint_torques,
    window_energy,
)
from host.errors import MotionInfeasibleError, TrajectoryError
from host.grid import Grid
from host.planning import plan
from host.powermap import holding_torques, power_map
from host.trajectory import from_path
from host.window import ANALYZER_UPDATE_S, HOLD_S, window_for
from protocol.robot import Robot


def plant_of(robot: Robot) -> ArmPlant:
    return ArmPlant(ArmParameters.of(robot))


def test_torques_are_the_simulators_inverse_dynamics_plus_friction(robot: Robot) -> None:
    rng = np.random.default_rng(7)
    n = 200
    q = rng.uniform(-math.pi, math.pi, (n, 2))
    qd = rng.uniform(-4.0, 4.0, (n, 2))
    qd[:10] *= 1e-3  # inside the Coulomb smoothing
    qdd = rng.uniform(-40.0, 40.0, (n, 2))
    plant = plant_of(robot)
    expected = np.array(
        [
            np.add(
                plant.inverse_dynamics((0.0, *q[k]), (0.0, *qd[k]), (0.0, *qdd[k]))[1:],
                plant.friction((0.0, *qd[k]))[1:],
            )
            for k in range(n)
        ]
    )
    np.testing.assert_allclose(joint_torques(robot, q, qd, qdd), expected, rtol=1e-12, atol=1e-15)


def test_at_rest_the_torques_are_eq_7_and_the_supply_pays_copper_and_board(robot: Robot) -> None:
    q = np.radians([[0.0, 0.0], [30.0, 45.0], [90.0, 0.0], [120.0, -170.0]])
    zero = np.zeros_like(q)
    t1, t2 = holding_torques(robot, q[:, 0], q[:, 1])
    np.testing.assert_allclose(joint_torques(robot, q, zero, zero), np.column_stack([t1, t2]), atol=1e-15)
    a = robot.actuator
    i = np.column_stack([t1, t2]) / (a.gear_ratio * a.efficiency * a.torque_constant_nm_per_a)
    for k in range(len(q)):
        expected = a.resistance_ohm * float(np.sum(i[k] ** 2)) + a.supply_v * a.quiescent_a
        assert hold_power(robot, q[k]) == pytest.approx(expected, rel=1e-12)
    assert hold_power(robot, np.radians([90.0, 0.0])) == pytest.approx(a.supply_v * a.quiescent_a, abs=1e-12)


def test_the_gearbox_loses_power_in_both_directions(robot: Robot) -> None:
    """Driving, the joint gets η of the shaft power; back-driven, the shaft gets η of the joint's."""
    a = robot.actuator
    q = np.radians([[20.0, 10.0], [20.0, 10.0], [70.0, -30.0]])
    qd = np.array([[1.5, 0.5], [1.5, -0.5], [-2.0, 1.0]])
    for qdd in (np.zeros((3, 2)), np.full((3, 2), -30.0), np.full((3, 2), 30.0)):
        e = electrical(robot, q, qd, qdd)
        joint = e.torque * qd
        emf = a.back_emf_v_s_per_rad * a.gear_ratio * qd  # V
        shaft_w = emf * e.current
        driving = joint > 0
        np.testing.assert_allclose(joint[driving], a.efficiency * shaft_w[driving], rtol=1e-9)
        np.testing.assert_allclose(shaft_w[~driving], a.efficiency * joint[~driving], rtol=1e-9)
        # the supply pays copper loss plus shaft power plus the board, regeneration negative
        np.testing.assert_allclose(
            e.supply_w, e.copper_w + np.sum(shaft_w, axis=1) + a.supply_v * a.quiescent_a, rtol=1e-12
        )
        np.testing.assert_allclose(e.duty * a.supply_v, a.resistance_ohm * e.current + emf, rtol=1e-12)
    # at rest the gearbox is in its driving form whatever the torque's sign
    torque = np.array([-1.0, 1.0])
    np.testing.assert_array_equal(gearbox_efficiency(a, torque, np.zeros(2)), [a.efficiency] * 2)


def test_window_and_analyzer_constants_are_the_rigs() -> None:
    assert AnalyzerConfig().update_interval_s == ANALYZER_UPDATE_S
    assert window_for(1.01) == pytest.approx(1.25)
    assert window_for(0.85) == pytest.approx(1.05)
    assert window_for(1.05) == pytest.approx(1.25)  # exactly whole: not one more update
    assert window_for(0.0) == pytest.approx(HOLD_S)
    with pytest.raises(ValueError, match=r"deadline must be a finite number of seconds ≥ 0, got -1\.0"):
        window_for(-1.0)


def _path(robot: Robot, start: tuple[int, int], goal: tuple[int, int], method: str) -> np.ndarray:
    grid = Grid.for_robot(robot)
    result = plan(
        power_map(robot, grid), grid, grid.index_of(start, "start"), grid.index_of(goal, "goal"), method,
        velocity_limit_rad_s=robot.limits.velocity_rad_s,
    )  # fmt: skip
    return np.radians(result.path_deg)


RAISING = [
    ("linear", (0, 0), (90, 0)),
    ("equal-time", (0, 0), (90, 0)),
    ("exact", (0, 0), (90, 0)),
    ("linear", (0, 0), (45, 45)),
]
LOWERING = [
    ("linear", (90, 0), (0, 0)),  # 1.05% off before friction was fed forward (the shoulder came to
    # rest 0.027° above its goal, where Coulomb friction and the gearbox's band carried 1.6% of it)
    ("linear", (30, -60), (120, 40)),
    ("equal-time", (135, 0), (20, -40)),
]


@pytest.mark.parametrize(("method", "start", "goal"), [*RAISING, *LOWERING])
def test_predicted_supply_energy_is_the_analyzers_within_1_percent(
    robot: Robot, method: str, start: tuple[int, int], goal: tuple[int, int]
) -> None:
    vmax = robot.limits.velocity_rad_s
    traj = from_path(_path(robot, start, goal, method), velocity_limit=vmax, acceleration_limit=20.0)
    window = window_for(traj.duration_s)
    predicted = window_energy(robot, traj, window)
    assert predicted.window_s == window
    assert predicted.supply_j == pytest.approx(measured_energy(robot, traj, window), rel=0.01)


def test_a_heavy_arm_cannot_even_hold_its_start(robot: Robot) -> None:
    heavy = dataclasses.replace(robot, m1=0.15, m2=0.15)
    zero = np.zeros((1, 2))
    with pytest.raises(
        MotionInfeasibleError, match=r"θ1 needs 0\.397 N·m, the actuator gives at most 0\.168 N·m at rest"
    ):
        check_motion(heavy, zero, zero, zero, np.zeros(1))
    check_motion(robot, zero, zero, zero, np.zeros(1))  # the paper's arm can


def test_an_acceleration_limit_beyond_the_motors_names_the_duty_and_the_largest_limit(robot: Robot) -> None:
    path = _path(robot, (0, 0), (90, 0), "linear")
    with pytest.raises(MotionInfeasibleError, match=r"θ1 needs a duty of .* the bridge allows 0\.95") as info:
        checked_from_path(robot, path, velocity_limit=2.1, acceleration_limit=1e9)
    assert isinstance(info.value, TrajectoryError)
    largest = float(str(info.value).rsplit("allows is ", 1)[1].split(" ")[0])
    checked_from_path(robot, path, velocity_limit=2.1, acceleration_limit=largest)  # feasible at it
    with pytest.raises(MotionInfeasibleError):
        checked_from_path(robot, path, velocity_limit=2.1, acceleration_limit=largest * 1.02)


def test_a_run_feeds_friction_forward_and_measures_what_its_model_predicts() -> None:
    """The host's own stream (host.api.compare, as armhost run): the elbow flip's straight line holds
    the shoulder still while the elbow swings through; before the setpoints carried the joints'
    friction the position loop took it up by lagging, and the rig measured 1.6% below the model."""
    from host import compare

    (linear,) = compare((45, 90), (45, -90), "linear").energies
    assert linear.measured.supply_j == pytest.approx(linear.predicted.supply_j, rel=0.005)
