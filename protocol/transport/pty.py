"""A pseudo-terminal as a serial port: the device side of a virtual serial cable.

``PtyPort()`` opens a pty pair, puts it in raw mode and serves the master end with the small part
of pyserial's interface the serial transport uses; ``slave_path`` is what the other side (a host in
any process) opens with pyserial, exactly as it would open a USB-serial adapter. POSIX only.
"""

from __future__ import annotations

import array
import fcntl
import os
import select
import termios
import tty

from protocol.errors import TransportClosedError

__all__ = ["PtyPort"]


class PtyPort:
    """The master end of a pty pair, with ``read``/``write``/``in_waiting``/``timeout``."""

    def __init__(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline: bytes pass untouched
        attrs = termios.tcgetattr(self._master)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._master, termios.TCSANOW, attrs)
        os.set_blocking(self._master, False)
        self.slave_path = os.ttyname(self._slave)
        self.timeout: float | None = 0.0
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
        view = memoryview(data)
        while view:
            try:
                written = os.write(self._master, view)
            except BlockingIOError:
                select.select([], [self._master], [], 1.0)
                continue
            except OSError as exc:
                raise TransportClosedError(f"pty write failed: {exc}") from exc
            view = view[written:]
        return len(data)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self._master)
            os.close(self._slave)
