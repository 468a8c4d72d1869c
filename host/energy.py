"""The supply energy of a motion, predicted on the host from the robot file alone.

For samples of the arm joints θ1, θ2 (positions, velocities, accelerations; the base θ0 held at 0,
so its motor carries no current) this module computes, vectorised over the samples:

- the joint torques: the arm's inverse dynamics (M(q) q̈ + C(q, q̇) + G(q), the Lagrangian
  equations of :mod:`protocol.arm`, which the simulator's plant integrates, here over arrays), plus the rotor
  inertia reflected through the gearbox (J·N² on each joint) and the joint friction, viscous plus
  Coulomb smoothed as ``tanh(ω / 0.01 rad/s)``;
- the motor currents by the gearbox law: the gearbox passes ``N·η·kt·i`` to the joint when the
  motor drives the load and ``N·kt·i/η`` when the load back-drives the motor, blended by
  ``η_eff = η + (1/η − η)·max(0, −tanh(sgn(i)·ω/ε))`` (ε = 0.01 rad/s; the driving form at rest),
  so ``i = τ / (N·kt·η_eff)``, the current the firmware's drive commands too (it inverts the same law);
- the bridge: winding voltage ``V = R·i + ke·N·ω``, duty ``d = V / V_s`` (it must stay within
  ``max_duty``), copper loss ``R·i²``, shaft power ``ke·N·ω·i`` and, the bridge being ideal, supply
  power ``Σ V·i + V_s·I_q`` with the board's quiescent current ``I_q`` (regeneration counts
  negative, as the power analyzer integrates it).

:func:`window_energy` integrates this over an energy window ``[0, window_s]``: the motion, then
holding still at its last pose — the window the rig's power analyzer measures (whole analyzer
updates covering the motion plus at least :data:`host.window.HOLD_S` of holding; see
:func:`host.window.window_for`). :func:`check_motion` refuses a motion the actuators cannot produce with
:class:`~host.errors.MotionInfeasibleError`, naming the joint, the figure and where.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host.errors import MotionInfeasibleError
from host.trajectory import Trajectory
from host.window import window_for
from protocol.arm import SMOOTHING_SPEED, ArmParameters, coriolis_scale, planar_gravity, planar_mass
from protocol.robot import Actuator, Robot

__all__ = [
    "COULOMB_SPEED",
    "GEARBOX_SPEED",
    "Electrical",
    "WindowEnergy",
    "check_motion",
    "check_trajectory",
    "checked_from_path",
    "electrical",
    "friction",
    "gearbox_efficiency",
    "hold_power",
    "joint_torques",
    "path_terms",
    "window_energy",
]

COULOMB_SPEED = SMOOTHING_SPEED  # rad/s over which Coulomb friction changes sign (tanh), as in the plant
GEARBOX_SPEED = SMOOTHING_SPEED  # rad/s over which the gearbox passes from driving to back-driven (ε)
JOINTS = ("θ1", "θ2")


def _arm(robot: Robot, q: np.ndarray) -> tuple[np.ndarray, ...]:
    """(M11, M12, M22 with the rotor inertia, h = m2·l1·l2·sin θ2, G1, G2) at each sample of ``q``:
    the arm's terms of :mod:`protocol.arm`, which the simulator's plant evaluates too."""
    p = ArmParameters.of(robot, arm_only=True)
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    jr = robot.actuator.reflected_inertia
    m11, m12, m22 = planar_mass(p, c2)
    g1, g2 = planar_gravity(p, c1, c12)
    return m11 + jr, m12, np.full_like(m11, m22 + jr), coriolis_scale(p, s2), g1, g2


def _inertial(arm: tuple[np.ndarray, ...], v: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """M(q)·acc + C(q, v): with θ̇0 = 0, C1 = −h (2 v1 v2 + v2²) and C2 = h v1²."""
    m11, m12, m22, h = arm[:4]
    out = np.empty_like(acc)
    out[:, 0] = m11 * acc[:, 0] + m12 * acc[:, 1] - h * (2.0 * v[:, 0] * v[:, 1] + v[:, 1] * v[:, 1])
    out[:, 1] = m12 * acc[:, 0] + m22 * acc[:, 1] + h * v[:, 0] * v[:, 0]
    return out


def friction(robot: Robot, qd: np.ndarray) -> np.ndarray:
    """Joint friction torques (N·m) at joint velocities ``qd`` (rad/s): viscous plus Coulomb,
    smoothed as ``tanh(ω / COULOMB_SPEED)`` as in the plant."""
    a = robot.actuator
    qd = np.asarray(qd, dtype=np.float64)
    out: np.ndarray = a.viscous_nm_s_per_rad * qd + a.coulomb_nm * np.tanh(qd / COULOMB_SPEED)
    return out


def joint_torques(robot: Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Torques (N·m) at the θ1 and θ2 joints, shape ``(n, 2)``, that make the arm follow samples
    ``q``, ``qd``, ``qdd`` (each ``(n, 2)``: θ1, θ2 in rad, rad/s, rad/s²; θ0 at rest): inverse
    dynamics with the reflected rotor inertia, plus the joint friction the motors must overcome."""
    q, qd, qdd = (np.asarray(x, dtype=np.float64).reshape(-1, 2) for x in (q, qd, qdd))
    arm = _arm(robot, q)
    tau = _inertial(arm, qd, qdd)
    tau[:, 0] += arm[4]
    tau[:, 1] += arm[5]
    tau += friction(robot, qd)
    return tau


