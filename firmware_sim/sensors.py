"""Sensors the firmware reads: quantised encoders and a current ADC.

The encoder counts ``encoder_counts_per_rev`` per revolution of the motor (default preset: 4096 on
the motor shaft, × gear ratio 100 = 409,600 counts per joint revolution, 15 µrad) or of the output
(STS3215: a 12-bit magnetic encoder at the joint, 1.5 mrad). It reports whole counts, floor of the
true angle: a joint resting a hair below a limit reads a whole count below it, one reason the
device accepts setpoints a tolerance beyond its limits (:mod:`protocol.limits`). The current ADC
has ``current_adc_bits`` over ±``current_adc_range_a``, rounding, and clips at full scale.
"""

from __future__ import annotations

import math

from protocol.robot import Actuator

__all__ = ["CurrentAdc", "Encoders"]


class Encoders:
    def __init__(self, actuator: Actuator) -> None:
        self.counts_per_rad = actuator.counts_per_joint_rev / (2 * math.pi)

    def read(self, joint_angles: tuple[float, ...]) -> list[int]:
        k = self.counts_per_rad
        return [math.floor(a * k) for a in joint_angles]


class CurrentAdc:
    def __init__(self, actuator: Actuator) -> None:
        self.full_scale = (1 << (actuator.current_adc_bits - 1)) - 1
        self.per_count = actuator.current_adc_range_a / (1 << (actuator.current_adc_bits - 1))

    def read(self, currents: tuple[float, ...]) -> list[int]:
        fs = self.full_scale
        return [max(-fs - 1, min(fs, round(i / self.per_count))) for i in currents]
