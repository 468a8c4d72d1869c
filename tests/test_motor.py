"""The actuators' gearbox law against independent references: the torque the integrator applies,
recovered from the arm's own dynamics, over the current from the winding's electrical equation; the
law written here from the direction of power flow alone; and a step-size convergence check of the
plant with the law in its right-hand side."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from firmware_sim.errors import SimConfigError
from firmware_sim.motor import Motors
from firmware_sim.rig import Rig
from protocol.robot import Actuator, Robot

PRESETS = ["micro-gearmotor", "sts3215"]


def winding_current(a: Actuator, duty: float, velocity: float) -> float:
    """i = (d·V_s − ke·N·ω)/R (A): the winding's quasi-static electrical equation."""
    return (duty * a.supply_v - a.back_emf_v_s_per_rad * a.gear_ratio * velocity) / a.resistance_ohm


def law_torque(a: Actuator, current: float, velocity: float) -> float:
    """The gearbox law unsmoothed, from the direction power flows through it: the motor's shaft power
    kt·i·N·ω > 0 (or rest) reaches the joint times η, a joint power flowing back reaches the motor
    times η."""
    n_kt = a.gear_ratio * a.torque_constant_nm_per_a
    shaft = n_kt * current * velocity
    return n_kt * current / a.efficiency if shaft < 0 else n_kt * current * a.efficiency


def smoothed_law_torque(a: Actuator, current: float, velocity: float, eps: float) -> float:
    """The law as the integrator must apply it, smoothed over ε like Coulomb friction:
    η_eff = η + (1/η − η)·max(0, −tanh(sgn(i)·ω/ε)), τ = N·kt·i·η_eff."""
    eta = a.efficiency
    sign = (current > 0) - (current < 0)
    eta_eff = eta + (1 / eta - eta) * max(0.0, -math.tanh(sign * velocity / eps))
    return a.gear_ratio * a.torque_constant_nm_per_a * current * eta_eff


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize(
    ("duty", "velocity", "flow"),
    [
        (0.1, -0.5, "back-driven"),  # holding current up, joint moving down: the load drives
        (-0.1, 0.5, "back-driven"),
        (0.0, -0.8, "back-driven"),  # shorted winding braking the joint (regeneration)
        (0.3, 0.5, "driving"),
        (-0.4, -0.5, "driving"),
        (0.2, 0.0, "holding"),
        (-0.2, 0.0, "holding"),
    ],
)
def test_joint_torque_over_current_follows_the_power_flow(
    robot: Robot, preset: str, duty: float, velocity: float, flow: str
) -> None:
    """One joint (the base yaw: no gravity, and no Coriolis torque while the other joints rest) at a
    given velocity, |ω| ≫ ε or 0: the torque the compiled integrator applies, recovered from the arm's
    acceleration over a 10 ns step through the plant's mass matrix and friction, over the winding
    current of the electrical equation, is N·kt/η back-driven and N·η·kt driving or holding."""
    a = robot.preset(preset)
    rig = Rig(robot, None, actuator=a)
    state = (0.0, math.radians(30), math.radians(20), velocity, 0.0, 0.0)
    dt = 1e-8
    after = rig.hardware.tick(state, (duty, 0.0, 0.0), 1, dt).state
    m00 = rig.plant.mass_matrix(state[:3])[0] + a.reflected_inertia
    torque = m00 * (after[3] - velocity) / dt + rig.plant.friction(state[3:])[0]
    current = winding_current(a, duty, velocity)
    n_kt = a.gear_ratio * a.torque_constant_nm_per_a
    expected = n_kt / a.efficiency if flow == "back-driven" else n_kt * a.efficiency
    assert (current * velocity < 0) == (flow == "back-driven")
    # the 10 ns step's truncation (q̈ changes by ~1e-6 of itself) bounds the agreement
    assert torque / current == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("preset", PRESETS)
