"""The arm's dynamics: a 3-DOF point-mass manipulator (base yaw θ0, shoulder θ1, elbow θ2), in float64.

One model for both sides, beside the robot description it is built from: the simulator's plant
(:mod:`firmware_sim.plant`, which integrates it) and the host's analyses of the paper
(:mod:`host.paper`) use it; the C kernel and a symbolic Lagrangian (the tests) are its checks.

Derivation (Lagrange; written here, not copied from the paper's Appendix, whose Coriolis terms are
wrong). Point mass m1 at the elbow, m2 at the end effector. With ρ = l1 cos θ1 + l2 cos(θ1+θ2) the
horizontal reach and z = l1 sin θ1 + l2 sin(θ1+θ2) the height of m2::

    KE = ½ m1 l1² (θ̇1² + cos²θ1 θ̇0²)
       + ½ m2 (l1² θ̇1² + l2² (θ̇1+θ̇2)² + 2 l1 l2 cos θ2 θ̇1 (θ̇1+θ̇2) + ρ² θ̇0²)
    PE = g (m1 l1 sin θ1 + m2 z)

so KE = ½ q̇ᵀ M(q) q̇ with M block-diagonal::

    M00 = m1 l1² cos²θ1 + m2 ρ²
    M11 = m1 l1² + m2 (l1² + l2² + 2 l1 l2 cos θ2),  M12 = M21 = m2 (l2² + l1 l2 cos θ2),  M22 = m2 l2²

The Coriolis/centrifugal vector C_i = Σ_jk Γ_ijk q̇j q̇k with Γ_ijk = ½(∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i),
using ∂M00/∂θ1 = −m1 l1² sin 2θ1 − 2 m2 ρ z, ∂M00/∂θ2 = −2 m2 ρ l2 sin(θ1+θ2), ∂M11/∂θ2 = −2 m2 l1 l2 sin θ2,
∂M12/∂θ2 = −m2 l1 l2 sin θ2::

    C0 = ∂M00/∂θ1 θ̇0 θ̇1 + ∂M00/∂θ2 θ̇0 θ̇2
    C1 = −½ ∂M00/∂θ1 θ̇0² + ∂M11/∂θ2 θ̇1 θ̇2 + ∂M12/∂θ2 θ̇2²
    C2 = −½ ∂M00/∂θ2 θ̇0² − ½ ∂M11/∂θ2 θ̇1²

and G = ∂PE/∂q: G0 = 0, G1 = g (m1 l1 cos θ1 + m2 (l1 cos θ1 + l2 cos(θ1+θ2))), G2 = g m2 l2 cos(θ1+θ2),
which at rest are the paper's eq. 7. The tests check all of it against an independent numerical
Lagrangian built from the Cartesian kinematics alone, and against conservation of KE + PE.

Equation of motion: (M(q) + J_r) q̈ + C(q, q̇) + G(q) + τ_friction(q̇) = τ, where J_r is the rotor
inertia reflected through each gearbox (constant, diagonal) and τ the gearbox output torques (a
function of the motors' duties and q̇: :mod:`firmware_sim.motor`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from protocol.robot import Actuator, Robot

__all__ = [
    "SMOOTHING_SPEED",
    "ArmDynamics",
    "ArmParameters",
    "Drive",
    "State",
    "coriolis_scale",
    "planar_gravity",
    "planar_mass",
]

State = tuple[float, float, float, float, float, float]  # θ0, θ1, θ2, θ̇0, θ̇1, θ̇2
Drive = Callable[[tuple[float, ...]], tuple[float, float, float]]  # joint velocities → torques

SMOOTHING_SPEED = 0.01
"""rad/s over which the plant smooths its two kinks at rest by tanh(ω/ε): Coulomb friction's sign and
the gearbox law's passage from driving to back-driven (:mod:`firmware_sim.motor`). The host's energy
model and the firmware's drive (its constant ``gearbox_speed_q16``) take theirs from here."""


