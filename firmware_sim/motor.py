"""The joint actuators: DC motor, gearbox and H-bridge, from a robot-description preset.

Per joint, with duty d (−1..1, limited to ``max_duty``), supply V_s, joint velocity ω and motor
velocity N·ω, the bridge applies V = d·V_s and the winding carries

    i = (V − ke·N·ω) / R

quasi-statically: the electrical time constant L/R (13 µs for the default preset, 190 µs for the
STS3215) is below the plant's 250 µs step, so the current settles within a step; the error of
ignoring L is a lag of L/R in the torque. The gearbox gives τ = N·η·kt·i at the joint (η in both
directions, a simplification). Copper loss is i²·R; an ideal bridge draws d·i from the supply, so
the supply delivers V·i = i²R + ke·N·ω·i per motor, plus the board's quiescent current.

Written as τ = a·d − b·ω with a = N·η·kt·V_s/R and b = N²·η·kt·ke/R, the actuator is a torque
source plus a damping, which is how the plant integrates it inside each RK4 step.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.robot import Actuator

__all__ = ["MotorSample", "Motors"]


@dataclass(frozen=True, slots=True)
class MotorSample:
    """Electrical state of the three motors at one instant."""

    current: tuple[float, float, float]  # A, winding
    copper_w: float  # Σ i²R
    motor_w: float  # Σ V·i, electrical power into the motors
    shaft_w: float  # Σ ke·N·ω·i = Σ kt·i·ω_motor, mechanical power at the motor shafts
    supply_current: float  # A drawn from the supply, quiescent included
    supply_w: float  # V_s × supply current


class Motors:
    """Three identical actuators of one preset."""

    def __init__(self, actuator: Actuator) -> None:
        a = actuator
        self.actuator = a
        k = a.gear_ratio * a.efficiency * a.torque_constant_nm_per_a / a.resistance_ohm
        self.gain = k * a.supply_v  # joint torque per unit duty at rest, N·m
        self.damping = k * a.back_emf_v_s_per_rad * a.gear_ratio  # N·m·s/rad

    def clamp(self, duty: float) -> float:
        m = self.actuator.max_duty
        return m if duty > m else -m if duty < -m else duty

    def torque_and_damping(
        self, duty: tuple[float, float, float]
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(a·d per joint, b per joint): the joint torque is a·d − b·ω."""
        g, b = self.gain, self.damping
        return (g * duty[0], g * duty[1], g * duty[2]), (b, b, b)

    def sample(self, duty: tuple[float, float, float], joint_velocity: tuple[float, ...]) -> MotorSample:
        a = self.actuator
        emf_per = a.back_emf_v_s_per_rad * a.gear_ratio
        currents, copper, motor, shaft, drawn = [], 0.0, 0.0, 0.0, a.quiescent_a
        for d, w in zip(duty, joint_velocity, strict=True):
            volts = d * a.supply_v
            emf = emf_per * w
            i = (volts - emf) / a.resistance_ohm
            currents.append(i)
            copper += i * i * a.resistance_ohm
            motor += volts * i
            shaft += emf * i
            drawn += d * i
        return MotorSample(
            (currents[0], currents[1], currents[2]), copper, motor, shaft, drawn, a.supply_v * drawn
        )
