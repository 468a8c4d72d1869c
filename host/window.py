"""The energy window: the one interval over which every motion of a comparison is measured.

A comparison asks "be at the goal by the deadline; what does each motion cost from the start to the
deadline plus settling?". The window starts with the motions and lasts the deadline plus
:data:`HOLD_S` of holding, rounded up to whole updates of the power analyzer
(:data:`ANALYZER_UPDATE_S`), so that it spans whole readings (:func:`window_for`). The host's energy
model, its optimiser, the comparison and the streaming all take the window from here.
"""

from __future__ import annotations

import math

__all__ = ["ANALYZER_UPDATE_S", "HOLD_S", "window_for"]

HOLD_S = 0.2  # settling after the deadline that every window includes (s)
ANALYZER_UPDATE_S = 0.05  # the power analyzer's update interval (firmware_sim.analyzer's default), s


def window_for(deadline_s: float, update_s: float = ANALYZER_UPDATE_S) -> float:
    """The window of a comparison with ``deadline_s`` (s): the deadline plus :data:`HOLD_S`, rounded
    up to whole analyzer updates (1.01 s → 1.25 s). Raises ``ValueError`` for a negative or
    non-finite deadline."""
    if not (math.isfinite(deadline_s) and deadline_s >= 0):
        raise ValueError(f"deadline must be a finite number of seconds ≥ 0, got {deadline_s!r}")
    return math.ceil(round((deadline_s + HOLD_S) / update_s, 9)) * update_s