@dataclass(frozen=True, slots=True)
class ArmParameters:
    """Masses (kg), lengths (m), gravity (m/s²), reflected rotor inertia per joint (kg·m²) and joint
    friction: viscous (N·m·s/rad) and Coulomb (N·m, smoothed over ``coulomb_speed`` rad/s)."""

    m1: float
    m2: float
    l1: float
    l2: float
    g: float
    rotor_inertia: tuple[float, float, float] = (0.0, 0.0, 0.0)
    viscous: tuple[float, float, float] = (0.0, 0.0, 0.0)
    coulomb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    coulomb_speed: float = SMOOTHING_SPEED

    @classmethod
    def of(cls, robot: Robot, actuator: Actuator | None = None, *, arm_only: bool = False) -> ArmParameters:
        """The parameters of ``robot`` driven by ``actuator`` (default: the robot's): every joint's
        reflected rotor inertia and friction from it; with ``arm_only``, the point masses alone (no
        rotor inertia, no friction)."""
        if arm_only:
            return cls(robot.m1, robot.m2, robot.l1, robot.l2, robot.g)
        a = robot.actuator if actuator is None else actuator
        jr = a.reflected_inertia
        return cls(
            robot.m1,
            robot.m2,
            robot.l1,
            robot.l2,
            robot.g,
            (jr, jr, jr),
            (a.viscous_nm_s_per_rad,) * 3,
            (a.coulomb_nm,) * 3,
        )


# The shoulder and elbow's terms, written once for a float or for an array of samples (numpy's, as the
# host's energy model passes them): the plant's ArmDynamics evaluates them at one state, the host's
# model vectorised over a trajectory (θ0 at rest), with the same arithmetic in the same order.


def planar_mass(p: ArmParameters, c2: Any) -> tuple[Any, Any, Any]:
    """(M11, M12, M22) of the arm alone (no rotor inertia), from cos θ2, kg·m²."""
    m11 = p.m1 * p.l1 * p.l1 + p.m2 * (p.l1 * p.l1 + p.l2 * p.l2 + 2.0 * p.l1 * p.l2 * c2)
    m12 = p.m2 * (p.l2 * p.l2 + p.l1 * p.l2 * c2)
    return m11, m12, p.m2 * p.l2 * p.l2


def planar_gravity(p: ArmParameters, c1: Any, c12: Any) -> tuple[Any, Any]:
    """(G1, G2), the holding torques of the paper's eq. 7, from cos θ1 and cos(θ1 + θ2), N·m."""
    elbow = p.m2 * p.g * p.l2 * c12
    return (p.m1 + p.m2) * p.g * p.l1 * c1 + elbow, elbow


def coriolis_scale(p: ArmParameters, s2: Any) -> Any:
    """h = m2·l1·l2·sin θ2, from sin θ2: with θ̇0 = 0, C1 = −h (2 θ̇1 θ̇2 + θ̇2²) and C2 = h θ̇1²."""
    return p.m2 * p.l1 * p.l2 * s2


