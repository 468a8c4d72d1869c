"""The error tree of the ``protocol`` package.

Everything this package raises on bad input derives from :class:`ProtocolError`::

    ProtocolError
     └── RobotDescriptionError (also ValueError)   a robot file is missing, mistyped or impossible
"""

from __future__ import annotations


class ProtocolError(Exception):
    """Base class of every error the protocol package raises."""


class RobotDescriptionError(ProtocolError, ValueError):
    """A robot description is unreadable, misses a key, has a mistyped or an impossible value.

    ``key`` is the dotted TOML key at fault (``"mass.m1"``), or ``None`` for the whole file.
    """

    def __init__(self, message: str, key: str | None = None) -> None:
        self.key = key
        super().__init__(f"{key}: {message}" if key else message)
