"""The pose-holding sweep of the paper's Fig. 3b: hold each grid pose, measure the supply power.

For every (θ1, θ2) of a grid the rig starts at rest at that pose, the firmware holds it (gravity
compensated), and after ``settle_s`` the power analyzer's readings over ``hold_s`` are averaged.
The measured map is compared with eq. 7's W = τ1² + τ2² (Fig. 3a) by a least-squares line
P = a·W + b and Pearson's r: the slope is the copper loss per N²·m², the offset what the board and
the analyzer's offset draw when no torque is needed.

It lives in the host, beside ``run``'s orchestration, because it drives the simulated rig and
compares it with the host's model: the simulator itself never imports the host.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_sim.rig import Rig, RigConfig
from host.grid import Grid
from host.powermap import power_map
from protocol.robot import Actuator, Robot

__all__ = ["SweepResult", "pose_sweep"]


@dataclass(frozen=True)
class SweepResult:
    theta1_deg: np.ndarray
    theta2_deg: np.ndarray
    measured_w: np.ndarray  # shape (len θ1, len θ2)
    model: np.ndarray  # eq. 7's W, N²·m²
    slope_w_per_n2m2: float
    offset_w: float
    correlation: float


def pose_sweep(robot: Robot, step_deg: float = 30.0, *, settle_s: float = 0.2, hold_s: float = 0.3,
               actuator: Actuator | None = None,
               progress: Callable[[float], None] | None = None) -> SweepResult:  # fmt: skip
    """Hold every pose of the ``step_deg`` grid and measure its supply power; ``progress`` hears the
    fraction of poses done after each."""
    grid = Grid.for_robot(robot, str(step_deg))
    t1, t2 = grid.theta1_deg(), grid.theta2_deg()
    measured = np.empty(grid.shape)
    base = RigConfig()
    settle = round(settle_s * base.rate_hz)
    hold = round(hold_s * base.rate_hz)
    for i, a in enumerate(t1):
        for j, b in enumerate(t2):
            rig = Rig(robot, None, RigConfig(initial_deg=(0.0, float(a), float(b))), actuator)
            rig.log_digest = False
            rig.enable()
            rig.run(settle)
            first = len(rig.analyzer.readings)
            rig.run(hold)
            readings = rig.analyzer.readings[first:]
            measured[i, j] = float(np.mean([r.power_w for r in readings]))
            if progress is not None:
                progress((i * len(t2) + j + 1) / measured.size)
    model = power_map(robot, grid)
    slope, offset = np.polyfit(model.ravel(), measured.ravel(), 1)
    r = float(np.corrcoef(model.ravel(), measured.ravel())[0, 1])
    return SweepResult(t1, t2, measured, model, float(slope), float(offset), r)
