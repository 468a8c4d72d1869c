"""A pseudo-terminal as a serial port: the device side of a virtual serial cable.

``PtyPort()`` opens a pty pair, puts it in raw mode and serves the master end with the small part
of pyserial's interface the serial transport uses; ``slave_path`` is what the other side (a host in
any process) opens with pyserial, exactly as it would open a USB-serial adapter. POSIX only.
"""

from __future__ import annotations

import array
import os
import select

from protocol.errors import PtyUnavailableError, TransportClosedError

try:
    import fcntl
    import termios
    import tty
except ImportError as exc:  # Windows: no pseudo-terminals
    raise PtyUnavailableError(
        "a pseudo-terminal (pty) needs a POSIX system such as Linux or macOS; here, use a python-can "
        "bus (the default in-process virtual bus, or -i/-c) or a real serial port (--serial PORT)"
    ) from exc

__all__ = ["PtyPort"]


class PtyPort:
    """The master end of a pty pair, with ``read``/``write``/``in_waiting``/``timeout``."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        self._rest = b""  # the end of a frame the pty took only part of, sent before anything else
        tty.setraw(self._slave)  # no echo, no line discipline: bytes pass untouched
        attrs = termios.tcgetattr(self._master)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._master, termios.TCSANOW, attrs)
        os.set_blocking(self._master, False)
        self.slave_path = os.ttyname(self._slave)
        self.timeout: float | None = 0.0
        self.dropped = 0  # bytes written while the pty's buffer was full (nobody reading)
        self._closed = False

    def fileno(self) -> int:
        """The master end's descriptor (for select)."""
        return self._master

    @property
    def in_waiting(self) -> int:
        buf = array.array("i", [0])
        try:
            fcntl.ioctl(self._master, termios.FIONREAD, buf, True)
        except OSError as exc:
            raise TransportClosedError(f"pty closed: {exc}") from exc
        return buf[0]

    def read(self, size: int = 1) -> bytes:
        if self.timeout != 0.0:
            ready, _, _ = select.select([self._master], [], [], self.timeout)
            if not ready:
                return b""
        try:
            return os.read(self._master, size)
        except BlockingIOError:
            return b""
        except OSError as exc:  # EIO once the other side has gone
            raise TransportClosedError(f"pty read failed: {exc}") from exc

    def write(self, data: bytes) -> int:
        """Write ``data`` (one frame or line) without ever blocking, as a UART without flow control
        sends whether or not anyone listens: a device must not stall on a host that is absent or
        slow. Frames are never cut: if the pty takes only part of one, the rest goes out before
        anything else (at the next write); while that rest cannot go out, new frames are dropped
        whole and counted in ``dropped`` (bytes). Returns the bytes taken (all or none)."""
        if self._rest:
            self._rest = self._rest[self._send(self._rest) :]
            if self._rest:
                self.dropped += len(data)
                return 0
        sent = self._send(data)
        if sent == 0 and data:
            self.dropped += len(data)
            return 0
        self._rest = data[sent:]
        return len(data)

    def _send(self, data: bytes) -> int:
        try:
            return os.write(self._master, data)
        except BlockingIOError:
            return 0
        except OSError as exc:
            raise TransportClosedError(f"pty write failed: {exc}") from exc

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self._master)
            os.close(self._slave)
