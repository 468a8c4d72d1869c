"""Transports: move messages over a link. ``open_transport(name, ...)`` picks one by name.

- ``serial`` — :class:`SerialTransport`, COBS frames over any pyserial URL (device path, pty,
  ``loop://``, ``spy://``).
- ``can`` — :class:`CanTransport`, the CAN mapping over any python-can bus (``virtual``,
  ``socketcan``, ``slcan``, ``pcan``, …).

:mod:`protocol.transport.faults` wraps either link in a seeded fault injector.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from protocol.errors import TransportError
from protocol.transport.base import Transport
from protocol.transport.can import CanTransport
from protocol.transport.serial import SerialTransport

__all__ = ["TRANSPORTS", "CanTransport", "SerialTransport", "Transport", "open_transport"]

TRANSPORTS: dict[str, Callable[..., Transport]] = {"serial": SerialTransport.open, "can": CanTransport.open}


def open_transport(name: str, **kwargs: Any) -> Transport:
    """Open a transport by registry name; raises :class:`TransportError` for an unknown name."""
    try:
        opener = TRANSPORTS[name]
    except KeyError:
        raise TransportError(f"unknown transport {name!r}; known: {', '.join(TRANSPORTS)}") from None
    return opener(**kwargs)
