"""The power map against an independent reference: torques as the gradient of potential energy."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from host.grid import Grid
from host.powermap import holding_torques, per_unit, power_map
from protocol.robot import Robot


def potential_energy(robot: Robot, t1: complex, t2: complex) -> complex:
    """PE of the two point masses (eq. 2 with the g it lacks), written from the geometry of eq. 6."""
    y1 = robot.l1 * np.sin(t1)
    y2 = y1 + robot.l2 * np.sin(t1 + t2)
    return robot.g * (robot.m1 * y1 + robot.m2 * y2)


def gravity_torques_by_complex_step(robot: Robot, t1: float, t2: float) -> tuple[float, float]:
    """∂PE/∂θ by the complex-step derivative: exact to rounding, no truncation error."""
    h = 1e-30
    d1 = potential_energy(robot, t1 + 1j * h, t2).imag / h
    d2 = potential_energy(robot, t1, t2 + 1j * h).imag / h
    return float(d1), float(d2)


@given(st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))
def test_holding_torques_are_the_gradient_of_potential_energy(robot: Robot, t1: float, t2: float) -> None:
    tau1, tau2 = holding_torques(robot, np.float64(t1), np.float64(t2))
    ref1, ref2 = gravity_torques_by_complex_step(robot, t1, t2)
    assert abs(float(tau1) - ref1) < 1e-15
    assert abs(float(tau2) - ref2) < 1e-15


def test_power_map_matches_direct_formula(robot: Robot) -> None:
    grid = Grid.for_robot(robot, "0.5")
    w = power_map(robot, grid)
    assert w.shape == grid.shape and w.flags.c_contiguous and w.dtype == np.float64
    t1, t2 = np.meshgrid(np.radians(grid.theta1_deg()), np.radians(grid.theta2_deg()), indexing="ij")
    tau1, tau2 = holding_torques(robot, t1, t2)
    np.testing.assert_allclose(w, tau1**2 + tau2**2, rtol=0, atol=1e-17)


def test_known_poses(robot: Robot, grid_1deg: Grid) -> None:
    w = power_map(robot, grid_1deg)
    upright = grid_1deg.index_of(("90", "0"), "p")
    assert w[upright] < 1e-30  # both links vertical: no gravity torque
    outstretched = grid_1deg.index_of(("0", "0"), "p")
    tau2 = robot.m2 * robot.g * robot.l2
    tau1 = (robot.m1 + robot.m2) * robot.g * robot.l1 + tau2
    assert np.isclose(w[outstretched], tau1**2 + tau2**2, rtol=1e-15)
    assert np.isclose(w.max(), w[outstretched], rtol=1e-15)  # the outstretched arm is the worst


def test_per_unit(robot: Robot, grid_1deg: Grid) -> None:
    pu = per_unit(power_map(robot, grid_1deg))
    assert pu.max() == 1.0 and pu.min() >= 0.0
    assert np.all(per_unit(np.zeros((3, 3))) == 0.0)
