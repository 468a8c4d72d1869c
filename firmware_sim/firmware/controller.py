"""The control ISR and its reference generator: integers only (a test parses this file and fails on
any float literal, true division or float function).

Every tick the ISR (:meth:`Controller.isr`) takes the reference of this tick from
:class:`Reference`, samples the encoders, estimates velocity (its filter's lag made up at the
reference's acceleration), computes the computed-torque law

    τ = M(q) (q̈d + Kd (q̇d − q̇) + Kp (qd − q)) + C(q, q̇) + G(q) + τ_ff

with M including the rotors' reflected inertia, and turns τ into a current (through the gearbox's
efficiency the way power flows, blended over ε as the gearbox law is: :meth:`Controller.drive`), a
voltage (resistive drop plus back-EMF) and a PWM duty within the current and duty limits. Q formats: see
:mod:`firmware_sim.firmware.constants`. Joint order: θ0 (base yaw), θ1 (shoulder), θ2 (elbow).
"""

from __future__ import annotations

from collections import deque

from firmware_sim.firmware.constants import (
    WIRE_ANGLE_PER_RAD,
    WIRE_TORQUE_PER_NM,
    WIRE_VELOCITY_PER_RAD_S,
    FirmwareConstants,
)
from firmware_sim.firmware.fixedpoint import angle_to_turn, cos_q30, div, mul, sat32, sin_q30, wrap32

__all__ = [
    "BLEND_SPAN",
    "QUEUE_CAPACITY",
    "TICK_LIMIT",
    "Controller",
    "FixedSetpoint",
    "Reference",
    "backdrive_blend_q16",
]

# A setpoint in firmware units: (target tick, positions Q28, velocities Q16, torque feed-forwards Q28).
FixedSetpoint = tuple[int, tuple[int, int, int], tuple[int, int, int], tuple[int, int, int]]
Vector = list[int]

QUEUE_CAPACITY = 32
"""Setpoints the reference holds: the device endpoint's FIFO depth (``DeviceConfig.fifo_depth``).
Every setpoint the reference holds is one the FIFO holds, so the endpoint's FIFO_OVERFLOW refusal
keeps it from filling; a push beyond it raises (the C firmware's queue is this size)."""
TICK_LIMIT = 1 << 62
"""Ticks lie in [−TICK_LIMIT, TICK_LIMIT): the C firmware's int64 tick arithmetic stays exact there (a
1 kHz counter from 0 reaches 2⁶² in 1.46e8 years)."""
BLEND_SPAN = 5
"""Back-driving speeds at or beyond ``BLEND_SPAN``·ε take the back-driven form whole (tanh(5) is 1
within 9.1e-5)."""


def backdrive_blend_q16(speed_q16: int, eps_q16: int) -> int:
    """tanh(v/ε) in Q16 for a back-driving speed 0 ≤ v < :data:`BLEND_SPAN`·ε (both Q16 rad/s,
    ε > 0): the [7/6] Padé approximant of Lambert's continued fraction,
    x(135135 + 17325x² + 378x⁴ + x⁶) / (135135 + 62370x² + 3150x⁴ + 28x⁶), x = v/ε in Q16, within
    1.0e-4 of tanh on [0, 5] and increasing there. Bounds: x < 5·2¹⁶, so x⁶ < 2³⁰ and the
    numerator x·(…) < 2⁵⁵."""
    x = div(speed_q16 * (1 << 16), eps_q16)
    x2 = mul(x, x, 16)
    x4 = mul(x2, x2, 16)
    x6 = mul(x4, x2, 16)
    one = 1 << 16
    num = x * (135135 * one + 17325 * x2 + 378 * x4 + x6)
    den = 135135 * one + 62370 * x2 + 3150 * x4 + 28 * x6
    return div(num, den)


