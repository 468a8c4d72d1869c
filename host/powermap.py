"""The gravity power map W(θ1, θ2) = τ1² + τ2² of the paper's eq. 7–8.

τ1 = (m1 + m2)·g·l1·cos θ1 + m2·g·l2·cos(θ1 + θ2) and τ2 = m2·g·l2·cos(θ1 + θ2) are the torques
that hold the arm still against gravity (N·m); W (N²·m²) is proportional to the copper loss of
motors whose current is proportional to torque. Everything is vectorised over the grid.
"""

from __future__ import annotations

import numpy as np

from host.grid import Grid
from protocol.robot import Robot

__all__ = ["holding_torques", "per_unit", "power_map"]


def holding_torques(
    robot: Robot, theta1_rad: np.ndarray, theta2_rad: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 7: gravity holding torques (τ1, τ2) in N·m at the given joint angles (radians, broadcast)."""
    theta1_rad = np.asarray(theta1_rad, dtype=np.float64)
    elbow = robot.m2 * robot.g * robot.l2 * np.cos(theta1_rad + np.asarray(theta2_rad, dtype=np.float64))
    shoulder = (robot.m1 + robot.m2) * robot.g * robot.l1 * np.cos(theta1_rad) + elbow
    return shoulder, elbow


def power_map(robot: Robot, grid: Grid) -> np.ndarray:
    """Eq. 8: W = τ1² + τ2² on every grid node, shape ``grid.shape``, C-contiguous float64."""
    t1 = np.radians(grid.theta1_deg())[:, None]
    t2 = np.radians(grid.theta2_deg())[None, :]
    # cos(θ1 + θ2) from the angle-sum identity (two outer products instead of 6.5 M cosines), and
    # every later step in place, so that the peak is two maps, not five.
    elbow = np.cos(t1) * np.cos(t2)
    sin_sin = np.sin(t1) * np.sin(t2)
    elbow -= sin_sin
    del sin_sin
    elbow *= robot.m2 * robot.g * robot.l2
    shoulder = elbow + (robot.m1 + robot.m2) * robot.g * robot.l1 * np.cos(t1)
    np.square(shoulder, out=shoulder)
    np.square(elbow, out=elbow)
    shoulder += elbow
    return np.ascontiguousarray(shoulder)


def per_unit(power: np.ndarray) -> np.ndarray:
    """The map scaled to its maximum (Fig. 3a's per-unit display); all-zero maps stay zero."""
    peak = float(np.max(power)) if power.size else 0.0
    return power / peak if peak > 0.0 else np.zeros_like(power)
