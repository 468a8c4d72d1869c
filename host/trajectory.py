"""Trajectories from grid paths: time under the velocity and acceleration limits, corners smoothed.

A grid path is first timed as the paper's assumptions 1–2 say: every move, axial or diagonal, at
the joint velocity limit (assumption 1: constant speed between nodes). Its velocity, sampled at the
trajectory's rate, is then passed through two moving-average (FIR) filters, and positions are its
running integral (the construction of Biagiotti & Melchiorri's FIR trajectory generators):

- a box filter of T₁ ≥ 2·v_max / a_max: the largest velocity jump of a grid path is a reversal,
  2·v_max (Fig. 8a's corner at (45°, 45°)), so after it |q̈| ≤ a_max;
- a second box of T₂ (default T₁/4), which makes the acceleration continuous (limited jerk).

Averaging never raises a maximum, so |q̇| ≤ v_max and |q̈| ≤ a_max hold by construction, and
:func:`from_path` checks them on the samples (common blend-based generators overshoot; this one
cannot, and the check proves it). The filters round the corners as Fig. 8b shows, start and end at
rest with zero acceleration, and preserve the end point exactly (a box filter preserves the
integral). The result lasts the grid path's duration plus T₁ + T₂.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host.errors import TrajectoryError

__all__ = [
    "MAX_RAMP_S",
    "Trajectory",
    "TrajectoryError",
    "check_limits",
    "from_path",
    "from_positions",
    "path_duration_s",
]

# The longest a joint may take to reach the velocity limit from rest, v_max / a_max (s). The first
# box filter lasts twice that (T₁ = 2·v_max / a_max), so this bounds the filter's length, the
# trajectory's memory (2·MAX_RAMP_S·rate samples per joint) and the time added to every move
# (2.5·MAX_RAMP_S at most); an arm that needs longer to get up to speed is not what these limits
# describe.
MAX_RAMP_S = 10.0


@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """Samples at ``rate_hz``: times (s), positions (rad), velocities (rad/s), accelerations (rad/s²),
    each ``(n, joints)``; and the limits it was built under."""

    rate_hz: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    velocity_limit: float
    acceleration_limit: float

    @property
    def duration_s(self) -> float:
        return float(self.t[-1])

    def sample(self, every: int) -> Trajectory:
        """Every ``every``-th sample (and the last one): the stream at a lower rate."""
        index = np.arange(0, len(self.t), every)
        if index[-1] != len(self.t) - 1:
            index = np.append(index, len(self.t) - 1)
        return Trajectory(
            self.rate_hz / every,
            self.t[index],
            self.q[index],
            self.qd[index],
            self.qdd[index],
            self.velocity_limit,
            self.acceleration_limit,
        )


def _box(signal: np.ndarray, width: int) -> np.ndarray:
    """Moving average of ``width`` samples over each column (full convolution: the output is
    ``width − 1`` samples longer and starts and ends at zero)."""
    if width <= 1:
        return signal.copy()
    kernel = np.full(width, 1.0 / width)
    return np.stack([np.convolve(signal[:, j], kernel) for j in range(signal.shape[1])], axis=1)


def check_limits(
    velocity_limit: float, acceleration_limit: float, *, what: str = "acceleration limit"
) -> None:
    """Raise :class:`TrajectoryError` (naming ``what`` for the acceleration limit) unless both limits
    are finite and positive and the ramp from rest to the velocity limit takes at most
    :data:`MAX_RAMP_S`, i.e. ``acceleration_limit ≥ velocity_limit / MAX_RAMP_S``."""
    if not (math.isfinite(velocity_limit) and velocity_limit > 0):
        raise TrajectoryError(
            f"must be a finite positive number of rad/s, got {velocity_limit:g}", setting="velocity limit"
        )
    if not (math.isfinite(acceleration_limit) and acceleration_limit > 0):
        raise TrajectoryError(
            f"must be a finite positive number of rad/s², got {acceleration_limit:g}", setting=what
        )
    ramp_s = velocity_limit / acceleration_limit
    if ramp_s > MAX_RAMP_S:
        raise TrajectoryError(
            f"{acceleration_limit:g} rad/s² would take {ramp_s:g} s to reach the velocity limit of "
            f"{velocity_limit:g} rad/s, more than {MAX_RAMP_S:g} s; the least allowed is "
            f"{velocity_limit / MAX_RAMP_S:g} rad/s²",
            setting=what,
        )


def from_path(
    path_rad: np.ndarray,
    *,
    velocity_limit: float,
    acceleration_limit: float,
    rate_hz: float = 1000.0,
    jerk_fraction: float = 0.25,
) -> Trajectory:
    """The smoothed trajectory of a grid path (``(n, joints)`` radians, 8-connected steps).

    Raises :class:`TrajectoryError` for limits :func:`check_limits` refuses, a rate that is not
    finite and positive, or a path whose steps are uneven.
    """
    path = np.asarray(path_rad, dtype=np.float64)
    if path.ndim != 2 or len(path) < 1:
        raise TrajectoryError("path must be an (n, joints) array with n ≥ 1")
    check_limits(velocity_limit, acceleration_limit)
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise TrajectoryError(f"rate: must be a finite positive number of Hz, got {rate_hz:g}")
    if not 0 <= jerk_fraction <= 1:
        raise TrajectoryError("jerk_fraction must be in [0, 1]")
    joints = path.shape[1]
    steps = np.max(np.abs(np.diff(path, axis=0)), axis=1) if len(path) > 1 else np.zeros(0)
    if len(steps) and np.ptp(steps) > 1e-9 * max(1.0, float(np.max(steps))):
        raise TrajectoryError("grid path steps are not all the same size")
    move_s = float(steps[0]) / velocity_limit if len(steps) else 0.0
    n_path, w1, w2 = _samples(
        move_s * (len(path) - 1), velocity_limit, acceleration_limit, rate_hz, jerk_fraction
    )
    knots = np.arange(len(path)) * move_s
    times = np.arange(n_path + 1) / rate_hz
    q_lin = np.stack([np.interp(times, knots, path[:, j]) for j in range(joints)], axis=1)
    v = np.diff(q_lin, axis=0) * rate_hz  # mean velocity over each sample interval: |v| ≤ v_max
    zero = np.zeros((1, joints))
    # interval velocities, at rest one interval before and after
    vi = np.vstack([zero, _box(_box(v, w1), w2), zero]) if len(v) else np.vstack([zero, zero])
    q = path[0] + np.vstack([zero, np.cumsum(vi, axis=0) / rate_hz])
    q[-1] = path[-1]  # the integral lands there up to rounding: make it exact
    padded = np.vstack([zero, vi])  # padded[k] is the interval before sample k, padded[k+1] the one after
    qd = 0.5 * (padded[:-1] + padded[1:]) if len(padded) > 1 else zero
    qd = np.vstack([qd, zero])
    qdd = np.vstack([np.diff(padded, axis=0) * rate_hz, zero])
    t = np.arange(len(q)) / rate_hz
    traj = Trajectory(rate_hz, t, q, qd, qdd, velocity_limit, acceleration_limit)
    _check(traj)
    return traj


def _samples(
    path_s: float, velocity_limit: float, acceleration_limit: float, rate_hz: float, jerk_fraction: float
) -> tuple[int, int, int]:
    """Sample intervals of :func:`from_path`'s timing: the grid path's (``path_s`` at the velocity
    limit), the first box filter's and the second's."""
    n_path = math.ceil(round(path_s * rate_hz, 9))
    w1 = max(1, math.ceil(round(2 * velocity_limit / acceleration_limit * rate_hz, 9)))
    w2 = max(1, round(w1 * jerk_fraction))
    return n_path, w1, w2


def path_duration_s(
    path_rad: np.ndarray,
    *,
    velocity_limit: float,
    acceleration_limit: float,
    rate_hz: float = 1000.0,
    jerk_fraction: float = 0.25,
) -> float:
    """How long :func:`from_path`'s trajectory of ``path_rad`` lasts (s), without building it: the
    grid path at the velocity limit plus both filters (a path of one node: 0)."""
    path = np.asarray(path_rad, dtype=np.float64)
    if len(path) < 2:
        return 0.0
    step = float(np.max(np.abs(path[1] - path[0])))
    n_path, w1, w2 = _samples(
        step / velocity_limit * (len(path) - 1), velocity_limit, acceleration_limit, rate_hz, jerk_fraction
    )
    # v has n_path intervals; each box of w widens it by w - 1; a still interval at either end
    return (n_path + w1 + w2) / rate_hz if n_path else 0.0


def from_positions(
    q: np.ndarray, *, rate_hz: float, velocity_limit: float, acceleration_limit: float
) -> Trajectory:
    """A trajectory from position samples ``q`` (``(n, joints)`` rad at ``rate_hz``), its velocities
    and accelerations derived as :func:`from_path` derives its own (the mean velocity over each
    sample interval; velocities the mean of the two intervals around a sample, accelerations their
    difference), and its limits checked on the samples. The first and last intervals must be still
    (``q[0] == q[1]``, ``q[-2] == q[-1]``): the trajectory starts and ends at rest with zero
    acceleration. Raises :class:`TrajectoryError` for bad limits or rate, samples that do not start
    and end at rest, or a limit exceeded.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or len(q) < 3:
        raise TrajectoryError("positions must be an (n, joints) array with n ≥ 3")
    check_limits(velocity_limit, acceleration_limit)
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise TrajectoryError(f"rate: must be a finite positive number of Hz, got {rate_hz:g}")
    vi = np.diff(q, axis=0) * rate_hz
    zero = np.zeros((1, q.shape[1]))
    padded = np.vstack([zero, vi])
    qd = np.vstack([0.5 * (padded[:-1] + padded[1:]), zero])
    qdd = np.vstack([np.diff(padded, axis=0) * rate_hz, zero])
    traj = Trajectory(rate_hz, np.arange(len(q)) / rate_hz, q, qd, qdd, velocity_limit, acceleration_limit)
    _check(traj)
    return traj


def _check(traj: Trajectory) -> None:
    tolerance = 1e-9
    if np.max(np.abs(traj.qd), initial=0.0) > traj.velocity_limit * (1 + tolerance):
        raise TrajectoryError(f"velocity {np.max(np.abs(traj.qd)):.6g} exceeds {traj.velocity_limit:g} rad/s")
    if np.max(np.abs(traj.qdd), initial=0.0) > traj.acceleration_limit * (1 + tolerance):
        raise TrajectoryError(
            f"acceleration {np.max(np.abs(traj.qdd)):.6g} exceeds {traj.acceleration_limit:g}"
        )
    if np.any(traj.qd[0] != 0) or np.any(traj.qd[-1] != 0) or np.any(traj.qdd[-1] != 0):
        raise TrajectoryError("trajectory does not start and end at rest")