def from_wire(target_tick: int, position_urad: tuple[int, ...], velocity_mrad_s: tuple[int, ...],
              torque_1e5: tuple[int, ...]) -> FixedSetpoint:  # fmt: skip
    """A setpoint's raw wire integers (the protocol's scales: angle, velocity, torque) in firmware
    units, truncated towards zero (exact: :meth:`Reference.push` saturates them into 32 bits)."""
    p, v, f = position_urad, velocity_mrad_s, torque_1e5
    a, w, t = WIRE_ANGLE_PER_RAD, WIRE_VELOCITY_PER_RAD_S, WIRE_TORQUE_PER_NM
    return (
        target_tick,
        (div(p[0] << 28, a), div(p[1] << 28, a), div(p[2] << 28, a)),
        (div(v[0] << 16, w), div(v[1] << 16, w), div(v[2] << 16, w)),
        (div(f[0] << 28, t), div(f[1] << 28, t), div(f[2] << 28, t)),
    )


class Reference:
    """Where the arm should be at each tick, from the setpoints received.

    Between two setpoints it interpolates linearly (position and velocity; the acceleration is the
    velocity step over the interval); past the last one it extrapolates by its velocity; when told
    to :meth:`hold` it decelerates from the current reference at the hold deceleration to rest and
    stays there (the controller keeps compensating gravity).

    Its words are 32-bit: a setpoint's fields and a start position are saturated into int32 (±8 rad,
    beyond every joint limit). It holds at most :data:`QUEUE_CAPACITY` setpoints, and the ticks it
    is updated to never go back (the ISR's counter): so the previous setpoint's tick t0 ≤ tick < t1,
    the next one's, and every interpolated value lies between its two ends. Each rule is one the C
    firmware needs for exact 64-bit arithmetic; a call that breaks one raises ValueError and changes
    nothing.
    """

    def __init__(self, k: FirmwareConstants) -> None:
        self.k = k
        self.queue: deque[FixedSetpoint] = deque()
        self.previous: FixedSetpoint | None = None
        self.holding = True
        self.position: Vector = [0, 0, 0]
        self.velocity: Vector = [0, 0, 0]
        self.acceleration: Vector = [0, 0, 0]
        self.torque: Vector = [0, 0, 0]
        self.tick = -TICK_LIMIT  # the last tick updated to

    def start_at(self, position_q28: Vector) -> None:
        """Hold still at ``position_q28`` (power-up, enable)."""
        self.position = [sat32(p) for p in position_q28]
        self.velocity = [0, 0, 0]
        self.acceleration = [0, 0, 0]
        self.torque = [0, 0, 0]
        self.queue.clear()
        self.previous = None
        self.holding = True

    @property
    def queued(self) -> int:
        return len(self.queue)

    def due(self, tick: int) -> int:
        """How many queued setpoints :meth:`update` at ``tick`` would take (target tick ≤ tick)."""
        n = 0
        for target, _, _, _ in self.queue:
            if target > tick:
                break
            n += 1
        return n

    def push(self, setpoint: FixedSetpoint) -> None:
        """Queue ``setpoint``, its fields saturated to int32. Raises ValueError when
        :data:`QUEUE_CAPACITY` are queued, or for a target tick outside ±:data:`TICK_LIMIT`."""
        t, p, v, f = setpoint
        if len(self.queue) >= QUEUE_CAPACITY:
            raise ValueError(f"the reference's setpoint queue is full ({QUEUE_CAPACITY} setpoints)")
        if not -TICK_LIMIT <= t < TICK_LIMIT:
            raise ValueError(f"target tick {t} is outside [-2^62, 2^62)")
        self.queue.append(
            (
                t,
                (sat32(p[0]), sat32(p[1]), sat32(p[2])),
                (sat32(v[0]), sat32(v[1]), sat32(v[2])),
                (sat32(f[0]), sat32(f[1]), sat32(f[2])),
            )
        )
        self.holding = False

    def hold(self) -> None:
        """Stop following setpoints: decelerate to rest and hold."""
        self.queue.clear()
        self.previous = None
        self.holding = True
        self.torque = [0, 0, 0]

    def update(self, tick: int) -> None:
        """The reference of ``tick`` into position/velocity/acceleration/torque. Raises ValueError for
        a tick before the last one updated to, or at or beyond :data:`TICK_LIMIT`."""
        if not self.tick <= tick < TICK_LIMIT:
            raise ValueError(
                f"tick {tick} is before tick {self.tick}, the last the reference was updated to"
                if tick < self.tick
                else f"tick {tick} is outside [-2^62, 2^62)"
            )
        self.tick = tick
        if self.holding:
            self._decelerate()
            return
        queue = self.queue
        while queue and queue[0][0] <= tick:
            self.previous = queue.popleft()
        prev = self.previous
        rate = self.k.rate_hz
        if prev is None:  # the first setpoint is still ahead: go there from where the reference is
            if not queue:
                self._decelerate()
                return
            prev = self.previous = (tick - 1, tuple(self.position), tuple(self.velocity), (0, 0, 0))  # type: ignore[assignment]
            assert prev is not None
        t0, p0, v0, f0 = prev
        if queue:
            t1, p1, v1, _ = queue[0]
            span, done = t1 - t0, tick - t0
            for j in range(3):
                self.position[j] = p0[j] + div((p1[j] - p0[j]) * done, span)
                self.velocity[j] = v0[j] + div((v1[j] - v0[j]) * done, span)
                self.acceleration[j] = sat32(div((v1[j] - v0[j]) * rate, span))
                self.torque[j] = f0[j]
        else:  # late: extrapolate by the last velocity
            late = tick - t0
            for j in range(3):
                self.position[j] = sat32(p0[j] + div(v0[j] * late << 12, rate))
                self.velocity[j] = v0[j]
                self.acceleration[j] = 0
                self.torque[j] = f0[j]

    def _decelerate(self) -> None:
        step = self.k.hold_decel_q16_per_tick
        rate = self.k.rate_hz
        for j in range(3):
            v = self.velocity[j]
            if v > step:
                self.velocity[j], self.acceleration[j] = v - step, -step * rate
            elif v < -step:
                self.velocity[j], self.acceleration[j] = v + step, step * rate
            else:
                self.velocity[j], self.acceleration[j] = 0, 0
            self.position[j] = sat32(self.position[j] + div(self.velocity[j] << 12, rate))


