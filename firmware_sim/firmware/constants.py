"""The firmware's build step: robot, actuator and tuning → integer constants.

This is the only part of the firmware where floats appear, as they would in the script that
generates a C header: every number the control ISR uses leaves here as an integer in a documented
Q format. Gains come from a natural frequency and a damping ratio: the error dynamics of computed
torque control are ë + Kd ė + Kp e = 0, so Kp = ωn², Kd = 2ζωn.

Q formats (value = raw / 2ⁿ):

=====================  ======  ==========================================
signal                 format  range
=====================  ======  ==========================================
angle                  Q28     ±8 rad, 3.7e-9 rad
angular velocity       Q16     ±32768 rad/s, 1.5e-5 rad/s
angular acceleration   Q16     ±32768 rad/s²
inertia                Q34     ±0.125 kg·m², 5.8e-11 kg·m²
torque                 Q28     ±8 N·m, 3.7e-9 N·m
current                Q24     ±128 A
voltage                Q24     ±128 V
duty                   Q15     ±1
sin, cos               Q30     ±1
gains Kp, Kd           Q16     1/s², 1/s
current per torque     Q16     ±32768 A/(N·m), 1.5e-5 A/(N·m)
=====================  ======  ==========================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_sim.errors import SimConfigError
from protocol.arm import SMOOTHING_SPEED
from protocol.fixed import Fixed
from protocol.limits import Limits
from protocol.messages import ANGLE, TORQUE, VELOCITY
from protocol.robot import Actuator, Robot

__all__ = [
    "WIRE_ANGLE_PER_RAD",
    "WIRE_TORQUE_PER_NM",
    "WIRE_VELOCITY_PER_RAD_S",
    "FirmwareConstants",
    "build_constants",
    "holding_tolerance",
    "sine_table",
]


def counts_per_unit(kind: Fixed) -> int:
    """Wire counts per unit of a protocol field (1 / scale), which must be a whole number."""
    counts = round(1 / kind.scale)
    if not math.isclose(counts * kind.scale, 1.0, rel_tol=1e-12):
        raise SimConfigError(f"the wire scale {kind.scale!r} {kind.unit} is not 1/integer")
    return counts


# The setpoint's wire scales (protocol.messages), as the integers the firmware divides by.
WIRE_ANGLE_PER_RAD = counts_per_unit(ANGLE)
WIRE_VELOCITY_PER_RAD_S = counts_per_unit(VELOCITY)
WIRE_TORQUE_PER_NM = counts_per_unit(TORQUE)


_AMP_PER_NM = "the current per joint torque, 1/(gear_ratio·efficiency·torque_constant_nm_per_a)"
_AMP_PER_NM_BACK = (
    "the back-driven current per joint torque, efficiency/(gear_ratio·torque_constant_nm_per_a)"
)


def q(value: float, bits: int, what: str = "", unit: str = "") -> int:
    """round(value · 2^bits), checked to fit int32; ``what`` names the quantity and the robot file's
    keys it comes from, for the error."""
    raw = round(value * (1 << bits))
    if not -(2**31) <= raw < 2**31:
        largest = 2**31 / (1 << bits)
        raise SimConfigError(
            f"{what or 'a firmware constant'} = {value:.6g}{unit} is beyond the ±{largest:.6g}{unit} the "
            f"firmware's 32-bit Q{bits} constant holds: the robot or actuator is outside what the "
            "firmware represents"
        )
    return raw


def holding_tolerance(robot: Robot, actuator: Actuator, natural_frequency: float) -> float:
    """How far (rad) beyond a limit the device may report a joint it holds there: one encoder count
    (positions are whole counts, floor of the true angle) plus the widest the loop lets a joint rest
    from its reference. At rest the loop's restoring torque is M_jj·ωn²·e (computed torque scales
    the PD law by the inertia) and Coulomb friction can hold against up to τc of it, so the joint
    rests within τc / (ωn² · M_jj); the bound takes the smallest diagonal inertia any joint has at
    any pose (the base joint's rotor alone, with the arm vertical). Raises :class:`SimConfigError`
    when that inertia is zero and friction nonzero: no bound exists."""
    count = 2 * math.pi / actuator.counts_per_joint_rev
    inertia = actuator.reflected_inertia  # M00 at ρ = 0; M11 and M22 are never smaller
    friction = actuator.coulomb_nm
    if friction == 0:
        return count
    if inertia <= 0:
        raise SimConfigError(
            "the base joint has no inertia with the arm vertical (rotor inertia 0): the position loop "
            "cannot hold it against Coulomb friction, so no holding tolerance can be stated"
        )
    return count + friction / (natural_frequency**2 * inertia)


def sine_table(bits: int = 10) -> tuple[int, ...]:
    """round(sin(2πk/2^bits)·2³⁰) for k = 0..2^bits."""
    n = 1 << bits
    return tuple(round(math.sin(2 * math.pi * k / n) * (1 << 30)) for k in range(n + 1))


@dataclass(frozen=True, slots=True)
class FirmwareConstants:
    """Every constant of the control ISR, all integers (see the module's table of Q formats)."""

    rate_hz: int
    kp_q16: int
    kd_q16: int
    # mass matrix terms, Q34 kg·m²
    m1l1sq_q34: int
    ml1sq_q34: int  # (m1 + m2) l1²
    m2l1l2_q34: int
    m2l2sq_q34: int
    rotor_q34: int  # reflected rotor inertia of each joint
    # gravity, Q28 N·m
    g_shoulder_q28: int  # (m1 + m2) g l1
    g_elbow_q28: int  # m2 g l2
    inv_2pi_q30: int
    # sensors
    rad_per_count_qn: int  # Q(28 + position_shift): as fine as fits 32 bits, at most Q44
    position_shift: int  # counts × rad_per_count_qn >> position_shift is the angle in Q28
    vel_per_count_q24: int  # rad/s for one count per tick
    vel_filter_shift: int
    current_per_adc_q24: int
    # drive
    amp_per_nm_q16: int  # 1 / (N η kt): the motor drives the load (and holding)
    amp_per_nm_backdriven_q16: int  # η / (N kt): the load back-drives the motor (τ·ω ≪ −ε)
    # Q16 rad/s: ε, the speed over which the drive blends the two as the gearbox law does (tanh)
    gearbox_speed_q16: int
    ohm_q16: int
    volt_per_rad_s_q16: int  # ke · N: back-EMF per joint velocity
    inv_supply_q16: int
    max_duty_q15: int
    current_limit_q24: int
    # limits, in the setpoint's wire counts and compared with them (protocol.limits): ANGLE counts
    # (inclusive, rounded outward), the tolerance beyond them, and VELOCITY counts on |v|
    position_min_wire: tuple[int, int, int]
    position_max_wire: tuple[int, int, int]
    position_tolerance_wire: int
    velocity_limit_wire: int
    # the hold manoeuvre
    hold_decel_q16_per_tick: int

    @property
    def limits(self) -> Limits:
        """The limit fields as the protocol's :class:`~protocol.limits.Limits`."""
        return Limits(
            self.position_min_wire,
            self.position_max_wire,
            self.position_tolerance_wire,
            self.velocity_limit_wire,
        )


def build_constants(
    robot: Robot,
    actuator: Actuator | None = None,
    *,
    rate_hz: int = 1000,
    natural_frequency_hz: float = 8.0,
    damping: float = 1.0,
    hold_deceleration: float = 20.0,
    velocity_filter_shift: int = 2,
    gearbox_speed: float = SMOOTHING_SPEED,
) -> FirmwareConstants:
    """The integer constants for ``robot`` driven by ``actuator`` (default: the robot's preset);
    ``gearbox_speed`` (rad/s) is ε, the speed over which the drive passes from the gearbox's driving
    form to its back-driven one by tanh, as the plant's gearbox law does (see
    :meth:`Controller.drive`; 0: at once). Raises :class:`SimConfigError` for values the firmware
    cannot use."""
    a = actuator or robot.actuator
    if not 100 <= rate_hz <= 20000:
        raise SimConfigError("rate_hz must be 100..20000")
    if not (math.isfinite(gearbox_speed) and gearbox_speed >= 0):
        raise SimConfigError(f"gearbox_speed must be ≥ 0 rad/s, not {gearbox_speed!r}")
    wn = 2 * math.pi * natural_frequency_hz
    if wn / rate_hz > 0.2:
        raise SimConfigError(f"ωn·T = {wn / rate_hz:.2f}: too fast a loop for {rate_hz} Hz (keep it ≤ 0.2)")
    lim = robot.limits
    rad_per_count = 2 * math.pi / a.counts_per_joint_rev
    try:
        limits = Limits.from_radians(
            [
                (math.radians(lo), math.radians(hi))
                for lo, hi in (lim.theta0_deg, lim.theta1_deg, lim.theta2_deg)
            ],
            lim.velocity_rad_s,
            holding_tolerance(robot, a, wn),
        )
    except ValueError as exc:
        raise SimConfigError(f"the joint limits do not fit the setpoint's wire fields: {exc}") from exc
    # The finest Q format for rad/count that fits int32 (Q44 for a fine motor-side encoder, coarser
    # for an output-side one of 4096 counts): at least 12 bits of it are kept either way.
    position_shift = 16
    while position_shift > 0 and round(rad_per_count * (1 << (28 + position_shift))) >= 2**31:
        position_shift -= 1
    return FirmwareConstants(
        rate_hz=rate_hz,
        kp_q16=q(wn * wn, 16, "the loop gain ωn²", " 1/s²"),
        kd_q16=q(2 * damping * wn, 16, "the loop gain 2ζωn", " 1/s"),
        **_dynamics_constants(robot, a),
        inv_2pi_q30=q(1 / (2 * math.pi), 30),
        rad_per_count_qn=q(
            rad_per_count, 28 + position_shift, "the encoder's rad per count (encoder_counts_per_rev)", " rad"
        ),
        position_shift=position_shift,
        vel_per_count_q24=q(
            rad_per_count * rate_hz,
            24,
            "one encoder count per tick (encoder_counts_per_rev, the control rate)",
            " rad/s",
        ),
        vel_filter_shift=velocity_filter_shift,
        current_per_adc_q24=q(
            a.current_adc_range_a / (1 << (a.current_adc_bits - 1)),
            24,
            "one current ADC count (current_adc_range_a, current_adc_bits)",
            " A",
        ),
        **_drive_constants(a),
        gearbox_speed_q16=q(gearbox_speed, 16, "the gearbox law's smoothing speed", " rad/s"),
        position_min_wire=limits.position_min,  # type: ignore[arg-type]
        position_max_wire=limits.position_max,  # type: ignore[arg-type]
        position_tolerance_wire=limits.tolerance,
        velocity_limit_wire=limits.velocity,
        hold_decel_q16_per_tick=q(
            hold_deceleration / rate_hz, 16, "the hold deceleration per tick", " rad/s"
        ),
    )


def _dynamics_constants(robot: Robot, a: Actuator) -> dict[str, int]:
    """The arm's masses, lengths, gravity and reflected rotor inertia in the Q formats the control
    law computes M(q) and G(q) in."""
    return {
        "m1l1sq_q34": q(robot.m1 * robot.l1**2, 34, "m1·l1² (mass.m1, length.l1)", " kg·m²"),
        "ml1sq_q34": q(
            (robot.m1 + robot.m2) * robot.l1**2, 34, "(m1 + m2)·l1² (mass.m1, mass.m2, length.l1)", " kg·m²"
        ),
        "m2l1l2_q34": q(
            robot.m2 * robot.l1 * robot.l2, 34, "m2·l1·l2 (mass.m2, length.l1, length.l2)", " kg·m²"
        ),
        "m2l2sq_q34": q(robot.m2 * robot.l2**2, 34, "m2·l2² (mass.m2, length.l2)", " kg·m²"),
        "rotor_q34": q(
            a.reflected_inertia, 34, "the reflected rotor inertia (rotor_inertia_kg_m2·gear_ratio²)", " kg·m²"
        ),
        "g_shoulder_q28": q(
            (robot.m1 + robot.m2) * robot.g * robot.l1,
            28,
            "(m1 + m2)·g·l1 (mass.m1, mass.m2, environment.g, length.l1)",
            " N·m",
        ),
        "g_elbow_q28": q(
            robot.m2 * robot.g * robot.l2, 28, "m2·g·l2 (mass.m2, environment.g, length.l2)", " N·m"
        ),
    }


def _drive_constants(a: Actuator) -> dict[str, int]:
    """The motor, gearbox and H-bridge in the Q formats the drive turns torque into duty with."""
    return {
        "amp_per_nm_q16": q(
            1 / (a.gear_ratio * a.efficiency * a.torque_constant_nm_per_a), 16, _AMP_PER_NM, " A/(N·m)"
        ),
        "amp_per_nm_backdriven_q16": q(
            a.efficiency / (a.gear_ratio * a.torque_constant_nm_per_a), 16, _AMP_PER_NM_BACK, " A/(N·m)"
        ),
        "ohm_q16": q(a.resistance_ohm, 16, "resistance_ohm", " Ω"),
        "volt_per_rad_s_q16": q(
            a.back_emf_v_s_per_rad * a.gear_ratio, 16, "back_emf_v_s_per_rad·gear_ratio", " V·s/rad"
        ),
        "inv_supply_q16": q(1 / a.supply_v, 16, "1/supply_v", " 1/V"),
        "max_duty_q15": q(a.max_duty, 15, "max_duty") - (1 if a.max_duty == 1.0 else 0),
        "current_limit_q24": q(a.current_limit_a, 24, "current_limit_a", " A"),
    }
