"""A serial cable with no latency: the two ends of a connected UNIX socket pair as serial ports.

``socket_pair()`` gives two :class:`SocketPort` objects, each with the small part of pyserial's
interface the serial transport uses. The kernel hands the bytes one end writes to the other at once,
so a device and a host driven by one loop in lockstep (tests, differential runs) see every byte at
the tick it was written, which a pty does not promise (its kernel buffer is pushed to the reader
later). For a host in another process use a pty (:class:`~protocol.transport.pty.PtyPort`).
"""

from __future__ import annotations

import socket

from protocol.errors import TransportClosedError

__all__ = ["SocketPort", "socket_pair"]

MAX_PEEK = 1 << 16


class SocketPort:
    """One end of a connected stream socket, with ``read``/``write``/``in_waiting``/``timeout``
    (reads never block: ``timeout`` is kept for the transport, which sets it to 0)."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self.sock = sock
        self.timeout: float | None = 0.0

    @property
    def in_waiting(self) -> int:
        """Bytes waiting to be read (up to 64 KiB are counted)."""
        try:
            return len(self.sock.recv(MAX_PEEK, socket.MSG_PEEK))
        except BlockingIOError:
            return 0
        except OSError as exc:
            raise TransportClosedError(f"socket port failed: {exc}") from exc

    def read(self, size: int = 1, /) -> bytes:
        try:
            return self.sock.recv(size)
        except BlockingIOError:
            return b""
        except OSError as exc:
            raise TransportClosedError(f"socket port failed: {exc}") from exc

    def write(self, data: bytes, /) -> int:
        self.sock.sendall(data)
        return len(data)

    def close(self) -> None:
        self.sock.close()


def socket_pair() -> tuple[SocketPort, SocketPort]:
    """Two connected ports: what one writes, the other reads at once."""
    a, b = socket.socketpair()
    return SocketPort(a), SocketPort(b)