class Controller:
    """The control ISR: encoders in, PWM duties out, all state in integers."""

    def __init__(self, k: FirmwareConstants) -> None:
        self.k = k
        self.counts: Vector = [0, 0, 0]
        self.position: Vector = [0, 0, 0]  # Q28 rad
        self.velocity: Vector = [0, 0, 0]  # Q16 rad/s
        self._velocity_q24: Vector = [0, 0, 0]
        self.torque: Vector = [0, 0, 0]  # Q28 N·m
        self.current: Vector = [0, 0, 0]  # Q24 A, commanded
        self.duty: Vector = [0, 0, 0]  # Q15
        self.saturated = 0  # bit j: joint j hit its current or duty limit this tick

    def prime(self, counts: Vector) -> None:
        """Take the first encoder reading without a velocity step."""
        self.counts = [wrap32(c) for c in counts]
        self.position = [sat32((c * self.k.rad_per_count_qn) >> self.k.position_shift) for c in self.counts]
        self._velocity_q24 = [0, 0, 0]
        self.velocity = [0, 0, 0]

    def sense(self, counts: Vector, acceleration: Vector | None = None) -> None:
        """Positions from the encoders; velocities by differencing and a first-order filter, advanced
        by the lag they have at ``acceleration`` (Q16 rad/s², the reference's: what the arm is
        being made to do), if given.

        A count step over a tick is the velocity of half a tick ago, and the filter
        f += (x − f)/2^s trails a ramp by 2^s − 1 ticks: under an acceleration a the estimate lags
        by a·(2^s − ½) ticks (0.07 rad/s at 20 rad/s², s = 2, 1 kHz). Left in, that lag reaches both
        the damping term of the law and the back-EMF the drive adds, and the two do not cancel:
        the arm lags its path by more than the loop's ωn² accounts for (the optimal motion
        (129°, 35°) → (61°, 151°), whose elbow accelerates at 20 rad/s², lagged 1.0° against its
        0.69° tracking bound)."""
        k = self.k
        shift = k.vel_filter_shift
        lag_half_ticks = (2 << shift) - 1  # 2·(2^s − ½)
        for j in range(3):
            c = wrap32(counts[j])
            step = wrap32(c - self.counts[j])
            self.counts[j] = c
            self.position[j] = sat32((c * k.rad_per_count_qn) >> k.position_shift)
            f = self._velocity_q24[j]
            f = sat32(f + ((sat32(step * k.vel_per_count_q24) - f) >> shift))
            self._velocity_q24[j] = f
            v = f >> 8
            if acceleration is not None:
                v = sat32(v + div(acceleration[j] * lag_half_ticks, 2 * k.rate_hz))
            self.velocity[j] = v

    def computed_torque(self, ref: Reference) -> Vector:
        """τ (Q28 N·m) of the computed-torque law for the reference of this tick."""
        k = self.k
        p, v = self.position, self.velocity
        a = [
            sat32(ref.acceleration[j] + mul(k.kd_q16, ref.velocity[j] - v[j], 16)
                  + mul(k.kp_q16, ref.position[j] - p[j], 28))
            for j in range(3)
        ]  # fmt: skip
        t1 = angle_to_turn(p[1], k.inv_2pi_q30)
        t2 = angle_to_turn(p[2], k.inv_2pi_q30)
        t12 = (t1 + t2) & 0xFFFFFFFF
        s1, c1 = sin_q30(t1), cos_q30(t1)
        s2, c2 = sin_q30(t2), cos_q30(t2)
        s12, c12 = sin_q30(t12), cos_q30(t12)
        ml1sq, m2l1l2, m2l2sq, rotor = k.ml1sq_q34, k.m2l1l2_q34, k.m2l2sq_q34, k.rotor_q34
        # mass matrix, Q34: M00 = (m1+m2) l1² c1² + 2 m2 l1 l2 c1 c12 + m2 l2² c12²
        c1c12 = mul(c1, c12, 30)
        m00 = (
            mul(ml1sq, mul(c1, c1, 30), 30) + 2 * mul(m2l1l2, c1c12, 30) + mul(m2l2sq, mul(c12, c12, 30), 30)
        )
        m00 += rotor
        l1l2c2 = mul(m2l1l2, c2, 30)
        m11 = ml1sq + m2l2sq + 2 * l1l2c2 + rotor
        m12 = m2l2sq + l1l2c2
        m22 = m2l2sq + rotor
        # Christoffel terms, Q34: ∂M00/∂θ1 = −2 (ml1sq s1 c1 + m2l1l2 (c1 s12 + c12 s1) + m2l2sq c12 s12)
        cross = mul(c1, s12, 30) + mul(c12, s1, 30)
        c12s12 = mul(c12, s12, 30)
        d00_1 = -2 * (mul(ml1sq, mul(s1, c1, 30), 30) + mul(m2l1l2, cross, 30) + mul(m2l2sq, c12s12, 30))
        d00_2 = -2 * (mul(m2l1l2, mul(c1, s12, 30), 30) + mul(m2l2sq, c12s12, 30))
        d12_2 = -mul(m2l1l2, s2, 30)
        d11_2 = 2 * d12_2
        # velocity products, Q16 rad²/s²
        w00, w01, w02 = mul(v[0], v[0], 16), mul(v[0], v[1], 16), mul(v[0], v[2], 16)
        w11, w12, w22 = mul(v[1], v[1], 16), mul(v[1], v[2], 16), mul(v[2], v[2], 16)
        cor0 = mul(d00_1, w01, 22) + mul(d00_2, w02, 22)
        cor1 = -mul(d00_1, w00, 23) + mul(d11_2, w12, 22) + mul(d12_2, w22, 22)
        cor2 = -mul(d00_2, w00, 23) - mul(d11_2, w11, 23)
        # gravity, Q28
        elbow = mul(k.g_elbow_q28, c12, 30)
        shoulder = mul(k.g_shoulder_q28, c1, 30) + elbow
        ff = ref.torque
        tau = [
            sat32(mul(m00, a[0], 22) + cor0 + ff[0]),
            sat32(mul(m11, a[1], 22) + mul(m12, a[2], 22) + cor1 + shoulder + ff[1]),
            sat32(mul(m12, a[1], 22) + mul(m22, a[2], 22) + cor2 + elbow + ff[2]),
        ]
        self.torque = tau
        return tau

    def drive(self, tau: Vector, motion: Vector) -> Vector:
        """Torque → current (limited) → voltage (R·i + back-EMF) → duty (limited), per joint.

        The current inverts the gearbox law of :mod:`firmware_sim.motor`, per joint, at ω =
        ``motion`` (Q16 rad/s; the ISR passes the reference velocity, which is free of encoder noise
        and exactly 0 while holding): ``i = τ / (N·kt·η_eff)`` with ``η_eff = η + (1/η − η)·b``,
        ``b = tanh(v/ε)`` where the load back-drives the motor at the speed v = −sgn(τ)·ω > 0
        (:func:`backdrive_blend_q16`), else b = 0 (driving, and holding). ε is
        ``gearbox_speed_q16``. In the current per torque of the driving form, A0 = 1/(N·η·kt),
        and of the back-driven one, A1 = η/(N·kt): ``1/A = 1/A0 + (1/A1 − 1/A0)·b``, so
        ``i = i0 · A1 / (A1 + (A0 − A1)·b)`` with ``i0 = τ·A0``.

        A hard switch at a deadband (the drive before issue 19, item 4) is not what the arm does:
        at 0.5·ε the motor's torque is already 1.8 times the driving form's, so a joint planned to
        creep at |ω| < ε was driven as if it held, stuck while its reference went on, and was
        held at up to three times the current the model planned (elbow flip (45°,90°)→(45°,−90°):
        the shoulder's creep at −0.005 rad/s; 8.7% more supply energy than predicted).
        """
        k = self.k
        limit, max_duty, eps = k.current_limit_q24, k.max_duty_q15, k.gearbox_speed_q16
        a0, a1 = k.amp_per_nm_q16, k.amp_per_nm_backdriven_q16
        saturated = 0
        for j in range(3):
            t, w = tau[j], motion[j]
            against = -w if t > 0 else w if t < 0 else 0  # the speed the load back-drives at
            if against <= 0:
                i = mul(t, a0, 20)
            elif eps > 0 and against < BLEND_SPAN * eps:
                b = backdrive_blend_q16(against, eps)
                ratio = sat32(div(a1 * (1 << 30), a1 + mul(a0 - a1, b, 16)))  # Q30: A / A0
                i = mul(mul(t, a0, 20), ratio, 30)
            else:
                i = mul(t, a1, 20)
            if i > limit or i < -limit:
                i = limit if i > 0 else -limit
                saturated |= 1 << j
            volts = mul(i, k.ohm_q16, 16) + mul(self.velocity[j], k.volt_per_rad_s_q16, 8)
            duty = mul(sat32(volts), k.inv_supply_q16, 25)
            if duty > max_duty or duty < -max_duty:
                duty = max_duty if duty > 0 else -max_duty
                saturated |= 1 << j
            self.current[j] = i
            self.duty[j] = duty
        self.saturated = saturated
        return self.duty

    def isr(self, counts: Vector, ref: Reference | None, tick: int) -> Vector:
        """One control tick: reference, sense, control law, drive. ``ref`` None: outputs off."""
        if ref is None:
            self.sense(counts)
            self.duty = [0, 0, 0]
            self.current = [0, 0, 0]
            self.torque = [0, 0, 0]
            return self.duty
        ref.update(tick)
        self.sense(counts, ref.acceleration)
        return self.drive(self.computed_torque(ref), ref.velocity)
