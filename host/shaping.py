"""A candidate path reshaped before its timing is refined: its corners rounded wider
(:func:`wider_rounding`), its shape bent by a pattern search on the timing's energy (:func:`bend`),
for :func:`host.optimal.optimal_motion`; and a motion no grid path gives, the joints in sequence
(:func:`sequenced`), a second start for the joint refinement."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from host.errors import TrajectoryError
from host.trajectory import Trajectory, from_path, from_positions
from protocol.robot import Robot

__all__ = ["SEQUENCE_ACCELERATION", "bend", "inside", "sequenced", "wider_rounding"]

SEQUENCE_ACCELERATION = 0.9  # of the limit: each joint's ramps in :func:`sequenced`


def inside(robot: Robot, points: np.ndarray) -> bool:
    """Whether every point (θ1, θ2 rad) of ``points`` is inside the robot's joint limits."""
    lim = robot.limits
    t1, t2 = np.degrees(points[:, 0]), np.degrees(points[:, 1])
    tol = 1e-9
    return bool(
        np.all(t1 >= lim.theta1_deg[0] - tol)
        and np.all(t1 <= lim.theta1_deg[1] + tol)
        and np.all(t2 >= lim.theta2_deg[0] - tol)
        and np.all(t2 <= lim.theta2_deg[1] + tol)
    )


def bend(
    robot: Robot,
    trace: np.ndarray,
    record: float,
    screen: Callable[[np.ndarray], float],
    steps_deg: tuple[float, ...],
    budget: int,
) -> np.ndarray | None:
    """``trace`` (the chosen candidate's, (n, 2) rad) bent by smooth offsets that vanish at both
    ends — ``Σ c_jk · sin(kπσ)`` on joint j, k = 1, 2, σ the trace's arc length from 0 to 1 — found
    by a pattern search on the coarse timing's energy (``screen``) from ``record``, in steps of
    ``steps_deg``, at most ``budget`` timings: the grid's paths stop where their
    graph does (an elbow that would pay to dip further than any grid path goes, issue 19); the
    timing and the path are then refined together. Returns the best bent trace inside the joint
    limits, or ``None`` if none spends less."""
    steps = np.linalg.norm(np.diff(trace, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    if arc[-1] <= 0:
        return None
    sigma = arc / arc[-1]
    basis = [(j, np.sin(k * np.pi * sigma)) for j in (0, 1) for k in (1, 2)]
    coeffs = np.zeros(len(basis))

    def bent(c: np.ndarray) -> np.ndarray:
        out = trace.copy()
        for (j, shape), ck in zip(basis, c, strict=True):
            out[:, j] += ck * shape
        return out

    best = record
    spent = 0
    for step in np.radians(steps_deg):
        moved = True
        while moved and spent < budget:
            moved = False
            for i in range(len(basis)):
                for sign in (1.0, -1.0):
                    trial = coeffs.copy()
                    trial[i] += sign * step
                    candidate = bent(trial)
                    if not inside(robot, candidate) or spent >= budget:
                        continue
                    spent += 1
                    energy = screen(candidate)
                    if energy < best * (1 - 1e-4):  # beyond the coarse timing's noise
                        best, coeffs, moved = energy, trial, True
                        break
    return None if not np.any(coeffs) else bent(coeffs)


def wider_rounding(
    robot: Robot,
    path_deg: np.ndarray,
    record: float,
    acceleration_limit: float,
    screen: Callable[[np.ndarray], float],
    fractions: tuple[float, ...],
) -> tuple[float, np.ndarray] | None:
    """A candidate's grid path (costing ``record`` timed coarsely) rounded more widely: its
    FIR-smoothed trace built for lower accelerations than the limit (its ``fractions`` of it: a
    wider first filter rounds the corners, lowers and broadens their peaks), each timed coarsely;
    returns the rounding acceleration and trace that beat the candidate, or ``None``."""
    vmax = robot.limits.velocity_rad_s
    found: tuple[float, np.ndarray] | None = None
    for fraction in fractions:
        rounding = acceleration_limit * fraction
        trace = from_path(np.radians(path_deg), velocity_limit=vmax, acceleration_limit=rounding).q
        energy = screen(trace)
        if energy < record:
            record, found = energy, (rounding, trace)
    return found


def _trapezoid(distance: float, duration_s: float, acceleration: float, n: int) -> np.ndarray:
    """Positions at ``n`` samples over ``[0, duration_s]`` of a rest-to-rest move of ``distance``
    (rad) whose speed ramps at ``acceleration`` (raised to what a triangle needs, if more) up to
    the least peak that covers it."""
    a = max(acceleration, 4 * abs(distance) / duration_s**2)
    peak = (a * duration_s - np.sqrt(max(a * a * duration_s**2 - 4 * a * abs(distance), 0.0))) / 2
    ramp = peak / a
    t = np.linspace(0.0, duration_s, n)
    up, down = np.minimum(t, ramp), np.maximum(t - (duration_s - ramp), 0.0)
    cruise = np.clip(t, ramp, duration_s - ramp) - ramp
    covered = a * up**2 / 2 + peak * (cruise + down) - a * down**2 / 2
    if covered[-1] <= 0:
        return np.zeros(n)
    return np.asarray(np.sign(distance) * covered * abs(distance) / covered[-1])


def sequenced(
    robot: Robot,
    start: np.ndarray,
    goal: np.ndarray,
    duration_s: float,
    rate_hz: float,
    acceleration_limit: float,
) -> Trajectory | None:
    """The joints in sequence, from ``start`` to ``goal`` (rad) in ``duration_s``: the joint that
    travels further moves throughout (its speed ramping at :data:`SEQUENCE_ACCELERATION` of the
    limit), the other rests for the first half and moves in the second. No grid path is shaped so
    (an elbow that folds while the shoulder holds, then the shoulder lowering: bench move #10's
    optimum, where every grid path moves the shoulder first), and a timing along a path cannot
    make one joint wait; it is a start for the joint refinement. ``None`` where a joint would
    break the velocity or acceleration limit so."""
    n = round(duration_s * rate_hz) - 1  # the moving samples; one still sample either end
    if n < 8:
        return None
    travel = goal - start
    first = int(np.argmax(np.abs(travel)))
    a = SEQUENCE_ACCELERATION * acceleration_limit
    q = np.tile(start, (n, 1))
    q[:, first] += _trapezoid(travel[first], (n - 1) / rate_hz, a, n)
    late = n // 2
    q[late:, 1 - first] += _trapezoid(travel[1 - first], (n - late - 1) / rate_hz, a, n - late)
    try:
        return from_positions(
            np.vstack([q[:1], q, q[-1:]]), rate_hz=rate_hz, velocity_limit=robot.limits.velocity_rad_s,
            acceleration_limit=acceleration_limit,
        )  # fmt: skip
    except TrajectoryError:
        return None