def path_terms(
    robot: Robot, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The torques along a path ``q(s)`` with derivatives ``dq = q'(s)``, ``ddq = q''(s)``, as
    ``τ = m·s̈ + c·ṡ² + g + friction(q'·ṡ)``: returns ``(m, c, g)``, each ``(n, 2)`` (N·m per unit
    of s̈, of ṡ², and N·m). With q̇ = q'·ṡ and q̈ = q'·s̈ + q''·ṡ²: m = M q', c = M q'' + C(q, q')."""
    q, dq, ddq = (np.asarray(x, dtype=np.float64).reshape(-1, 2) for x in (q, dq, ddq))
    arm = _arm(robot, q)
    zero = np.zeros_like(q)
    return _inertial(arm, zero, dq), _inertial(arm, dq, ddq), np.column_stack([arm[4], arm[5]])


def gearbox_efficiency(actuator: Actuator, torque: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """η_eff of the gearbox law for joint torques (or currents, same sign) and joint velocities
    (rad/s): η while the motor drives the load or is at rest, 1/η once the load back-drives it."""
    eta = actuator.efficiency
    back: np.ndarray = np.maximum(0.0, -np.tanh(np.sign(torque) * omega / GEARBOX_SPEED))
    return eta + (1.0 / eta - eta) * back


@dataclass(frozen=True, slots=True)
class Electrical:
    """Per-sample electrical figures of the θ1, θ2 motors: ``torque`` (N·m), ``current`` (A),
    ``voltage`` (V) and ``duty`` (fraction of the supply), each ``(n, 2)``; ``copper_w`` (Σ R·i²),
    ``shaft_w`` (Σ ke·N·ω·i) and ``supply_w`` (Σ V·i + V_s·I_q), each ``(n,)``, in W."""

    torque: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    duty: np.ndarray
    copper_w: np.ndarray
    shaft_w: np.ndarray
    supply_w: np.ndarray


def electrical(robot: Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> Electrical:
    """Currents, voltages, duties and powers of the motors that make the arm follow the samples
    (see :func:`joint_torques` for their shapes and units)."""
    a = robot.actuator
    tau = joint_torques(robot, q, qd, qdd)
    omega = np.asarray(qd, dtype=np.float64).reshape(-1, 2)
    current = tau / (a.gear_ratio * a.torque_constant_nm_per_a * gearbox_efficiency(a, tau, omega))
    emf = a.back_emf_v_s_per_rad * a.gear_ratio * omega
    voltage = a.resistance_ohm * current + emf
    copper = a.resistance_ohm * np.sum(current * current, axis=1)
    shaft = np.sum(emf * current, axis=1)
    supply = copper + shaft + a.supply_v * a.quiescent_a
    return Electrical(tau, current, voltage, voltage / a.supply_v, copper, shaft, supply)


def hold_power(robot: Robot, q: np.ndarray) -> float:
    """Supply power (W) while holding still at ``q`` (θ1, θ2 rad): gravity's copper loss and the
    board's draw."""
    pose = np.asarray(q, dtype=np.float64).reshape(1, 2)
    zero = np.zeros((1, 2))
    return float(electrical(robot, pose, zero, zero).supply_w[0])


@dataclass(frozen=True, slots=True)
class WindowEnergy:
    """Predicted energies (J) over a window: ``supply_j`` (what the power analyzer integrates),
    ``copper_j`` and ``shaft_j``; ``motion_s`` and ``window_s`` (s); ``hold_w`` the supply power
    while holding at the end (W)."""

    supply_j: float
    copper_j: float
    shaft_j: float
    motion_s: float
    window_s: float
    hold_w: float


def _trapezoid(y: np.ndarray, dt: float) -> float:
    return float(dt * (np.sum(y) - 0.5 * (y[0] + y[-1]))) if len(y) > 1 else 0.0


def window_energy(robot: Robot, trajectory: Trajectory, window_s: float | None = None) -> WindowEnergy:
    """The energies of ``trajectory`` (θ1, θ2) over ``[0, window_s]``: the motion by the trapezoid
    rule over its samples, then holding at its last pose until ``window_s`` (default
    :func:`host.window.window_for` of its duration). Raises ``ValueError`` if the window is shorter
    than the motion."""
    duration = trajectory.duration_s
    window = window_for(duration) if window_s is None else float(window_s)
    if not window >= duration - 1e-12:
        raise ValueError(f"window {window:g} s is shorter than the motion ({duration:g} s)")
    e = electrical(robot, trajectory.q, trajectory.qd, trajectory.qdd)
    dt = 1.0 / trajectory.rate_hz
    hold = hold_power(robot, trajectory.q[-1])
    held = max(0.0, window - duration)
    last = electrical(robot, trajectory.q[-1:], np.zeros((1, 2)), np.zeros((1, 2)))
    return WindowEnergy(
        supply_j=_trapezoid(e.supply_w, dt) + held * hold,
        copper_j=_trapezoid(e.copper_w, dt) + held * float(last.copper_w[0]),
        shaft_j=_trapezoid(e.shaft_w, dt),
        motion_s=duration,
        window_s=window,
        hold_w=hold,
    )


