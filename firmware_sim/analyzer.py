"""A virtual power analyzer after the Yokogawa WT3000 (manual IM 760301-01E), on the supply line.

It samples supply voltage and current at ``sample_rate_hz`` (the real instrument takes ~200 kS/s;
the simulated signals only change at the plant's step, so sampling at that step loses nothing),
quantises each sample with a 16-bit converter spanning the input's peak capability — ±330% of the
range at the crest factor 3 the instrument is set to by default; a peak beyond it is clipped — and
applies a seeded calibration error per range within the instrument's DC power accuracy, ±(0.05% of
reading + 0.1% of range): a gain error of up to ±0.05% and an offset of up to ±0.1% of the power
range, drawn once per range from ``seed`` (systematic, as a real instrument's are).

Ranges: voltage 15, 30, 60, 100, 150, 300, 600, 1000 V; current (the 2 A input element) 5, 10, 20,
50, 100, 200, 500 mA, 1, 2 A; the power range is their product. Auto-range goes up, as the manual's
section 4 states it, after an interval whose RMS exceeded 110% of the range or whose peak exceeded
330% of it (crest factor 3); down after one whose peak stayed below 30% of it and within 125% of the
next lower range. An interval whose peak exceeded 330% of the range — its samples clipped, its energy
under-read — is flagged over-range (the peak over-range indicator). Each update interval (50 ms
default) it publishes the mean power, and it integrates WP = Σ u·i·Δt with WP+ and WP− kept apart.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from firmware_sim.errors import SimConfigError

__all__ = ["AnalyzerConfig", "PowerAnalyzer", "Reading"]

VOLTAGE_RANGES = (15.0, 30.0, 60.0, 100.0, 150.0, 300.0, 600.0, 1000.0)
CURRENT_RANGES = (0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
READING_ACCURACY = 0.0005  # of reading
RANGE_ACCURACY = 0.001  # of range
CREST_FACTOR = 3.0  # the default setting: peaks up to 3.3 × the range are measured (section 4)
PEAK_SPAN = 1.1 * CREST_FACTOR  # the converter's span and the peak over-range level, × range
RANGE_UP = 1.1  # RMS above 110% of the range: range up


@dataclass(frozen=True, slots=True)
class AnalyzerConfig:
    sample_rate_hz: float = 4000.0
    update_interval_s: float = 0.05
    seed: int = 3000
    auto_range: bool = True
    voltage_range: float = 15.0
    current_range: float = 0.5
    keep_readings: int | None = None  # readings kept in :attr:`PowerAnalyzer.readings`; None: all


@dataclass(frozen=True, slots=True)
class Reading:
    """One update: mean power (W) over the interval, integrated energies (J) since reset, the power
    range (W) in use and whether the interval went over range."""

    time_s: float
    power_w: float
    energy_j: float
    energy_pos_j: float
    energy_neg_j: float
    power_range_w: float
    over_range: bool
    auto_range: bool


@dataclass
class PowerAnalyzer:
    config: AnalyzerConfig = field(default_factory=AnalyzerConfig)

    def __post_init__(self) -> None:
        c = self.config
        if c.keep_readings is not None and c.keep_readings < 1:
            raise SimConfigError(f"keep_readings must be at least 1 (or None for all), got {c.keep_readings}")
        self._rng = random.Random(c.seed)
        self._errors: dict[tuple[float, float], tuple[float, float]] = {}
        self.voltage_range = c.voltage_range
        self.current_range = c.current_range
        self.dt = 1.0 / c.sample_rate_hz
        self.samples_per_update = max(1, round(c.update_interval_s * c.sample_rate_hz))
        self.energy = self.energy_pos = self.energy_neg = 0.0
        self.readings: list[Reading] = []
        self._n = 0
        self._sum = 0.0
        self._peak_u = self._peak_i = 0.0
        self._sq_i = 0.0  # Σ i² of the interval, for its RMS
        self._time = 0.0

    def _calibration(self) -> tuple[float, float]:
        key = (self.voltage_range, self.current_range)
        if key not in self._errors:  # drawn once per range, in the order ranges are first used
            gain = self._rng.uniform(-READING_ACCURACY, READING_ACCURACY)
            offset = self._rng.uniform(-RANGE_ACCURACY, RANGE_ACCURACY) * self.power_range
            self._errors[key] = (gain, offset)
        return self._errors[key]

    @property
    def power_range(self) -> float:
        return self.voltage_range * self.current_range

    def accuracy(self, power_w: float) -> float:
        """The instrument's stated DC power accuracy at this reading and range (W)."""
        return READING_ACCURACY * abs(power_w) + RANGE_ACCURACY * self.power_range

    @staticmethod
    def _quantise(x: float, rng: float) -> float:
        step = PEAK_SPAN * rng / 32768
        span = 32767 * step
        return max(-span, min(span, round(x / step) * step))

    def sample(self, voltage: float, current: float) -> Reading | None:
        """Take one sample; returns the reading when an update interval completes."""
        readings = self.sample_block(voltage, (current,))
        return readings[-1] if readings else None

    def sample_block(self, voltage: float, currents: tuple[float, ...]) -> list[Reading]:
        """Samples at a constant supply voltage, one per current; the readings they completed."""
        out: list[Reading] = []
        u = self._quantise(voltage, self.voltage_range)
        peak_u = abs(voltage)
        for current in currents:
            i_range = self.current_range
            step = PEAK_SPAN * i_range / 32768
            span = 32767 * step
            i = round(current / step) * step
            i = span if i > span else -span if i < -span else i
            gain, offset = self._errors.get((self.voltage_range, i_range)) or self._calibration()
            p = u * i * (1.0 + gain) + offset
            self._sum += p
            if peak_u > self._peak_u:
                self._peak_u = peak_u
            a = abs(current)
            if a > self._peak_i:
                self._peak_i = a
            self._sq_i += current * current
            e = p * self.dt
            self.energy += e
            if e >= 0:
                self.energy_pos += e
            else:
                self.energy_neg += e
            self._n += 1
            self._time += self.dt
            if self._n >= self.samples_per_update:
                out.append(self._publish())
                u = self._quantise(voltage, self.voltage_range)
        return out

    def _publish(self) -> Reading:
        rms_u, rms_i = self._peak_u, math.sqrt(self._sq_i / self._n)  # the supply voltage is steady
        # the peak over-range: samples beyond the converter's span were clipped (the RMS beyond 140%
        # that makes the display show -OL- is not flagged: samples within the span integrate exactly)
        over = self._peak_u > PEAK_SPAN * self.voltage_range or self._peak_i > PEAK_SPAN * self.current_range
        reading = Reading(
            self._time, self._sum / self._n, self.energy, self.energy_pos, self.energy_neg,
            self.power_range, over, self.config.auto_range,
        )  # fmt: skip
        self.readings.append(reading)
        keep = self.config.keep_readings
        if keep is not None and len(self.readings) > 2 * keep:  # trimmed now and then: amortised O(1)
            del self.readings[:-keep]
        if self.config.auto_range:
            self.voltage_range = _next_range(VOLTAGE_RANGES, self.voltage_range, self._peak_u, rms_u)
            self.current_range = _next_range(CURRENT_RANGES, self.current_range, self._peak_i, rms_i)
        self._n, self._sum, self._peak_u, self._peak_i, self._sq_i = 0, 0.0, 0.0, 0.0, 0.0
        return reading


def _next_range(ranges: tuple[float, ...], current: float, peak: float, rms: float) -> float:
    k = ranges.index(current)
    if (rms > RANGE_UP * current or peak > PEAK_SPAN * current) and k + 1 < len(ranges):
        return ranges[k + 1]
    if k > 0 and peak < 0.3 * current and peak < 1.25 * ranges[k - 1]:
        return ranges[k - 1]
    return current
