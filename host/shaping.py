"""A candidate path reshaped before its timing is refined: its corners rounded wider
(:func:`wider_rounding`), its shape bent by a pattern search on the timing's energy (:func:`bend`),
for :func:`host.optimal.optimal_motion`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from host.trajectory import from_path
from protocol.robot import Robot

__all__ = ["bend", "inside", "wider_rounding"]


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
