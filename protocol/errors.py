"""The error tree of the ``protocol`` package.

Everything this package raises on bad input or a broken link derives from :class:`ProtocolError`::

    ProtocolError
     ├── RobotDescriptionError (also ValueError)   a robot file is missing, mistyped or impossible
     ├── EncodeError (also ValueError)             a message cannot be encoded (a field out of range)
     ├── DecodeError                               bytes are not a valid message
     │    ├── FramingError                         a serial frame is damaged (COBS, length, CRC)
     │    └── UnknownMessageError                  a message id nobody defined
     ├── SchemaMismatchError                       host and device were built from different definitions
     ├── SessionError                              the peer broke the session contract
     │    └── DeviceFaultError                     the device reported a latched fault
     └── TransportError                            the link itself failed
          ├── TransportTimeoutError (also TimeoutError)
          ├── TransportClosedError                 the port or bus is closed, or the peer went away
          └── PtyUnavailableError                  no POSIX pseudo-terminals here (Windows)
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


class EncodeError(ProtocolError, ValueError):
    """A message field cannot be put on the wire (an integer field out of its range, a bad length)."""


class DecodeError(ProtocolError):
    """Bytes that do not form a valid message: wrong length, unknown enum value, reserved bits set."""


class FramingError(DecodeError):
    """A serial frame is damaged: bad COBS encoding, too short, too long, or a CRC mismatch."""


class UnknownMessageError(DecodeError):
    """A message id that no definition uses."""


class SchemaMismatchError(ProtocolError):
    """The peer's protocol version or schema fingerprint differs from ours."""


class SessionError(ProtocolError):
    """The peer broke the session contract (e.g. acknowledged what was never sent)."""


class DeviceFaultError(SessionError):
    """The device reported a latched fault; ``code`` is its :class:`~protocol.messages.FaultCode`."""

    def __init__(self, message: str, code: int) -> None:
        self.code = code
        super().__init__(message)


class TransportError(ProtocolError):
    """The link failed: a port that cannot be opened, a write that failed."""


class TransportTimeoutError(TransportError, TimeoutError):
    """Nothing arrived within the timeout."""


class TransportClosedError(TransportError):
    """The transport is closed, or the peer closed its end."""


class PtyUnavailableError(TransportError):
    """This platform has no POSIX pseudo-terminals (Windows): the pty links cannot be made."""
