"""The integer firmware: no float anywhere in it, and its computed-torque law and drive against a
float64 reference fed the same sensor values (firmware_sim.plant's inverse dynamics, itself checked
against a sympy derivation, and the gearbox's direction rule written here)."""

from __future__ import annotations

import ast
import dataclasses
import math
from collections import deque
from fractions import Fraction
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.firmware import controller as controller_module
from firmware_sim.firmware import fixedpoint as fixedpoint_module
from firmware_sim.firmware.constants import FirmwareConstants, build_constants
from firmware_sim.firmware.controller import Controller, Reference, from_wire
from firmware_sim.plant import ArmParameters, ArmPlant
from protocol.messages import ANGLE, TORQUE, VELOCITY
from protocol.robot import Actuator, Robot

MAX_HOLDING_TORQUE = 0.0318  # N·m: eq. 7 at θ1 = θ2 = 0 for the paper's arm
FLOAT_NAMES = {"float", "math", "numpy", "np", "truediv", "fsum", "round"}


@pytest.mark.parametrize("module", [controller_module, fixedpoint_module], ids=lambda m: m.__name__)
def test_no_float_in_the_firmware_source(module: Any) -> None:
    tree = ast.parse(Path(module.__file__).read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        assert not (isinstance(node, ast.Constant) and isinstance(node.value, float | complex)), (
            f"float literal at line {node.lineno}"
        )
        assert not isinstance(node, ast.Div), f"true division at line {getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Name | ast.alias):
            name = node.id if isinstance(node, ast.Name) else node.name
            assert name not in FLOAT_NAMES, f"{name} used in {module.__name__}"
        if isinstance(node, ast.ImportFrom):
            assert node.module in {
                "__future__",
                "collections",
                "firmware_sim.firmware.constants",
                "firmware_sim.firmware.fixedpoint",
            }


def only_ints(value: Any, where: str) -> None:
    """Integers (flags may be bools), or containers of them; never a float."""
    if isinstance(value, int):
        return
    if isinstance(value, list | tuple | deque):
        for k, item in enumerate(value):
            only_ints(item, f"{where}[{k}]")
        return
    if value is None:
        return
    raise AssertionError(f"{where} is {type(value).__name__}: {value!r}")


def constants(robot: Robot) -> FirmwareConstants:
    return build_constants(robot)


def test_constants_are_integers(robot: Robot) -> None:
    k = constants(robot)
    for name in k.__slots__:  # type: ignore[attr-defined]
        only_ints(getattr(k, name), name)


def test_state_stays_integer_through_a_run(robot: Robot) -> None:
    k = constants(robot)
    ctl, ref = Controller(k), Reference(k)
    ctl.prime([0, 1000, -2000])
    ref.start_at(ctl.position)
    ref.push(from_wire(50, (0, 100000, -50000), (0, 100, -50), (0, 10, 0)))
    ref.push(from_wire(100, (0, 200000, -60000), (0, 0, 0), (0, 0, 0)))
    for tick in range(150):
        ctl.isr([0, 1000 + tick, -2000 - tick], ref, tick)
        for obj in (ctl, ref):
            for name, value in vars(obj).items():
                if name != "k":
                    only_ints(value, f"{type(obj).__name__}.{name}")
    ref.hold()
    for tick in range(150, 300):
        ctl.isr([0, 1150, -2150], ref, tick)
    only_ints(ctl.duty, "duty")


@pytest.mark.parametrize("acceleration", [20.0, -7.5])
def test_velocity_estimate_under_acceleration_is_the_arms_velocity_now(
    robot: Robot, acceleration: float
) -> None:
    """Encoder counts of a joint accelerating uniformly from rest (the floor of q = a·t²/2 in counts):
    told the acceleration, the estimate is the true velocity a·t of the tick; not told, it trails by
    the differencing's half tick and the filter's 2^s − 1 ticks. The reference is the kinematics."""
    k = constants(robot)
    rate, per_count = k.rate_hz, 2 * math.pi / robot.actuator.counts_per_joint_rev
    lag_ticks = (1 << k.vel_filter_shift) - 0.5
    told, blind = Controller(k), Controller(k)
    told.prime([0, 0, 0])
    blind.prime([0, 0, 0])
    a_q16 = [0, round(acceleration * 2**16), 0]
    for tick in range(1, 151):
        t = tick / rate
        counts = [0, math.floor(acceleration * t * t / 2 / per_count), 0]
        told.sense(counts, a_q16)
        blind.sense(counts)
    v_now = acceleration * 150 / rate
    resolution = per_count * rate / 2**k.vel_filter_shift  # one count's step through the filter
    assert told.velocity[1] / 2**16 == pytest.approx(v_now, abs=resolution)
    assert blind.velocity[1] / 2**16 == pytest.approx(v_now - acceleration * lag_ticks / rate, abs=resolution)
    assert abs(v_now - told.velocity[1] / 2**16) < abs(acceleration) * lag_ticks / rate / 4


def float_ctc(
    robot: Robot, k: FirmwareConstants, q: list[float], qd: list[float], ref: dict[str, list[float]]
) -> list[float]:
    """The same law in float64: M(q)(q̈d + Kd ė + Kp e) + C(q, q̇) + G(q) + τ_ff."""
    jr = robot.actuator.reflected_inertia  # the controller's model: the rotor inertia, no friction
    plant = ArmPlant(dataclasses.replace(ArmParameters.of(robot, arm_only=True), rotor_inertia=(jr, jr, jr)))
    kp, kd = k.kp_q16 / 2**16, k.kd_q16 / 2**16
    qdd = [ref["a"][j] + kd * (ref["v"][j] - qd[j]) + kp * (ref["p"][j] - q[j]) for j in range(3)]
    tau = plant.inverse_dynamics(q, qd, qdd)
    return [tau[j] + ref["f"][j] for j in range(3)]


angle = st.floats(-math.pi, math.pi)
speed = st.floats(-3.0, 3.0)


@settings(max_examples=400, deadline=None)
@given(
    q=st.tuples(angle, st.floats(0, math.pi), angle),
    qd=st.tuples(speed, speed, speed),
    e=st.tuples(*[st.floats(-0.05, 0.05)] * 3),
    ed=st.tuples(*[st.floats(-0.5, 0.5)] * 3),
    acc=st.tuples(*[st.floats(-30.0, 30.0)] * 3),
    ff=st.tuples(*[st.floats(-0.01, 0.01)] * 3),
)
def test_integer_ctc_matches_float_reference(
    robot: Robot,
    q: tuple[float, ...],
    qd: tuple[float, ...],
    e: tuple[float, ...],
    ed: tuple[float, ...],
    acc: tuple[float, ...],
    ff: tuple[float, ...],
) -> None:
    k = constants(robot)
    ctl, ref = Controller(k), Reference(k)
    ctl.position = [round(v * 2**28) for v in q]
    ctl.velocity = [round(v * 2**16) for v in qd]
    ref.position = [ctl.position[j] + round(e[j] * 2**28) for j in range(3)]
    ref.velocity = [ctl.velocity[j] + round(ed[j] * 2**16) for j in range(3)]
    ref.acceleration = [round(v * 2**16) for v in acc]
    ref.torque = [round(v * 2**28) for v in ff]
    tau = [t / 2**28 for t in ctl.computed_torque(ref)]
    # the reference sees exactly the integers the firmware saw
    sensed_q = [v / 2**28 for v in ctl.position]
    sensed_qd = [v / 2**16 for v in ctl.velocity]
    decoded = {
        "p": [v / 2**28 for v in ref.position],
        "v": [v / 2**16 for v in ref.velocity],
        "a": [v / 2**16 for v in ref.acceleration],
        "f": [v / 2**28 for v in ref.torque],
    }
    expected = float_ctc(robot, k, sensed_q, sensed_qd, decoded)
    worst = max(abs(a - b) for a, b in zip(tau, expected, strict=True))
    assert worst <= 1e-3 * MAX_HOLDING_TORQUE, (worst, tau, expected)
    # the drive: current and duty of the float torque by the same rule, written here in float64
    ctl.drive(ctl.torque, ref.velocity)
    a = robot.actuator
    currents, duties = float_drive(a, expected, decoded["v"], sensed_qd)
    driving = 1 / (a.gear_ratio * a.efficiency * a.torque_constant_nm_per_a)  # the larger A per N·m
    for j in range(3):
        assert abs(ctl.current[j] / 2**24 - currents[j]) <= 1.1e-3 * MAX_HOLDING_TORQUE * driving + 1e-6
        assert abs(ctl.duty[j] / 2**15 - duties[j]) <= 1e-3


def float_drive(
    a: Actuator, tau: list[float], motion: list[float], velocity: list[float], epsilon: float = 0.01
) -> tuple[list[float], list[float]]:
    """Currents (A) and duties of the drive in float64: the gearbox law of firmware_sim.motor
    inverted at the reference velocity ω, i = τ/(N·kt·η_eff) with η_eff = η + (1/η − η)·max(0,
    −tanh(sgn(τ)·ω/ε)) (τ/(N·η·kt) driving or holding, τ·η/(N·kt) once the load back-drives the motor
    well beyond ε); then the current and duty limits, the voltage R·i + ke·N·q̇ over the supply."""
    currents, duties = [], []
    for t, w, v in zip(tau, motion, velocity, strict=True):
        n_kt = a.gear_ratio * a.torque_constant_nm_per_a
        eta = a.efficiency
        back = max(0.0, -math.tanh(math.copysign(1.0, t) * w / epsilon)) if t != 0 else 0.0
        i = t / (n_kt * (eta + (1 / eta - eta) * back))
        i = max(-a.current_limit_a, min(a.current_limit_a, i))
        duty = (a.resistance_ohm * i + a.back_emf_v_s_per_rad * a.gear_ratio * v) / a.supply_v
        currents.append(i)
        duties.append(max(-a.max_duty, min(a.max_duty, duty)))
    return currents, duties


@pytest.mark.parametrize(
    ("torque", "motion", "back"),
    [
        (0.02, -0.5, 1.0),  # holding the arm up while it is lowered: back-driven
        (-0.02, 0.5, 1.0),  # braking a joint moving up
        (0.02, 0.5, 0.0),  # driving
        (-0.02, -0.5, 0.0),
        (0.02, 0.0, 0.0),  # holding at rest
        (0.02, -0.009, math.tanh(0.9)),  # within the gearbox law's band: blended as the law blends
        (-0.02, 0.009, math.tanh(0.9)),
        (0.02, 0.009, 0.0),  # driving, however slowly
        (0.02, -0.011, math.tanh(1.1)),
    ],
)
def test_drive_takes_the_gearbox_the_way_power_flows(
    robot: Robot, torque: float, motion: float, back: float
) -> None:
    a = robot.actuator
    k = constants(robot)
    ctl = Controller(k)
    ctl.drive([round(torque * 2**28)] * 3, [round(motion * 2**16)] * 3)
    n_kt, eta = a.gear_ratio * a.torque_constant_nm_per_a, a.efficiency
    expected = torque / (n_kt * (eta + (1 / eta - eta) * back))
    assert ctl.current[0] / 2**24 == pytest.approx(expected, rel=3e-4)  # ε in Q16 and the drive's tanh


def test_holding_torque_at_rest_is_eq_7(robot: Robot) -> None:
    k = constants(robot)
    ctl, ref = Controller(k), Reference(k)
    for t1, t2 in [(0.0, 0.0), (math.pi / 2, 0.0), (0.7, -1.2), (2.5, 2.0)]:
        ctl.position = [0, round(t1 * 2**28), round(t2 * 2**28)]
        ctl.velocity = [0, 0, 0]
        ref.position, ref.velocity, ref.acceleration, ref.torque = (
            list(ctl.position),
            [0] * 3,
            [0] * 3,
            [0] * 3,
        )
        tau = [t / 2**28 for t in ctl.computed_torque(ref)]
        elbow = robot.m2 * robot.g * robot.l2 * math.cos(t1 + t2)
        shoulder = (robot.m1 + robot.m2) * robot.g * robot.l1 * math.cos(t1) + elbow
        assert abs(tau[1] - shoulder) < 1e-6 * MAX_HOLDING_TORQUE * 100 and abs(tau[2] - elbow) < 1e-6 * 3.2


def test_drive_limits_current_and_duty(robot: Robot) -> None:
    k = constants(robot)
    ctl = Controller(k)
    duty = ctl.drive([2**31 - 1, -(2**31), 0], [0, 0, 0])
    assert ctl.current[0] == k.current_limit_q24 and ctl.current[1] == -k.current_limit_q24
    assert abs(duty[0]) <= k.max_duty_q15 and abs(duty[1]) <= k.max_duty_q15 and duty[2] == 0
    assert ctl.saturated & 0b011 == 0b011


raw32 = st.integers(-(2**31), 2**31 - 1)
raw16 = st.integers(-(2**15), 2**15 - 1)


@given(st.tuples(raw32, raw32, raw32), st.tuples(raw16, raw16, raw16), st.tuples(raw16, raw16, raw16))
def test_wire_conversion_truncates_the_protocols_values(
    p: tuple[int, int, int], v: tuple[int, int, int], f: tuple[int, int, int]
) -> None:
    # The reference: the protocol's definition (value = raw × scale) in exact rationals, then the
    # firmware's Q format, truncated towards zero: a change of a wire scale cannot go unnoticed.
    tick, qp, qv, qf = from_wire(7, p, v, f)
    assert tick == 7
    for raw, fixed, kind, bits in (
        *((r, x, ANGLE, 28) for r, x in zip(p, qp, strict=True)),
        *((r, x, VELOCITY, 16) for r, x in zip(v, qv, strict=True)),
        *((r, x, TORQUE, 28) for r, x in zip(f, qf, strict=True)),
    ):
        exact = raw * Fraction(repr(kind.scale)) * 2**bits  # the scale as written, exactly
        assert fixed == math.trunc(exact)


@pytest.mark.parametrize("preset", ["micro-gearmotor", "sts3215"])
@settings(max_examples=60, deadline=None)
@given(turns=st.lists(st.fractions(-1, 1), min_size=3, max_size=3))
def test_every_preset_builds_and_reads_its_encoder_to_a_quarter_count(
    robot: Robot, preset: str, turns: list[Fraction]
) -> None:
    # Every actuator preset of the robot file must give constants that fit the firmware's 32-bit
    # words, and the firmware's angle of an encoder reading must be that count's angle (2π/N a
    # count, in rationals) to well under a count, anywhere in ±1 turn.
    actuator = robot.preset(preset)
    k = build_constants(robot, actuator)
    n = actuator.counts_per_joint_rev
    per_count = 2 * Fraction(math.pi) / n
    counts = [math.floor(t * n) for t in turns]
    ctl = Controller(k)
    ctl.prime(counts)
    for c, angle in zip(counts, ctl.position, strict=True):
        assert abs(Fraction(angle, 1 << 28) - per_count * c) <= per_count / 4
    limit = 1 << 31
    assert all(-limit <= getattr(k, f) < limit for f in ("rad_per_count_qn", "vel_per_count_q24"))


@pytest.mark.parametrize(
    ("change", "names"),
    [
        ({"m1": 500.0}, r"m1·l1² \(mass\.m1, length\.l1\) = 5 kg·m² is beyond the ±0\.125 kg·m²"),
        ({"l2": 30.0}, r"m2·l2² \(mass\.m2, length\.l2\) = 10\.8 kg·m²"),
    ],
)
def test_a_robot_the_firmware_cannot_represent_names_its_parameter(
    robot: Robot, change: dict[str, float], names: str
) -> None:
    """Not a Q format alone: the quantity, the robot file's keys it comes from and the range."""
    import dataclasses
    import re

    from firmware_sim.errors import SimConfigError

    with pytest.raises(SimConfigError) as caught:
        build_constants(dataclasses.replace(robot, **change))
    assert re.search(names, str(caught.value)), str(caught.value)
    assert "Q34" in str(caught.value) and "outside what the firmware represents" in str(caught.value)
