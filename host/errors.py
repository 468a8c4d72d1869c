"""The error tree of the ``host`` package.

::

    HostError
     └── PlanningError
          ├── GridError (also ValueError)   a step that does not divide the range, a point off
          │                                 the grid or outside the joint limits
          └── NoPathError                   start and goal are not connected (cannot happen on a
                                            full 8-connected grid; kept for masked maps)
"""

from __future__ import annotations


class HostError(Exception):
    """Base class of every error the host package raises."""


class PlanningError(HostError):
    """Planning could not produce a path."""


class GridError(PlanningError, ValueError):
    """A grid or a point on it is invalid; the message says which value and why."""


class NoPathError(PlanningError):
    """No path joins start and goal."""
