"""The baselines a saving is measured against.

- ``linear``: the straight joint path as the paper times it (every move at the velocity limit,
  FIR-smoothed: :func:`host.trajectory.from_path`). Its duration is the default deadline.
- ``linear-slowed`` (:data:`SLOWED`): the same straight path slowed uniformly to arrive at a later
  deadline — what anyone would do with the time given, rather than hurry and then hold. It is the
  straight line's trajectory in slow motion, ``q(t·r)`` for a factor ``r < 1``: every velocity is
  ``r`` times the paper's and every acceleration ``r²`` times, so the same limits hold with room to
  spare. It exists only where the deadline is later than ``linear``'s duration (by at least one
  trajectory sample); at the default deadline the two are one motion.

A saving against ``linear`` at a longer deadline counts the straight line's waiting at the goal as
the planner's skill where holding the goal is dear (lowering the arm); there ``linear-slowed`` is
the cheaper straight line. Where the goal is cheap to hold (raising it upright) hurrying there is
cheaper than slowing, and ``linear`` stays the stronger. Reports give the saving against the
cheaper of the two first (:func:`honest_baseline`) and the other beside it.
"""

from __future__ import annotations

import numpy as np

from host.energy import checked_from_path
from host.trajectory import MAX_RAMP_S, Trajectory, path_duration_s
from protocol.robot import Robot

__all__ = ["LINEAR", "SLOWED", "honest_baseline", "slowed_line"]

LINEAR = "linear"  # the paper's baseline
SLOWED = "linear-slowed"  # the straight line slowed uniformly to the deadline
_BISECTIONS = 40  # of the slowing factor: 2⁻⁴⁰ of its range, far below a sample's worth


def honest_baseline(spent_j: dict[str, float | None]) -> str:
    """The baseline a saving is given against first: of the straight lines measured (``spent_j``:
    supply energy by method, ``None`` where there is no figure to compare, e.g. late), the one that
    spent less — the slowed one where the deadline leaves time to wait cheaply on the way, the
    paper's where hurrying to a pose cheap to hold and holding it costs less. Either way the saving
    first given is against the best straight line, not the weaker."""
    figures = {m: spent_j.get(m) for m in (SLOWED, LINEAR)}
    known = {m: e for m, e in figures.items() if e is not None}
    if not known:
        return LINEAR
    return min(known, key=lambda m: known[m])


def slowed_line(
    robot: Robot, path_rad: np.ndarray, deadline_s: float, *, velocity_limit: float, acceleration_limit: float
) -> Trajectory | None:
    """The straight grid path ``path_rad`` (``(n, 2)`` rad) timed as :func:`from_path` times it at
    ``velocity_limit`` and ``acceleration_limit``, then slowed uniformly (velocities × r,
    accelerations × r²) to the longest duration that does not pass ``deadline_s``; checked against
    the actuators as :func:`host.energy.checked_from_path` checks. ``None`` where the path at full
    speed already takes the deadline or more, less one sample (nothing to slow), or has no length.
    Slowing stops where the ramp to the slowed speed would pass :data:`MAX_RAMP_S` (a deadline a
    hundred times the move's): it then arrives before the deadline."""
    path = np.asarray(path_rad, dtype=np.float64)
    rate_hz = 1000.0  # from_path's

    def duration(r: float) -> float:
        return path_duration_s(
            path,
            velocity_limit=velocity_limit * r,
            acceleration_limit=acceleration_limit * r * r,
            rate_hz=rate_hz,
        )

    fast = duration(1.0)
    if len(path) < 2 or fast >= deadline_s - 1.0 / rate_hz + 1e-9:
        return None
    # the slowest factor the ramp allows: (v·r)/(a·r²) ≤ MAX_RAMP_S
    lo = velocity_limit / (acceleration_limit * MAX_RAMP_S) * (1 + 1e-9)
    hi = 1.0  # arrives by the deadline
    if duration(lo) <= deadline_s + 1e-9:
        hi = lo
    else:  # the duration falls as r grows (ceilings make it a staircase): the least r that arrives
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            if duration(mid) <= deadline_s + 1e-9:
                hi = mid
            else:
                lo = mid
    if duration(hi) <= fast + 1e-9:
        return None  # the staircase has no step between the straight line and the deadline
    return checked_from_path(
        robot, path, velocity_limit=velocity_limit * hi, acceleration_limit=acceleration_limit * hi * hi
    )