def check_motion(robot: Robot, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, t: np.ndarray) -> None:
    """Raise :class:`MotionInfeasibleError` unless the actuators can produce the samples: every
    duty within ``max_duty`` and every current within ``current_limit_a``. The message names the
    joint, the figure needed against the one available, and the time (``t``; NaN for poses held
    still) and pose where it is worst."""
    a = robot.actuator
    e = electrical(robot, q, qd, qdd)
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    duty_excess = np.abs(e.duty) / a.max_duty
    current_excess = np.abs(e.current) / a.current_limit_a
    worst_duty = np.unravel_index(int(np.argmax(duty_excess)), duty_excess.shape)
    worst_current = np.unravel_index(int(np.argmax(current_excess)), current_excess.shape)
    if duty_excess[worst_duty] <= 1.0 and current_excess[worst_current] <= 1.0:
        return
    use_duty = duty_excess[worst_duty] >= current_excess[worst_current]
    k, j = (int(x) for x in (worst_duty if use_duty else worst_current))
    pose = f"(θ1, θ2) = ({math.degrees(q[k, 0]):.1f}°, {math.degrees(q[k, 1]):.1f}°)"
    where = f"at t = {float(t[k]):.3f} s, {pose}" if math.isfinite(float(t[k])) else f"holding at {pose}"
    speed = np.asarray(qd, dtype=np.float64).reshape(-1, 2)
    at_rest = bool(np.all(speed[k] == 0) and np.all(np.asarray(qdd).reshape(-1, 2)[k] == 0))
    needed = abs(float(e.torque[k, j]))
    per_amp = a.gear_ratio * a.efficiency * a.torque_constant_nm_per_a
    if at_rest:
        most = per_amp * min(a.max_duty * a.supply_v / a.resistance_ohm, a.current_limit_a)
        detail = f"{JOINTS[j]} needs {needed:.3f} N·m, the actuator gives at most {most:.3f} N·m at rest"
    elif use_duty:
        detail = (
            f"{JOINTS[j]} needs a duty of {abs(float(e.duty[k, j])):.3g} ({needed:.3g} N·m at "
            f"{float(speed[k, j]):.3g} rad/s), the bridge allows {a.max_duty:g}"
        )
    else:
        detail = (
            f"{JOINTS[j]} needs {abs(float(e.current[k, j])):.3g} A ({needed:.3g} N·m), the current limit "
            f"is {a.current_limit_a:g} A"
        )
    raise MotionInfeasibleError(f"the arm cannot follow this motion: {detail}, {where}")


def checked_from_path(
    robot: Robot, path_rad: np.ndarray, *, velocity_limit: float, acceleration_limit: float
) -> Trajectory:
    """:func:`host.trajectory.from_path`, checked by :func:`check_trajectory`. If the arm cannot
    follow it, the :class:`MotionInfeasibleError` also says the largest acceleration limit (to 3
    significant digits, found by bisection) at which it could, or that none can."""
    from host.trajectory import MAX_RAMP_S, from_path

    traj = from_path(path_rad, velocity_limit=velocity_limit, acceleration_limit=acceleration_limit)
    try:
        check_trajectory(robot, traj)
    except MotionInfeasibleError as exc:
        lo, hi = velocity_limit / MAX_RAMP_S, acceleration_limit

        def feasible(a: float) -> bool:
            try:
                check_trajectory(
                    robot, from_path(path_rad, velocity_limit=velocity_limit, acceleration_limit=a)
                )
            except MotionInfeasibleError:
                return False
            return True

        if not feasible(lo):
            raise MotionInfeasibleError(f"{exc}; no acceleration limit makes this path feasible") from exc
        while hi / lo > 1.001:
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if feasible(mid) else (lo, mid)
        raise MotionInfeasibleError(
            f"{exc}; the largest acceleration limit this path allows is {_floor3(lo):.3g} rad/s²"
        ) from exc
    return traj


def check_trajectory(robot: Robot, trajectory: Trajectory) -> None:
    """:func:`check_motion` on a trajectory's samples."""
    check_motion(robot, trajectory.q, trajectory.qd, trajectory.qdd, trajectory.t)


def _floor3(x: float) -> float:
    """``x`` > 0 rounded down to 3 significant digits."""
    scale = 10.0 ** (math.floor(math.log10(x)) - 2)
    return math.floor(x / scale) * scale
