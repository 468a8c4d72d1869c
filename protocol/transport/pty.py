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
        """Write what the pty takes now and drop the rest, as a UART without flow control loses
        bytes nobody reads: a device must never block on a host that is absent or slow (the
        framing resynchronises at the next delimiter). Dropped bytes are counted in ``dropped``."""
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        except OSError as exc:
            raise TransportClosedError(f"pty write failed: {exc}") from exc
        self.dropped += len(data) - written
        return written

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            os.close(self._master)
            os.close(self._slave)
