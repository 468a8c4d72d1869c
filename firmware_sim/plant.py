"""The simulated arm: the arm's dynamics (:mod:`protocol.arm`, where the derivation is) integrated
by classical RK4 with the input held over a step.

Equation of motion: (M(q) + J_r) q̈ + C(q, q̇) + G(q) + τ_friction(q̇) = τ, where J_r is the rotor
inertia reflected through each gearbox (constant, diagonal) and τ the gearbox output torques (a
function of the motors' duties and q̇: :mod:`firmware_sim.motor`).
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.arm import ArmDynamics, ArmParameters, Drive, State

__all__ = ["ArmParameters", "ArmPlant", "ArmState"]


@dataclass(slots=True)
class ArmState:
    """Joint angles (rad) and velocities (rad/s)."""

    q: list[float]
    qd: list[float]


class ArmPlant(ArmDynamics):
    """The arm's dynamics (:class:`~protocol.arm.ArmDynamics`) and its integrator (classical RK4 with
    the input held over a step)."""

    # --- integration --------------------------------------------------------------------------------

    def step(
        self,
        state: State,
        tau: tuple[float, float, float],
        dt: float,
        friction: bool = True,
        drive: Drive | None = None,
    ) -> State:
        """One classical RK4 step of ``dt`` seconds with ``tau`` held (zero-order hold) and the
        velocity-dependent ``drive(q̇)`` (N·m) evaluated at every stage."""

        def acc(s: State, t: tuple[float, float, float], f: bool) -> tuple[float, float, float]:
            return self.acceleration(s, t, f, drive)

        q0, q1, q2, w0, w1, w2 = state
        a = acc(state, tau, friction)
        h = 0.5 * dt
        s2 = (q0 + h * w0, q1 + h * w1, q2 + h * w2, w0 + h * a[0], w1 + h * a[1], w2 + h * a[2])
        b = acc(s2, tau, friction)
        s3 = (q0 + h * s2[3], q1 + h * s2[4], q2 + h * s2[5], w0 + h * b[0], w1 + h * b[1], w2 + h * b[2])
        c = acc(s3, tau, friction)
        s4 = (
            q0 + dt * s3[3],
            q1 + dt * s3[4],
            q2 + dt * s3[5],
            w0 + dt * c[0],
            w1 + dt * c[1],
            w2 + dt * c[2],
        )
        d = acc(s4, tau, friction)
        k = dt / 6.0
        return (
            q0 + k * (w0 + 2 * s2[3] + 2 * s3[3] + s4[3]),
            q1 + k * (w1 + 2 * s2[4] + 2 * s3[4] + s4[4]),
            q2 + k * (w2 + 2 * s2[5] + 2 * s3[5] + s4[5]),
            w0 + k * (a[0] + 2 * b[0] + 2 * c[0] + d[0]),
            w1 + k * (a[1] + 2 * b[1] + 2 * c[1] + d[1]),
            w2 + k * (a[2] + 2 * b[2] + 2 * c[2] + d[2]),
        )
