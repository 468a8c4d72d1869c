"""Transports: move messages over a link.

- ``serial`` — :class:`SerialTransport`, COBS frames over any pyserial URL (device path, pty,
  ``loop://``, ``spy://``, ``socket://``).
- ``can`` — :class:`CanTransport`, the CAN mapping over any python-can bus (``virtual``,
  ``socketcan``, ``slcan``, ``pcan``, …).

:mod:`protocol.cli.link_options` is the one set of command-line link options (``--serial``,
python-can's ``-i/-c/-b…``, ``--log``) that both programs take, and opens the link they name.
:mod:`protocol.transport.faults` wraps either link in a seeded fault injector. The backends are
imported on first use, so that code needing only the base class does not pay for python-can.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from protocol.transport.base import Transport

if TYPE_CHECKING:
    from protocol.transport.can import CanTransport
    from protocol.transport.serial import SerialTransport

__all__ = ["CanTransport", "SerialTransport", "Transport"]

_BACKENDS = {"CanTransport": "protocol.transport.can", "SerialTransport": "protocol.transport.serial"}


def __getattr__(name: str) -> Any:
    if name in _BACKENDS:
        return getattr(importlib.import_module(_BACKENDS[name]), name)
    raise AttributeError(f"module 'protocol.transport' has no attribute {name!r}")
