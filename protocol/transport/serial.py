"""Serial transport: COBS frames (:mod:`protocol.framing`) over a pyserial port or URL."""

from __future__ import annotations

import argparse
from typing import Any, Protocol

import serial

from protocol.errors import DecodeError, TransportClosedError, TransportError
from protocol.framing import Deframer, encode_frame
from protocol.messages import Message, decode
from protocol.transport.base import Transport

__all__ = ["SerialTransport", "add_arguments", "from_arguments"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Serial options: ``--port`` (a pyserial URL or device path), ``--baudrate``, ``--node``."""
    group = parser.add_argument_group("serial line (pyserial)")
    group.add_argument("--port", required=True, help="device path, pty or pyserial URL (loop://, spy://…)")
    group.add_argument("--baudrate", type=int, default=1_000_000, help="baud rate (default: 1000000)")
    group.add_argument("--node", type=int, default=1, help="device node id 0..31 (default: 1)")


def from_arguments(args: argparse.Namespace) -> SerialTransport:
    """Open the transport the :func:`add_arguments` options describe."""
    return SerialTransport.open(url=args.port, baudrate=args.baudrate, node_id=args.node)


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

    @classmethod
    def open(cls, *, url: str, baudrate: int = 1_000_000, node_id: int = 1, **kwargs: Any) -> SerialTransport:
        """Open ``url`` with ``serial_for_url`` (a device path, a pty, ``loop://``, ``spy://…``)."""
        try:
            port = serial.serial_for_url(url, baudrate=baudrate, timeout=0, write_timeout=2.0)
        except (serial.SerialException, ValueError) as exc:
            raise TransportError(f"cannot open serial port {url!r}: {exc}") from exc
        return cls(port, node_id, **kwargs)

    @property
    def where(self) -> str:
        name = getattr(self.port, "port", None) or getattr(self.port, "slave_path", None)
        return f"serial {name}" if name else "serial port"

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

    def _recv_raw(self, timeout: float) -> list[Message]:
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
        out: list[Message] = []
        for frame in self.deframer.feed(data):
            if frame.node_id != self.node_id:
                self.foreign += 1
                self.foreign_nodes.add(frame.node_id)
                continue
            try:
                out.append(decode(frame.msg_id, frame.payload))
            except DecodeError as exc:
                self.bad_messages += 1
                self.last_error = exc
        return out

    def _close_raw(self) -> None:
        if self._own_port:
            self.port.close()
