"""Serial transport: COBS frames (:mod:`protocol.framing`) over a pyserial port or URL.

A ``listener`` (``can.Logger``: ``--log FILE``) gets the messages as the CAN frames they would be
on the CAN link: the identifiers and data of :func:`protocol.can_mapping.to_frames`, so that one
reader and one DBC serve the logs of both links. A message is logged when it is written and when its
frame is decoded; the COBS framing and the frame CRC are not in the log, and a frame that fails its
CRC or does not decode is not logged (it is counted in :attr:`SerialTransport.stats`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from typing import Any, Protocol

import serial

from protocol.can_mapping import MAX_NODE_ID, to_frames
from protocol.errors import DecodeError, TransportClosedError, TransportError
from protocol.framing import Deframer, encode_frame
from protocol.messages import Message, decode
from protocol.transport.base import Transport
from protocol.transport.budget import ReceiveBudget

__all__ = ["SerialTransport", "lock_port"]

MAX_READ = 1 << 16  # the most one budgeted look takes from the operating system
IN_USE = "another program has it open (locked for exclusive use): one host per controller"


def lock_port(path: str) -> int:
    """Take the lock pyserial's ``exclusive`` takes (``flock``, POSIX) on the port at ``path`` for a
    program that opens it otherwise (python-can's ``slcan``); returns the descriptor that holds it
    (close it to release). Raises :class:`TransportError` if another program holds it or the path
    cannot be opened."""
    import fcntl  # POSIX only: imported where it is used

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError as exc:
        raise TransportError(f"cannot open {path!r}: {exc.strerror}") from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        os.close(fd)
        raise TransportError(f"cannot open {path!r}: {IN_USE}") from exc
    return fd


class Port(Protocol):
    """What the transport needs of a port: pyserial's ``Serial`` or a wrapper of it."""

    timeout: float | None

    @property
    def in_waiting(self) -> int: ...

    def write(self, data: bytes, /) -> int | None: ...

    def read(self, size: int = 1, /) -> bytes: ...

    def close(self) -> None: ...


class SerialTransport(Transport):
    """Messages over a byte stream. Frames from another node id are dropped and counted."""

    def __init__(self, port: Port, node_id: int = 1, *, own_port: bool = True, **kwargs: Any) -> None:
        super().__init__(node_id, **kwargs)
        self.port = port
        self._own_port = own_port
        self.deframer = Deframer(self.seed)
        self.bad_messages = 0
        self.foreign = 0
        self.last_error: DecodeError | None = None
        self._log_tag = 0
        self._ring = bytearray()  # with a budget: bytes received and not yet parsed
        self._log_deframer = Deframer(self.seed)  # log_received's: what a device parsed itself
        self._rx_dropped = 0

    @classmethod
    def open(cls, *, url: str, baudrate: int = 1_000_000, node_id: int = 1, **kwargs: Any) -> SerialTransport:
        """Open ``url`` with ``serial_for_url`` (a device path, a pty, ``loop://``, ``spy://…``), for
        this program alone where the operating system allows it (pyserial's ``exclusive``: a lock a
        second program opening the port the same way is refused): two hosts on one line would read
        each other's bytes. Raises :class:`TransportError` if it cannot be opened or is locked."""
        exclusive = "://" not in url  # a device path; URL handlers have nothing to lock
        try:
            port = serial.serial_for_url(
                url, baudrate=baudrate, timeout=0, write_timeout=2.0, exclusive=exclusive or None
            )
        except (serial.SerialException, ValueError) as exc:
            if "exclusively lock" in str(exc):
                raise TransportError(f"cannot open serial port {url!r}: {IN_USE}") from exc
            raise TransportError(f"cannot open serial port {url!r}: {exc}") from exc
        return cls(port, node_id, **kwargs)

    @property
    def where(self) -> str:
        name = getattr(self.port, "port", None) or getattr(self.port, "slave_path", None)
        return f"serial {name}" if name else "serial port"

    @property
    def rx_dropped(self) -> int:
        return self._rx_dropped

    @property
    def stats(self) -> dict[str, int]:
        d = self.deframer
        return {**super().stats, "bad_frames": d.bad_frames, "dropped_bytes": d.dropped_bytes,
                "bad_messages": self.bad_messages, "foreign": self.foreign}  # fmt: skip

    def _send_raw(self, message: Message) -> None:
        frame = encode_frame(message.ID, self.node_id, message.encode(), self.seed)
        try:
            self.port.write(frame)
        except (serial.SerialException, OSError) as exc:
            raise TransportClosedError(f"serial write failed: {exc}") from exc
        if self.listener is not None:
            self._log(message, self.node_id, received=False)

    def read_waiting(self) -> bytes:
        """What the port has waiting (at most :data:`MAX_READ` bytes), without waiting: the one look
        a tick of a device that frames and parses its bytes itself (the C firmware's). Raises
        :class:`TransportClosedError` if the port fails."""
        if self._closed:
            raise TransportClosedError("transport is closed")
        try:
            waiting = self.port.in_waiting
            if not waiting:
                return b""
            self.port.timeout = 0
            return self.port.read(min(waiting, MAX_READ))
        except (serial.SerialException, OSError) as exc:
            raise TransportClosedError(f"serial read failed: {exc}") from exc

    def write_frames(self, frames: Iterable[bytes]) -> None:
        """Write frames (delimiters included) that the sender encoded itself, one ``write`` each as
        :meth:`send` writes its frames (a listener gets their messages as :meth:`send` logs them).
        Raises :class:`TransportClosedError` if the port fails."""
        with self._send_lock:
            if self._closed:
                raise TransportClosedError("transport is closed")
            write = self.port.write
            for frame in frames:
                try:
                    write(frame)
                except (serial.SerialException, OSError) as exc:
                    raise TransportClosedError(f"serial write failed: {exc}") from exc
                self.sent += 1
                if self.listener is not None:
                    for decoded in Deframer(self.seed).feed(frame):
                        self._log(decode(decoded.msg_id, decoded.payload), decoded.node_id, received=False)

    def log_received(self, frame_bytes: bytes) -> None:
        """Hand a listener the messages of bytes that a device parsed itself (see :meth:`write_frames`)."""
        if self.listener is not None:
            for frame in self._log_deframer.feed(frame_bytes):
                try:
                    message = decode(frame.msg_id, frame.payload)
                except DecodeError:
                    continue
                self._log(message, frame.node_id, received=True)

    def _read_budgeted(self, budget: ReceiveBudget) -> bytes:
        """One look: what the port has waiting into the bounded buffer (the rest dropped and
        counted), and at most ``per_tick`` bytes out of it."""
        ring = self._ring
        data = self.read_waiting()
        if data:
            room = budget.capacity - len(ring)
            if len(data) > room:
                self._rx_dropped += len(data) - room
                data = data[: max(room, 0)]
            ring += data
        chunk = bytes(ring[: budget.per_tick])
        del ring[: budget.per_tick]
        return chunk

    def _recv_raw(self, timeout: float) -> list[Message]:
        if self.budget is not None:
            return self._parse(self._read_budgeted(self.budget))
        try:
            waiting = self.port.in_waiting
            if not waiting:
                self.port.timeout = timeout
                data = self.port.read(1)
                waiting = self.port.in_waiting if data else 0
                if waiting:
                    data += self.port.read(waiting)
            else:
                self.port.timeout = 0
                data = self.port.read(waiting)
        except (serial.SerialException, OSError) as exc:
            raise TransportClosedError(f"serial read failed: {exc}") from exc
        return self._parse(data)

    def _parse(self, data: bytes) -> list[Message]:
        out: list[Message] = []
        for frame in self.deframer.feed(data):
            ours = frame.node_id == self.node_id
            if not ours:
                self.foreign += 1
                self.foreign_nodes.add(frame.node_id)
                if self.listener is None:
                    continue
            try:
                message = decode(frame.msg_id, frame.payload)
            except DecodeError as exc:
                if ours:
                    self.bad_messages += 1
                    self.last_error = exc
                continue
            if self.listener is not None:
                self._log(message, frame.node_id, received=True)
            if ours:
                out.append(message)
        return out

    def _log(self, message: Message, node_id: int, *, received: bool) -> None:
        """Hand ``message`` to the listener as the CAN frames it would be (see the module doc)."""
        import can  # python-can: only for a logged link

        assert self.listener is not None
        if not 0 <= node_id <= MAX_NODE_ID:  # a serial node id no CAN identifier can carry
            return
        self._log_tag = (self._log_tag + 1) & 3
        now = time.time()
        for arbitration_id, data in to_frames(message, node_id, self.seed, self._log_tag):
            frame = can.Message(
                timestamp=now, arbitration_id=arbitration_id, data=data, is_extended_id=False, is_rx=received
            )
            self._log_frame(frame)

    def _close_raw(self) -> None:
        if self._own_port:
            self.port.close()
