"""Energy-optimal time scaling of a path: how fast to go where, given where to go.

A path is a smooth curve ``q(s)`` of the arm joints (θ1, θ2) — :class:`SmoothPath`, a natural cubic
spline through a trace such as the FIR-smoothed trajectory of a grid path (whose corners are
rounded; the raw polyline's corners would force a stop). Along it the motion is a speed profile
ṡ(s); with ``b = ṡ²`` and ``s̈ = ½ db/ds`` (Verscheure et al., "Time-optimal path tracking for
robots: a convex optimization approach", IEEE TAC 2009) the joint velocities ``q'·√b`` and
accelerations ``q'·s̈ + q''·b`` are linear in ``b`` — the velocity and acceleration limits are linear
constraints — and the torques ``τ = m·s̈ + c·b + g + friction`` are affine in it
(:func:`host.energy.path_terms`). On N intervals (s̈ constant in each, stations denser towards the
ends, where the motion ramps up from rest) the energy the supply pays for the motion is convex in
``b``:

- copper loss ``Σ R i² Δt`` with ``Δt = 2Δs / (√b_k + √b_{k+1})``: a convex function of τ over a
  concave one of b;
- shaft work ``Σ ke·N·ω·i Δt = Σ (ke/kt)·|q'|·Δs·τ/η_eff``: linear in τ on either side of zero,
  η_eff being η while the motor drives (τ·ω > 0) and 1/η when the load back-drives it, a convex
  kink; copper weighs ``1/η²`` driving and ``η²`` back-driven. The kink at τ = 0 is smoothed over
  δ = 0.2 mN·m, which keeps both terms convex and twice differentiable (the energy that is
  reported is the exact model's, :func:`host.energy.window_energy`, on the sampled trajectory);
- the board's draw is paid over the whole window whatever the motion does, and holding at the goal
  costs its copper loss ``P_hc``: so the objective is ``E_motion − P_hc·T`` (the window's energy
  less a constant). ``−P_hc·T`` is concave; it is replaced by its tangent at the last solution,
  which lies above it (T is convex in b), so each round can only lower the true objective (a
  majorise-minimise iteration), repeated until the energy settles. Friction is updated to the last
  solution's speeds in the same rounds.

Each round is solved by a log-barrier Newton method (:mod:`host.phase_plane`; Boyd & Vandenberghe,
*Convex Optimization*, §11.3) on the N − 1 unknowns b_1..b_{N−1}: every term couples neighbouring
stations only, so the Hessians are tridiagonal, and the deadline ``T(b) ≤ T_max``, where it binds,
is an equality whose multiplier is solved for with b (a rank-one term): each Newton step costs O(N).
The bridge's duty limit, should the result exceed it, slows the whole motion (speed and acceleration
limits) until it holds. The profile is sampled at the trajectory's rate, its speed passed through a
short box filter (so that it starts and ends with zero acceleration), and the limits are checked on
the samples, as :func:`host.trajectory.from_path` checks its own.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from host.energy import (
    WindowEnergy,
    check_motion,
    check_trajectory,
    electrical,
    friction,
    hold_power,
    path_terms,
    window_energy,
)
from host.errors import PlanningError, TrajectoryError
from host.phase_plane import PhasePlane, Stations, solve_tridiagonal
from host.trajectory import Trajectory, check_limits, from_positions
from host.window import window_for
from protocol.robot import Robot

__all__ = ["SmoothPath", "TimeScaling", "optimal_timing"]


@dataclass(frozen=True, slots=True, eq=False)
class SmoothPath:
    """A C² curve q(s) (θ1, θ2 in rad) through ``points`` at parameters ``knots`` (s in rad, about
    the curve's arc length): a natural cubic spline; ``second`` holds q'' at the knots."""

    knots: np.ndarray
    points: np.ndarray
    second: np.ndarray

    @classmethod
    def through(cls, points: np.ndarray, knots: int = 200) -> SmoothPath:
        """The spline through a dense trace ``points`` (n, 2): parametrised by the trace's arc length
        and resampled at ``knots`` evenly spaced parameters. Raises :class:`TrajectoryError` if the
        trace has no length."""
        trace = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        steps = np.linalg.norm(np.diff(trace, axis=0), axis=1)
        keep = np.concatenate([[True], steps > 0])
        trace = trace[keep]
        arc = np.concatenate([[0.0], np.cumsum(steps[steps > 0])])
        if len(arc) < 2 or arc[-1] <= 0:
            raise TrajectoryError("the path has no length: start and goal are the same pose")
        s = np.linspace(0.0, float(arc[-1]), max(4, knots))
        q = np.column_stack([np.interp(s, arc, trace[:, j]) for j in range(2)])
        q[0], q[-1] = trace[0], trace[-1]
        return cls(s, q, _natural_second_derivatives(s, q))

    @property
    def length(self) -> float:
        return float(self.knots[-1])

    @property
    def start(self) -> np.ndarray:
        return np.asarray(self.points[0])

    @property
    def goal(self) -> np.ndarray:
        return np.asarray(self.points[-1])

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q(s), q'(s), q''(s) at parameters ``s`` (clipped to the curve), each ``(n, 2)``."""
        x = np.clip(np.asarray(s, dtype=np.float64).reshape(-1), 0.0, self.length)
        k = np.clip(np.searchsorted(self.knots, x, side="right") - 1, 0, len(self.knots) - 2)
        h = (self.knots[k + 1] - self.knots[k])[:, None]
        u = (x - self.knots[k])[:, None]
        w = h - u
        y0, y1 = self.points[k], self.points[k + 1]
        m0, m1 = self.second[k], self.second[k + 1]
        q = (m0 * w**3 + m1 * u**3) / (6 * h) + (y0 / h - m0 * h / 6) * w + (y1 / h - m1 * h / 6) * u
        dq = (-m0 * w**2 + m1 * u**2) / (2 * h) + (y1 - y0) / h - (m1 - m0) * h / 6
        ddq = (m0 * w + m1 * u) / h
        return q, dq, ddq


def _natural_second_derivatives(s: np.ndarray, y: np.ndarray) -> np.ndarray:
    """q'' at the knots of the natural cubic spline through ``(s, y)`` (q'' = 0 at both ends)."""
    h = np.diff(s)
    rhs = 6 * ((y[2:] - y[1:-1]) / h[1:, None] - (y[1:-1] - y[:-2]) / h[:-1, None])
    inner = solve_tridiagonal(2 * (h[:-1] + h[1:]), h[1:-1], rhs)
    zero = np.zeros((1, y.shape[1]))
    return np.vstack([zero, inner.reshape(-1, y.shape[1]), zero])


@dataclass(frozen=True, slots=True, eq=False)
class TimeScaling:
    """An energy-optimal timing of a path: the ``trajectory`` (θ1, θ2 at its rate), its predicted
    energies over ``energy.window_s`` (:func:`host.energy.window_energy`), the convex solves and
    Newton steps it took (``solves``, ``newton_steps``), the time they took (``solve_s``) and the
    whole time scaling's (``total_s``)."""

    trajectory: Trajectory
    energy: WindowEnergy
    solves: int
    newton_steps: int
    solve_s: float
    total_s: float


# Fractions of each interval where the limits are imposed: all nine in the END_INTERVALS intervals
# (host.phase_plane) next to either end (where a path's curvature changes fastest), every other one
# elsewhere.
CHECKED_AT = tuple(k / 8 for k in range(9))


ENDS_WEIGHT = 0.5  # share of the stations spaced as Chebyshev points (dense at the ends) vs evenly


def _stations(robot: Robot, path: SmoothPath, n: int) -> Stations:
    """N intervals along the path, half evenly spaced and half as Chebyshev points: the motion
    starts and ends at rest, where a profile with constant s̈ per interval needs short intervals
    to ramp up as fast as the limits allow."""
    u = np.arange(n + 1) / n
    s = path.length * ((1 - ENDS_WEIGHT) * u + ENDS_WEIGHT * (1 - np.cos(np.pi * u)) / 2)
    s[0], s[-1] = 0.0, path.length
    _, dq, ddq = path.evaluate(s)
    ds = np.diff(s)
    within = []
    for f in CHECKED_AT:
        _, du, ddu = path.evaluate(s[:-1] + f * ds)
        within.append((f, du, ddu))
    mid = 0.5 * (s[:-1] + s[1:])
    mq, mdq, mddq = path.evaluate(mid)
    m, c, g = path_terms(robot, mq, mdq, mddq)
    return Stations(s, ds, dq, ddq, mq, mdq, m, c, g, tuple(within))


def _interval_times(ds: np.ndarray, b: np.ndarray) -> np.ndarray:
    root = np.sqrt(np.maximum(b, 0.0))
    out: np.ndarray = 2 * ds / (root[:-1] + root[1:])
    return out


def _time_gradient(ds: np.ndarray, b: np.ndarray) -> np.ndarray:
    """∂T/∂b_k for k = 1..N−1 (T = Σ 2Δs_k / (√b_k + √b_{k+1}))."""
    root = np.sqrt(np.maximum(b, 1e-12))
    pair = (root[:-1] + root[1:]) ** 2
    inner = root[1:-1]
    out: np.ndarray = -(ds[:-1] / pair[:-1] + ds[1:] / pair[1:]) / inner
    return out


def _positions(
    path: SmoothPath, st: Stations, b: np.ndarray, *, rate_hz: float, jerk_samples: int, stretch: float
) -> np.ndarray:
    """Positions of the profile ``b`` at the stations, slowed by ``stretch``, sampled at ``rate_hz``,
    its speed box-filtered over ``jerk_samples`` samples; still over the first and last interval."""
    ds = st.ds
    dt = _interval_times(ds, b) * stretch
    t_nodes = np.concatenate([[0.0], np.cumsum(dt)])
    h = 1.0 / rate_hz
    n = max(1, math.ceil(round(t_nodes[-1] * rate_hz, 9)))
    t = np.arange(n + 1) * h * (t_nodes[-1] / (n * h))  # n whole samples: slowed by at most one
    k = np.clip(np.searchsorted(t_nodes, t, side="right") - 1, 0, len(dt) - 1)
    v0 = np.sqrt(np.maximum(b[k], 0.0)) / stretch
    acc = (b[k + 1] - b[k]) / (2 * ds[k]) / stretch**2
    tau = t - t_nodes[k]
    s = np.minimum(st.s[k] + v0 * tau + 0.5 * acc * tau**2, path.length)
    s[-1] = path.length
    steps = np.diff(s)
    if jerk_samples > 1:
        steps = np.convolve(steps, np.full(jerk_samples, 1.0 / jerk_samples))
    s = np.concatenate([[0.0, 0.0], np.cumsum(steps), [0.0]])
    s[-1] = s[-2]
    s *= path.length / s[-1]
    q = path.evaluate(s)[0]
    q[:2], q[-2:] = path.start, path.goal
    return q


def _peaks(q: np.ndarray, rate_hz: float) -> tuple[float, float]:
    """Largest |q̇| and |q̈| of positions as :func:`host.trajectory.from_positions` derives them."""
    v = np.diff(q, axis=0) * rate_hz
    return float(np.max(np.abs(0.5 * (v[:-1] + v[1:])))), float(np.max(np.abs(np.diff(v, axis=0)) * rate_hz))


def optimal_timing(
    robot: Robot,
    path: SmoothPath,
    *,
    acceleration_limit: float,
    deadline_s: float,
    window_s: float | None = None,
    velocity_limit: float | None = None,
    rate_hz: float = 1000.0,
    stations: int = 60,
    jerk_s: float = 0.002,
    margin: float = 0.001,
    rounds: int = 3,
    tolerance_j: float = 1e-6,
    clock: Callable[[], float] = time.perf_counter,
) -> TimeScaling:
    """The timing of ``path`` that minimises the predicted supply energy over the window
    ``[0, window_s]`` (default :func:`host.window.window_for` of the deadline), rest to
    rest, arriving by ``deadline_s``, under the velocity limit (default the robot's), the
    acceleration limit and the bridge's duty and current limits.

    ``stations``: intervals of the speed profile along the path; ``rounds``: convex solves at
    most, each with the friction at the last solution's speeds and the hold term majorised there
    (they stop once the energy changes by less than 1 µJ); ``tolerance_j``: the barrier method's
    duality gap at the end of each solve, J; ``jerk_s``: the box filter that
    brings the acceleration to zero at both ends and smooths its steps; ``margin``: the fraction of
    the limits kept in reserve for that filter (the limits are checked on the samples; should the
    filter still exceed one, the whole motion is slowed until it holds, and if that misses the
    deadline the programme is solved again with a larger reserve).

    Raises :class:`TrajectoryError` for bad limits or a deadline the path cannot meet,
    :class:`~host.errors.MotionInfeasibleError` if the actuators cannot produce any timing of it,
    and :class:`PlanningError` if the solver fails.
    """
    began = clock()
    vmax = robot.limits.velocity_rad_s if velocity_limit is None else velocity_limit
    check_limits(vmax, acceleration_limit)
    if not (math.isfinite(deadline_s) and deadline_s > 0):
        raise TrajectoryError(
            f"must be a finite positive number of seconds, got {deadline_s:g}", setting="deadline"
        )
    window = window_for(deadline_s) if window_s is None else window_s
    jerk_samples = max(1, round(jerk_s * rate_hz))
    t_max = deadline_s - (jerk_samples + 2) / rate_hz  # the filter lengthens the motion
    st = _stations(robot, path, stations)
    poses = path.evaluate(st.s)[0]
    still = np.zeros_like(poses)
    check_motion(robot, poses, still, still, np.full(len(poses), math.nan))  # can it even hold the poses?
    a = robot.actuator
    hold_copper = hold_power(robot, path.goal) - a.supply_v * a.quiescent_a
    slowdown = 1.0  # > 1 where the bridge's duty limit needs a slower motion than the limits allow
    solve_s, solves, steps = 0.0, 0, 0
    best: tuple[Trajectory, WindowEnergy] | None = None
    last: Trajectory | None = None
    for _ in range(8):  # reserves and duty: each round solves the programme afresh
        v_cap = vmax * (1 - margin) / slowdown
        a_cap = acceleration_limit * (1 - margin) ** 2 / slowdown**2
        problem = PhasePlane(robot, st, vmax=v_cap, amax=a_cap, t_max=t_max)
        t0 = clock()
        b, used_solves, used_steps = _majorised(robot, problem, st, hold_copper, rounds, tolerance_j)
        solves, steps = solves + used_solves, steps + used_steps
        solve_s += clock() - t0
        traj = _fit(path, st, b, rate_hz, jerk_samples, vmax, acceleration_limit)
        if traj.duration_s > deadline_s + 1e-9:  # the samples needed slowing: keep more in reserve
            if margin >= 0.1:
                raise TrajectoryError(
                    f"the path needs {traj.duration_s:.3f} s under these limits, more than "
                    f"{deadline_s:.3f} s",
                    setting="deadline",
                )
            margin = min(0.1, 2 * margin + 0.002)
            continue
        excess = _duty_excess(robot, traj)
        if excess <= 1.0:
            best = (traj, window_energy(robot, traj, window))
            break
        # the bridge cannot drive this motion: slow it (every term of the voltage but gravity's
        # scales with speed or acceleration), keeping its limits as they were for the samples
        slowdown *= 1.02 * excess
        last = traj
    if best is None:
        if last is not None:
            check_trajectory(robot, last)  # raises MotionInfeasibleError naming the joint and figure
        raise PlanningError("the time scaling found no timing of this path within the duty limit")
    check_trajectory(robot, best[0])
    return TimeScaling(best[0], best[1], solves, steps, solve_s, clock() - began)


def _majorised(
    robot: Robot, problem: PhasePlane, st: Stations, hold_copper: float, rounds: int, tolerance_j: float
) -> tuple[np.ndarray, int, int]:
    """``problem`` solved in at most ``rounds`` rounds, each with the friction at the last solution's
    speeds and the hold term majorised at its timing, until the energy changes by less than 1 µJ:
    (b at the stations, the solves, the Newton steps). Raises :class:`TrajectoryError` where the
    deadline cannot be met."""
    b = problem.start()
    previous, lam = math.inf, 0.0
    t_end = len(problem.rows.h) / tolerance_j
    t_start = t_end / 100
    solves = steps = 0
    for _ in range(rounds):  # friction at the last speeds; the hold term majorised at the last timing
        root = np.sqrt(0.5 * (b[:-1] + b[1:]))
        problem.set_friction(friction(robot, st.mid_dq * root[:, None]))
        if hold_copper > 0:
            problem.penalty[1:-1] = -hold_copper * _time_gradient(st.ds, b)
        try:
            b, lam, used = problem.solve(b, lam=lam * t_start, t0=t_start, t_end=t_end)
        except TrajectoryError:
            if t_start == t_end / 100:
                raise
            # the warm start stalled at the boundary: solve this round afresh
            b, lam, used = problem.solve(problem.start(), t0=t_end / 100, t_end=t_end)
        steps += used
        solves += 1
        value = problem.energy(b) - hold_copper * problem.time(b) - float(problem.penalty @ b)
        if abs(previous - value) < 1e-6:  # 1 µJ
            break
        previous = value
        t_start = t_end  # the next round starts from this solution, already on the central path
    return b, solves, steps


def _duty_excess(robot: Robot, traj: Trajectory) -> float:
    """The largest |duty| over max_duty and |current| over the current limit on the samples."""
    a = robot.actuator
    e = electrical(robot, traj.q, traj.qd, traj.qdd)
    return float(max(np.max(np.abs(e.duty)) / a.max_duty, np.max(np.abs(e.current)) / a.current_limit_a))


def _fit(
    path: SmoothPath, st: Stations, b: np.ndarray, rate_hz: float, jerk: int, vmax: float, amax: float
) -> Trajectory:
    """Sample the profile; if the filtered samples exceed a limit, slow the whole motion until none does."""
    stretch = 1.0
    for _ in range(30):
        q = _positions(path, st, b, rate_hz=rate_hz, jerk_samples=jerk, stretch=stretch)
        v, acc = _peaks(q, rate_hz)
        over = max(v / vmax, math.sqrt(acc / amax))
        if over <= 1.0:
            break
        stretch *= over * (1 + 1e-4)
    return from_positions(q, rate_hz=rate_hz, velocity_limit=vmax, acceleration_limit=amax)
