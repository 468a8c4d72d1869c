"""Creeping and back-driven motions (issue 19, item 4): the firmware's drive inverts the gearbox law
the arm obeys (:mod:`firmware_sim.motor`) through its smoothed band, so a joint planned to creep
while the load back-drives it does creep, and the host's prediction (:mod:`host.energy`) holds on
the rig.

The drive used to switch from the driving to the back-driven form at a deadband of 0.01 rad/s,
while the gearbox law blends the two over ε = 0.01 rad/s by tanh(ω/ε): at half of ε the motor's
torque is already 1.8 times the driving form's. A joint planned to creep below the deadband got the
current that holds it at rest, stayed there while its reference went on, and slipped once the
error had grown; it cost up to three times the planned current meanwhile (the reference optimum of
the elbow flip (45°,90°)→(45°,−90°): 8.7% more supply energy than predicted on the rig; the
shoulder lowered at 6 mrad/s below: 9.4%).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_sim.firmware import native
from firmware_sim.firmware.constants import build_constants
from firmware_sim.firmware.controller import BLEND_SPAN, backdrive_blend_q16
from firmware_sim.motor import Motors
from host.energy import window_energy
from host.trajectory import Trajectory, from_positions
from protocol.arm import SMOOTHING_SPEED
from protocol.robot import Robot, load_robot
from tests.rig_energy import measured_energy

EPSILON = SMOOTHING_SPEED  # rad/s: the gearbox law blends over it
FIRMWARES: list[native.FirmwareName] = [name for name in native.FIRMWARES if name == "python" or native.BUILT]


@pytest.fixture(scope="module")
def robot() -> Robot:
    return load_robot()


def test_the_blend_is_tanh_over_epsilon() -> None:
    """The drive's integer tanh against math.tanh, across the band it is used in."""
    eps = round(EPSILON * 2**16)
    worst = max(
        abs(backdrive_blend_q16(v, eps) / 2**16 - math.tanh(v / eps)) for v in range(0, BLEND_SPAN * eps)
    )
    assert worst < 1.2e-4
    assert all(
        backdrive_blend_q16(v + 1, eps) >= backdrive_blend_q16(v, eps) for v in range(BLEND_SPAN * eps - 1)
    )


@pytest.mark.parametrize("name", FIRMWARES)
def test_the_drive_gives_the_commanded_torque_through_the_gearbox_law(
    robot: Robot, name: native.FirmwareName
) -> None:
    """The current the drive commands, through the plant's gearbox law at the velocity the drive
    was given, makes the torque it was asked for: driving, holding, and back-driven at every speed
    from one velocity count to 6ε (the deadband switch was 80% off at ε/2 and 13% at 1.1·ε). The
    bound: ε in Q16 is 655/2¹⁶, 0.05% below the plant's, and the drive's tanh is within 1e-4 of it."""
    a = robot.actuator
    k = build_constants(robot)
    motors = Motors(a, EPSILON)
    ctl = native.firmware(name).controller(k)
    worst = 0.0
    for torque in (0.004, -0.004, 0.02, -0.02):
        for motion in [*np.linspace(-6 * EPSILON, 6 * EPSILON, 241), 1 / 2**16, -1 / 2**16]:
            tau_q28, w_q16 = round(torque * 2**28), round(motion * 2**16)
            ctl.drive([tau_q28] * 3, [w_q16] * 3)  # type: ignore[attr-defined]
            current = ctl.current[1] / 2**24  # type: ignore[attr-defined]
            omega = w_q16 / 2**16
            made = motors.torque_per_amp * current * motors.efficiency(current, omega)
            worst = max(worst, abs(made / (tau_q28 / 2**28) - 1))
    assert worst < 5e-4


@pytest.mark.skipif(not native.BUILT, reason="the C firmware is not built")
def test_the_c_drive_is_the_models_through_the_band(robot: Robot) -> None:
    """Bit for bit, at every velocity count across the blend's band and its ends, either sign."""
    k = build_constants(robot)
    c, python = native.firmware("c").controller(k), native.firmware("python").controller(k)
    eps = k.gearbox_speed_q16
    for tau in (-(2**31), -(2**22), -1, 1, 2**22, 2**31 - 1):
        for w in range(-BLEND_SPAN * eps - 2, BLEND_SPAN * eps + 3, 7):
            for ctl in (c, python):
                ctl.velocity = [w, 0, -w]  # type: ignore[misc]
            assert c.drive([tau] * 3, [w, -w, w]) == python.drive([tau] * 3, [w, -w, w])  # type: ignore[attr-defined]
            assert c.current == python.current  # type: ignore[attr-defined]


def creep(start_deg: tuple[float, float], speed: tuple[float, float], hold_s: float) -> Trajectory:
    """From rest at ``start_deg`` (θ1, θ2), up to ``speed`` (rad/s per joint) on a 0.2 s cosine
    ramp, at it for ``hold_s``, down again, at 1 kHz."""
    rate, ramp = 1000, 200
    up = 0.5 - 0.5 * np.cos(np.pi * np.arange(ramp) / ramp)
    profile = np.concatenate([[0.0, 0.0], up, np.ones(round(hold_s * rate)), up[::-1], [0.0, 0.0]])
    v = np.outer(profile, speed)
    q = np.radians(start_deg) + np.vstack([np.zeros((1, 2)), np.cumsum(v[:-1], axis=0) / rate])
    q[-1] = q[-2]
    return from_positions(q, rate_hz=rate, velocity_limit=2.1, acceleration_limit=20.0)


@pytest.mark.parametrize(
    ("start", "speed"),
    [
        ((30.0, 0.0), (-0.006, 0.0)),  # the shoulder lowered at 0.6·ε: 9.4% above the model before
        ((0.0, 60.0), (0.0, -0.005)),  # the elbow lowered at ε/2 under a horizontal upper arm
    ],
)
def test_a_slow_lowering_creep_costs_what_the_model_says(
    robot: Robot, start: tuple[float, float], speed: tuple[float, float]
) -> None:
    """The arm lowered at a creep well inside the gearbox law's band for 1.5 s, the load
    back-driving the motors all the way: the host's prediction within 1% of the analyzer."""
    trajectory = creep(start, speed, hold_s=1.5)
    window = 2.25
    predicted = window_energy(robot, trajectory, window).supply_j
    measured = measured_energy(robot, trajectory, window)
    assert predicted == pytest.approx(measured, rel=0.01)
