"""The arm's dynamics against an independent symbolic Lagrangian (sympy) and conservation of energy.

The reference below knows only the Cartesian positions of the two point masses (eq. 1) and
Newtonian energy; sympy forms KE and PE and the Euler–Lagrange equations from them. It shares no
code or formula with firmware_sim.plant.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_sim.plant import ArmParameters, ArmPlant
from host.powermap import holding_torques
from protocol.robot import Robot


@functools.cache
def symbolic_inverse_dynamics() -> Callable[..., np.ndarray]:
    """τ(q, q̇, q̈, params) from d/dt ∂L/∂q̇ − ∂L/∂q, derived by sympy from the Cartesian kinematics."""
    t = sp.symbols("t")
    m1, m2, l1, l2, g, j0, j1, j2 = sp.symbols("m1 m2 l1 l2 g j0 j1 j2", real=True)
    th = [sp.Function(f"th{k}")(t) for k in range(3)]
    reach1 = l1 * sp.cos(th[1])
    reach2 = reach1 + l2 * sp.cos(th[1] + th[2])
    r1 = sp.Matrix([sp.cos(th[0]) * reach1, sp.sin(th[0]) * reach1, l1 * sp.sin(th[1])])
    r2 = sp.Matrix(
        [sp.cos(th[0]) * reach2, sp.sin(th[0]) * reach2, l1 * sp.sin(th[1]) + l2 * sp.sin(th[1] + th[2])]
    )
    v1, v2 = r1.diff(t), r2.diff(t)
    rotors = [j0, j1, j2]
    ke = (m1 * v1.dot(v1) + m2 * v2.dot(v2) + sum(j * th[k].diff(t) ** 2 for k, j in enumerate(rotors))) / 2
    pe = g * (m1 * r1[2] + m2 * r2[2])
    lagrangian = ke - pe
    q, qd, qdd = sp.symbols("q0:3"), sp.symbols("qd0:3"), sp.symbols("qdd0:3")
    subs = {}
    for k in range(3):
        subs[th[k].diff(t, 2)] = qdd[k]
    for k in range(3):
        subs[th[k].diff(t)] = qd[k]
    for k in range(3):
        subs[th[k]] = q[k]
    tau = [(sp.diff(lagrangian.diff(th[k].diff(t)), t) - lagrangian.diff(th[k])).subs(subs) for k in range(3)]
    return sp.lambdify((q, qd, qdd, (m1, m2, l1, l2, g, j0, j1, j2)), tau, "math")


PARAMS = ArmParameters(m1=0.012, m2=0.012, l1=0.1, l2=0.07, g=9.81, rotor_inertia=(1e-4, 2e-4, 3e-4))
angles = st.floats(-math.pi, math.pi)
speeds = st.floats(-5.0, 5.0)


@settings(max_examples=150, deadline=None)
@given(
    st.tuples(angles, angles, angles), st.tuples(speeds, speeds, speeds), st.tuples(speeds, speeds, speeds)
)
def test_dynamics_match_an_independent_lagrangian(q: tuple[float, ...], qd: tuple[float, ...],
                                                   qdd: tuple[float, ...]) -> None:  # fmt: skip
    p = PARAMS
    ours = np.array(ArmPlant(p).inverse_dynamics(q, qd, qdd))
    reference = np.array(
        symbolic_inverse_dynamics()(q, qd, qdd, (p.m1, p.m2, p.l1, p.l2, p.g, *p.rotor_inertia))
    )
    # 1e-12 relative to the torque scale of this arm (its largest holding torque, 0.032 N·m)
    assert np.max(np.abs(ours - reference)) <= 1e-12 * max(0.0318, float(np.max(np.abs(reference))))


@given(angles, angles)
def test_holding_torques_are_eq_7(robot: Robot, t1: float, t2: float) -> None:
    plant = ArmPlant(ArmParameters.of(robot, arm_only=True))
    _, g1, g2 = plant.gravity((0.0, t1, t2))
    e1, e2 = holding_torques(robot, np.float64(t1), np.float64(t2))
    assert abs(g1 - float(e1)) < 1e-15 and abs(g2 - float(e2)) < 1e-15
    # at rest, the torque that holds the arm still is G
    assert plant.inverse_dynamics((0.3, t1, t2), (0, 0, 0), (0, 0, 0))[1:] == pytest.approx(
        (g1, g2), abs=1e-16
    )


def test_passive_frictionless_plant_conserves_energy() -> None:
    plant = ArmPlant(PARAMS)
    state = (0.1, 0.4, -0.8, 1.5, -2.0, 3.0)
    floor = PARAMS.g * (PARAMS.m1 * PARAMS.l1 + PARAMS.m2 * (PARAMS.l1 + PARAMS.l2))  # PE ≥ −floor

    def total(s: tuple[float, ...]) -> float:
        ke, pe = plant.energy(s)  # type: ignore[arg-type]
        return ke + pe + floor

    e0 = total(state)
    worst = 0.0
    for _ in range(8000):  # 2 s at the plant's 4 kHz
        state = plant.step(state, (0.0, 0.0, 0.0), 2.5e-4, friction=False)  # type: ignore[arg-type]
        worst = max(worst, abs(total(state) - e0) / e0)
    assert worst <= 1e-8, worst


def test_integration_rate_is_converged() -> None:
    """The 4 kHz RK4 the rig uses agrees with a 40 kHz run to far below the encoder's resolution."""
    plant = ArmPlant(ArmParameters(0.012, 0.012, 0.1, 0.07, 9.81, (1e-4,) * 3, (1e-3,) * 3, (2e-3,) * 3))
    tau = (0.001, 0.02, -0.005)
    fine = coarse = (0.0, 0.2, 0.5, 0.0, 0.0, 0.0)
    for _ in range(4000):  # 1 s
        coarse = plant.step(coarse, tau, 2.5e-4)  # type: ignore[arg-type]
        for _ in range(10):
            fine = plant.step(fine, tau, 2.5e-5)  # type: ignore[arg-type]
    assert max(abs(a - b) for a, b in zip(coarse[:3], fine[:3], strict=True)) < 1e-7  # rad