@settings(max_examples=300, deadline=None)
@given(duty=st.floats(-1.0, 1.0), velocity=st.floats(-12.0, 12.0))
@example(duty=0.3, velocity=-0.002)  # inside the band next to rest, back-driven
@example(duty=-0.3, velocity=0.003)
@example(duty=0.3, velocity=-0.0045)  # just outside it
def test_gearbox_loses_power_the_way_it_flows(
    robot: Robot, preset: str, duty: float, velocity: float
) -> None:
    a = robot.preset(preset)
    motors = Motors(a, 0.01)
    eps, eta = motors.smoothing_speed, a.efficiency
    m = motors.sample((duty, 0.0, 0.0), (velocity, 0.0, 0.0))
    i = winding_current(a, duty, velocity)
    assert m.current[0] == pytest.approx(i, rel=1e-12, abs=1e-15)
    shaft = a.back_emf_v_s_per_rad * a.gear_ratio * velocity * i
    assert m.shaft_w == pytest.approx(shaft, rel=1e-12, abs=1e-18)
    assert m.joint_w == pytest.approx(m.torque[0] * velocity, rel=1e-12, abs=1e-18)
    assert m.copper_w == pytest.approx(i * i * a.resistance_ohm, rel=1e-12, abs=1e-18)
    assert m.supply_current == pytest.approx(duty * i + a.quiescent_a, rel=1e-12, abs=1e-15)
    loss = m.shaft_w - m.joint_w
    # the torque lies between the two forms, and away from rest it is the law
    n_kt = a.gear_ratio * a.torque_constant_nm_per_a
    assert n_kt * eta * abs(i) * (1 - 1e-12) <= abs(m.torque[0]) <= n_kt * abs(i) / eta * (1 + 1e-12)
    assert m.torque[0] == pytest.approx(smoothed_law_torque(a, i, velocity, eps), rel=1e-12, abs=1e-18)
    if abs(velocity) >= 20 * eps:
        assert m.torque[0] == pytest.approx(law_torque(a, i, velocity), rel=1e-12, abs=1e-18)
    # the gearbox never gives power, except by the smoothing in a band next to rest (module doc)
    band = eps * math.atanh(eta / (1 + eta))
    if -band < math.copysign(1.0, i) * velocity < 0:
        assert loss >= -(1 - eta) * abs(shaft) - 1e-18
        assert abs(shaft) <= n_kt * abs(i) * band * (1 + 1e-12)
    else:
        assert loss >= -1e-15 * abs(shaft) - 1e-18


def test_torque_is_continuous_through_rest_and_zero_current(robot: Robot) -> None:
    a = robot.actuator
    motors = Motors(a, 0.01)
    n_kt = a.gear_ratio * a.torque_constant_nm_per_a
    hold = 0.3
    i0 = winding_current(a, hold, 0.0)
    for w in (1e-9, -1e-9):  # either side of rest: the driving form, to first order in ω
        (tau, _, _) = motors.joint_torques((hold, 0.0, 0.0), (w, 0.0, 0.0))
        assert tau == pytest.approx(n_kt * a.efficiency * i0, rel=1e-6)
    for d in (1e-12, -1e-12):  # either side of zero current while back-driven: both → 0
        (tau, _, _) = motors.joint_torques((d, 0.0, 0.0), (-0.5, 0.0, 0.0))
        assert abs(tau - law_torque(a, winding_current(a, d, -0.5), -0.5)) < 1e-15


def test_integration_with_the_law_is_converged(robot: Robot) -> None:
    """The rig's 4 kHz RK4 with the gearbox law evaluated in every stage agrees with a 40 kHz run to
    far below the encoder's 15 µrad: the arm falls against too little holding current (back-driving
    the motors) and is pushed back and forth through rest by a varying duty, crossing the smoothing
    band with current flowing."""
    rig = Rig(robot, None)
    coarse = fine = (0.0, math.radians(60), math.radians(30), 0.0, 0.0, 0.0)
    reversals, worst = 0, 0.0
    for k in range(1000):  # 1 s of 1 kHz ticks, duty latched per tick; θ1 holds at a duty of 0.067
        swing = 0.05 * math.sin(2 * math.pi * 3 * k / 1000)
        duty = (0.0, 0.04 + swing, -swing)
        before = coarse
        coarse = rig.hardware.tick(coarse, duty, 4, 2.5e-4).state
        fine = rig.hardware.tick(fine, duty, 40, 2.5e-5).state
        reversals += sum(before[j] * coarse[j] < 0 for j in (4, 5))
        worst = max(worst, max(abs(x - y) for x, y in zip(coarse[:3], fine[:3], strict=True)))
    assert reversals >= 10
    assert worst < 5e-7  # rad


@pytest.mark.parametrize("eps", [0.0, -0.01, math.nan])
def test_motors_refuse_a_smoothing_speed_that_is_not_positive(robot: Robot, eps: float) -> None:
    with pytest.raises(SimConfigError, match="smoothing_speed"):
        Motors(robot.actuator, eps)