class ArmDynamics:
    """The arm's equation of motion: mass matrix, Coriolis and gravity torques, friction, inverse and
    forward dynamics, energy."""

    def __init__(self, params: ArmParameters) -> None:
        self.p = params

    def mass_matrix(self, q: tuple[float, ...] | list[float]) -> tuple[float, float, float, float]:
        """(M00, M11, M12, M22) of the arm alone (without rotor inertia)."""
        p = self.p
        c1, c2, c12 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
        rho = p.l1 * c1 + p.l2 * c12
        m00 = p.m1 * p.l1 * p.l1 * c1 * c1 + p.m2 * rho * rho
        m11, m12, m22 = planar_mass(p, c2)
        return m00, m11, m12, m22

    def coriolis(
        self, q: tuple[float, ...] | list[float], qd: tuple[float, ...] | list[float]
    ) -> tuple[float, float, float]:
        p = self.p
        s1, c1 = math.sin(q[1]), math.cos(q[1])
        s2 = math.sin(q[2])
        s12, c12 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        rho = p.l1 * c1 + p.l2 * c12
        z = p.l1 * s1 + p.l2 * s12
        d00_1 = -p.m1 * p.l1 * p.l1 * 2.0 * s1 * c1 - 2.0 * p.m2 * rho * z
        d00_2 = -2.0 * p.m2 * rho * p.l2 * s12
        d11_2 = -2.0 * p.m2 * p.l1 * p.l2 * s2
        d12_2 = -p.m2 * p.l1 * p.l2 * s2
        w0, w1, w2 = qd
        return (
            d00_1 * w0 * w1 + d00_2 * w0 * w2,
            -0.5 * d00_1 * w0 * w0 + d11_2 * w1 * w2 + d12_2 * w2 * w2,
            -0.5 * d00_2 * w0 * w0 - 0.5 * d11_2 * w1 * w1,
        )

    def gravity(self, q: tuple[float, ...] | list[float]) -> tuple[float, float, float]:
        """G(q): the holding torques (eq. 7 for θ1, θ2), N·m."""
        g1, g2 = planar_gravity(self.p, math.cos(q[1]), math.cos(q[1] + q[2]))
        return 0.0, g1, g2

    def friction(self, qd: tuple[float, ...] | list[float]) -> tuple[float, float, float]:
        p = self.p
        eps = p.coulomb_speed
        return tuple(  # type: ignore[return-value]
            p.viscous[j] * qd[j] + p.coulomb[j] * math.tanh(qd[j] / eps) for j in range(3)
        )

    def inverse_dynamics(self, q: list[float] | tuple[float, ...], qd: list[float] | tuple[float, ...],
                         qdd: list[float] | tuple[float, ...]) -> tuple[float, float, float]:  # fmt: skip
        """τ = (M + J_r) q̈ + C + G (no friction): the torques that produce ``qdd``."""
        m00, m11, m12, m22 = self.mass_matrix(q)
        jr = self.p.rotor_inertia
        c, g = self.coriolis(q, qd), self.gravity(q)
        return (
            (m00 + jr[0]) * qdd[0] + c[0] + g[0],
            (m11 + jr[1]) * qdd[1] + m12 * qdd[2] + c[1] + g[1],
            m12 * qdd[1] + (m22 + jr[2]) * qdd[2] + c[2] + g[2],
        )

    def acceleration(
        self, state: State, tau: tuple[float, float, float], friction: bool = True, drive: Drive | None = None
    ) -> tuple[float, float, float]:
        """q̈ from the equation of motion for joint torques ``tau`` plus ``drive(q̇)`` (N·m; the
        drive is how voltage-driven motors enter, see :mod:`firmware_sim.motor`)."""
        q, qd = state[:3], state[3:]
        m00, m11, m12, m22 = self.mass_matrix(q)
        jr = self.p.rotor_inertia
        m00 += jr[0]
        m11 += jr[1]
        m22 += jr[2]
        c, g = self.coriolis(q, qd), self.gravity(q)
        f = self.friction(qd) if friction else (0.0, 0.0, 0.0)
        u = drive(qd) if drive is not None else (0.0, 0.0, 0.0)
        r0 = tau[0] + u[0] - c[0] - g[0] - f[0]
        r1 = tau[1] + u[1] - c[1] - g[1] - f[1]
        r2 = tau[2] + u[2] - c[2] - g[2] - f[2]
        det = m11 * m22 - m12 * m12
        return r0 / m00, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def energy(self, state: State) -> tuple[float, float]:
        """(KE, PE) in J, the arm's and the rotors'; PE is zero with both links horizontal."""
        q, qd = state[:3], state[3:]
        m00, m11, m12, m22 = self.mass_matrix(q)
        jr = self.p.rotor_inertia
        w0, w1, w2 = qd
        ke = 0.5 * (
            (m00 + jr[0]) * w0 * w0 + (m11 + jr[1]) * w1 * w1 + 2 * m12 * w1 * w2 + (m22 + jr[2]) * w2 * w2
        )
        p = self.p
        z1 = p.l1 * math.sin(q[1])
        pe = p.g * (p.m1 * z1 + p.m2 * (z1 + p.l2 * math.sin(q[1] + q[2])))
        return ke, pe
