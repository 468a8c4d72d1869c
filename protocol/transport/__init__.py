"""Transports: move messages over a link. ``open_transport(name, ...)`` picks one by name.

- ``serial`` — :class:`SerialTransport`, COBS frames over any pyserial URL (device path, pty,
  ``loop://``, ``spy://``).
- ``can`` — :class:`CanTransport`, the CAN mapping over any python-can bus (``virtual``,
  ``socketcan``, ``slcan``, ``pcan``, …).

:mod:`protocol.transport.faults` wraps either link in a seeded fault injector. The backends are
imported on first use, so that code needing only the base class does not pay for python-can.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from protocol.errors import TransportError
from protocol.transport.base import Transport

if TYPE_CHECKING:
    from protocol.transport.can import CanTransport
    from protocol.transport.serial import SerialTransport

__all__ = ["TRANSPORTS", "CanTransport", "SerialTransport", "Transport", "open_transport"]

# registry: name → (module, class); the class's ``open`` is the constructor
TRANSPORTS: dict[str, tuple[str, str]] = {
    "serial": ("protocol.transport.serial", "SerialTransport"),
    "can": ("protocol.transport.can", "CanTransport"),
}


def _backend(name: str) -> Any:
    module, cls = TRANSPORTS[name]
    return getattr(importlib.import_module(module), cls)


def open_transport(name: str, **kwargs: Any) -> Transport:
    """Open a transport by registry name; raises :class:`TransportError` for an unknown name."""
    if name not in TRANSPORTS:
        raise TransportError(f"unknown transport {name!r}; known: {', '.join(TRANSPORTS)}")
    opener: Callable[..., Transport] = _backend(name).open
    return opener(**kwargs)


def __getattr__(name: str) -> Any:
    for key, (_, cls) in TRANSPORTS.items():
        if name == cls:
            return _backend(key)
    raise AttributeError(f"module 'protocol.transport' has no attribute {name!r}")
