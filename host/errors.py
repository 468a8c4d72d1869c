"""The error tree of the ``host`` package.

Everything this package raises on bad input, a failed stream or a bad file derives from
:class:`HostError` (the link's own failures are the ``protocol`` package's ``ProtocolError``)::

    HostError
     ├── CliError (also ValueError)         a bad command-line value found after parsing; the message
     │                                      names the argument
     ├── PlanningError
     │    ├── GridError (also ValueError)   a step that does not divide the range or makes too many
     │    │                                 nodes, a point off the grid or outside the joint limits
     │    └── NoPathError                   start and goal are not connected (cannot happen on a
     │                                      full 8-connected grid; kept for masked maps)
     ├── TrajectoryError (also ValueError)  limits that cannot be met (not finite, not positive, an
     │    │                                 acceleration too low to ramp up), a malformed path
     │    └── MotionInfeasibleError         a motion the actuators cannot produce (a duty beyond
     │                                      max_duty, a current beyond the limit); the message names
     │                                      the joint, the figure and where
     ├── StreamError                        a stream could not be completed (the device faulted or
     │                                      fell silent, the link failed)
     ├── RecordingError                     a recording that cannot be written, or a file that is not
     │                                      a readable armsim recording
     └── AtlasError (also ValueError)       an atlas that cannot be run or read: a bad move list or
                                            moves file, a store that is not an atlas, a resume whose
                                            settings differ from the stored ones, a batch that failed

An error about one setting of a run says which in :attr:`HostError.setting` (``"deadline"``,
``"stream rate"``, ``"acceleration limit"``, ``"velocity limit"``), and one about one method's motion
names it in :attr:`HostError.method`; the message begins with them (``"optimal: deadline: …"``), and a
command line names its own option for the setting from :attr:`HostError.detail`.
"""

from __future__ import annotations

from typing import Self


class HostError(Exception):
    """Base class of every error the host package raises.

    ``detail`` is what went wrong; ``setting`` the setting of the run it concerns, or ``None``;
    ``method`` the motion method it concerns, or ``None``. The message is them joined by ": ", method
    first. (The attributes survive pickling: a worker's error keeps them.)"""

    def __init__(self, detail: str = "", *, setting: str | None = None, method: str | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.setting = setting
        self.method = method

    def __str__(self) -> str:
        return ": ".join(part for part in (self.method, self.setting, self.detail) if part)

    @property
    def unqualified(self) -> str:
        """The message without the method: the setting and what went wrong."""
        return ": ".join(part for part in (self.setting, self.detail) if part)

    def about(self, method: str) -> Self:
        """The same error (same class, setting and detail) said of ``method``'s motion."""
        return type(self)(self.detail, setting=self.setting, method=method)


class CliError(HostError, ValueError):
    """A bad command-line value found after parsing; the message names the argument."""


class PlanningError(HostError):
    """Planning could not produce a path."""


class GridError(PlanningError, ValueError):
    """A grid or a point on it is invalid; the message says which value and why."""


class NoPathError(PlanningError):
    """No path joins start and goal."""


class TrajectoryError(HostError, ValueError):
    """Limits that cannot be met or a malformed path."""


class MotionInfeasibleError(TrajectoryError):
    """A motion the arm's actuators cannot produce; the message names the joint, the figure that
    limits it and where."""


class StreamError(HostError):
    """The stream could not be completed (the device stopped answering or reported a fault)."""


class RecordingError(HostError):
    """A recording that cannot be written, or a file that is not a readable armsim recording."""


class AtlasError(HostError, ValueError):
    """An atlas that cannot be run or read (bad moves, a store that is not an atlas or was made with
    other settings, a failed batch); the message names the option, file or line."""
