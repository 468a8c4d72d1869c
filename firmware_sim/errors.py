"""The simulator's errors, one tree (protocol errors stay in :mod:`protocol.errors`)::

SimulatorError
└── SimConfigError (also a ValueError): a configuration the rig cannot run, e.g. an initial pose
    outside the joint limits or a node id the protocol cannot address
"""

from __future__ import annotations

__all__ = ["SimConfigError", "SimulatorError"]


class SimulatorError(Exception):
    """Base of every error raised by :mod:`firmware_sim`."""


class SimConfigError(SimulatorError, ValueError):
    """A rig or command-line configuration that cannot be run."""
