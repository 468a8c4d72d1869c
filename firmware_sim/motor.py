"""The joint actuators: DC motor, gearbox and H-bridge, from a robot-description preset.

Per joint, with duty d (−1..1, limited to ``max_duty``), supply V_s, joint velocity ω, gear ratio N
and motor velocity N·ω, the bridge applies V = d·V_s and the winding carries

    i = (V − ke·N·ω) / R

quasi-statically: the electrical time constant L/R (13 µs for the default preset, 190 µs for the
STS3215) is below the plant's 250 µs step, so the current settles within a step; the error of
ignoring L is a lag of L/R in the torque.

The gearbox loses the fraction 1 − η of the power that flows *into* it, from whichever side. When
the motor drives the load (shaft power kt·i·N·ω > 0) the joint receives η of it: τ = N·η·kt·i.
When the load back-drives the motor (kt·i·N·ω < 0: gravity lowering the arm against a holding
current, or a joint braking its own inertia) the power enters at the joint and the motor receives
η of it, so kt·i·N·ω = η·τ·ω: τ = N·kt·i/η. Holding at rest (ω = 0) takes the driving form. The
switch is smoothed over the speed ε of the plant's Coulomb friction (tanh(ω/ε), ε = 0.01 rad/s),
so the integrator sees a right-hand side continuous in ω (and in i, since τ → 0 with i)::

    η_eff = η + (1/η − η) · max(0, −tanh(sgn(i)·ω/ε)),    τ = N·kt·i·η_eff

the driving form at ω = 0 and wherever sgn(i)·ω > 0, the back-driven form for sgn(i)·ω ≪ −ε.
The firmware's drive (:meth:`firmware_sim.firmware.controller.Controller.drive`) inverts this same
blend at the reference velocity, and the host's model (:mod:`host.energy`) predicts with it, all
three with ε from :data:`protocol.arm.SMOOTHING_SPEED`.

Powers per joint: copper i²·R; shaft ke·N·ω·i (= kt·i·N·ω, kt = ke in SI units); joint τ·ω =
η_eff × shaft; the gearbox's loss is shaft − joint = (1 − η_eff) × shaft ≥ 0, except in a narrow
band next to rest: for −ε·atanh(η/(1 + η)) < sgn(i)·ω < 0 (|ω| < 0.39·ε for η = 0.6) the power
flows back while η_eff < 1, and the smoothed law gives a slightly negative loss, at most (1 − η)·
|shaft| with |shaft| ≤ ke·N·|i|·|ω| there — the price of a torque continuous through ω = 0 with the
driving form at rest (``tests/test_motor.py`` bounds it). An ideal bridge draws d·i from the
supply, so the supply delivers V·i = i²R + ke·N·ω·i per motor (negative when regenerating), plus
the board's quiescent current.

The joint torque depends on d and ω through this law, so the integrator evaluates it in every RK4
stage (:meth:`Motors.joint_torques`; the compiled kernel in ``_hardware.c`` does the same).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_sim.errors import SimConfigError
from protocol.robot import Actuator

__all__ = ["MotorSample", "Motors"]


@dataclass(frozen=True, slots=True)
class MotorSample:
    """Electrical and mechanical state of the three actuators at one instant."""

    current: tuple[float, float, float]  # A, winding
    torque: tuple[float, float, float]  # N·m at the joints (gearbox output)
    copper_w: float  # Σ i²R
    motor_w: float  # Σ V·i, electrical power into the motors
    shaft_w: float  # Σ ke·N·ω·i = Σ kt·i·ω_motor, mechanical power at the motor shafts
    joint_w: float  # Σ τ·ω, mechanical power the gearboxes deliver to the joints
    supply_current: float  # A drawn from the supply, quiescent included
    supply_w: float  # V_s × supply current


class Motors:
    """Three identical actuators of one preset; ``smoothing_speed`` is ε (rad/s) of the gearbox law,
    the plant's Coulomb smoothing speed. Raises :class:`SimConfigError` for ε ≤ 0 or η outside
    (0, 1]."""

    def __init__(self, actuator: Actuator, smoothing_speed: float) -> None:
        a = actuator
        if not smoothing_speed > 0:
            raise SimConfigError(f"smoothing_speed must be positive, not {smoothing_speed!r} rad/s")
        if not 0 < a.efficiency <= 1:
            raise SimConfigError(f"gearbox efficiency must lie in (0, 1], not {a.efficiency!r}")
        self.actuator = a
        self.smoothing_speed = smoothing_speed
        self.torque_per_amp = a.gear_ratio * a.torque_constant_nm_per_a  # N·kt, N·m/A at the joint
        self.emf_per_rad_s = a.back_emf_v_s_per_rad * a.gear_ratio  # ke·N, V per joint rad/s
        self.backdrive_gain = 1.0 / a.efficiency - a.efficiency  # 1/η − η

    def clamp(self, duty: float) -> float:
        m = self.actuator.max_duty
        return m if duty > m else -m if duty < -m else duty

    def current(self, duty: float, velocity: float) -> float:
        """Winding current (A) at ``duty`` and joint ``velocity`` (rad/s)."""
        a = self.actuator
        return (duty * a.supply_v - self.emf_per_rad_s * velocity) / a.resistance_ohm

    def efficiency(self, current: float, velocity: float) -> float:
        """η_eff of the module's law for a winding ``current`` (A) at joint ``velocity`` (rad/s)."""
        eta = self.actuator.efficiency
        if current == 0.0:
            return eta
        x = (velocity if current > 0.0 else -velocity) / self.smoothing_speed
        return eta + self.backdrive_gain * max(0.0, -math.tanh(x))

    def joint_torques(
        self, duty: tuple[float, float, float], velocity: tuple[float, ...]
    ) -> tuple[float, float, float]:
        """Gearbox output torques (N·m) at ``duty`` and joint ``velocity`` (rad/s)."""
        t = []
        for d, w in zip(duty, velocity, strict=True):
            i = self.current(d, w)
            t.append(self.torque_per_amp * i * self.efficiency(i, w))
        return t[0], t[1], t[2]

    def sample(self, duty: tuple[float, float, float], joint_velocity: tuple[float, ...]) -> MotorSample:
        a = self.actuator
        currents, torques = [], []
        copper, motor, shaft, joint, drawn = 0.0, 0.0, 0.0, 0.0, a.quiescent_a
        for d, w in zip(duty, joint_velocity, strict=True):
            volts = d * a.supply_v
            emf = self.emf_per_rad_s * w
            i = (volts - emf) / a.resistance_ohm
            tau = self.torque_per_amp * i * self.efficiency(i, w)
            currents.append(i)
            torques.append(tau)
            copper += i * i * a.resistance_ohm
            motor += volts * i
            shaft += emf * i
            joint += tau * w
            drawn += d * i
        return MotorSample(
            (currents[0], currents[1], currents[2]),
            (torques[0], torques[1], torques[2]),
            copper,
            motor,
            shaft,
            joint,
            drawn,
            a.supply_v * drawn,
        )
