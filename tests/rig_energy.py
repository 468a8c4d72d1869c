"""Measuring a trajectory's supply energy on the simulated rig, as ``armhost run`` does: setpoints
streamed at 100 Hz (the firmware interpolates), the window starting on an analyzer update at the
trajectory's first setpoint and lasting whole updates, each setpoint with the joints' friction fed
forward (:func:`host.energy.friction`), the energy read from the power analyzer."""

from __future__ import annotations

import math

from firmware_sim.rig import Rig, RigConfig
from host.energy import friction
from host.trajectory import Trajectory
from protocol.robot import Robot


def measured_energy(
    robot: Robot, trajectory: Trajectory, window_s: float, stream_rate_hz: int = 100
) -> float:
    """Supply energy (J) the rig's power analyzer integrates over ``[0, window_s]`` of the motion
    (then holding at its end), the arm starting at rest at the trajectory's first pose."""
    q0 = trajectory.q[0]
    rig = Rig(robot, None, RigConfig(initial_deg=(0.0, math.degrees(q0[0]), math.degrees(q0[1]))))
    rig.log_digest = False
    rig.enable()
    update = rig.analyzer.samples_per_update // rig.config.substeps  # ticks per analyzer update
    rig.run(2 * update)
    start = rig.tick + (-(rig.tick + 1)) % update  # a reading completes at the end of this tick
    samples = trajectory.sample(max(1, round(trajectory.rate_hz / stream_rate_hz)))
    rate = rig.config.rate_hz
    torques = friction(robot, samples.qd)
    for k in range(len(samples.t)):
        q, qd, tau = samples.q[k], samples.qd[k], torques[k]
        rig.command(
            start + round(samples.t[k] * rate),
            (0.0, float(q[0]), float(q[1])),
            (0.0, float(qd[0]), float(qd[1])),
            (0.0, float(tau[0]), float(tau[1])),
        )
    end = start + round(window_s * rate)
    rig.run(end - rig.tick + 1)
    energy = {round(r.time_s * rate) - 1: r.energy_j for r in rig.analyzer.readings}
    return energy[end] - energy[start]
