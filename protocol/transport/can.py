"""CAN transport: the CAN mapping (:mod:`protocol.can_mapping`) over any python-can bus."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Iterable
from typing import Any

import can

from protocol.can_mapping import CanReassembler, to_frames
from protocol.errors import TransportClosedError, TransportError
from protocol.messages import Message
from protocol.transport.base import Transport

__all__ = ["CanTransport"]

MAX_FRAMES_PER_READ = 64  # a bus that never falls quiet must not hold a reader in one read forever


def _text(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def _backend_failed(exc: Exception) -> TransportError:
    """A bus backend that raised something other than python-can's own errors on what it read
    (python-can 4.6's slcan raises IndexError on a line cut short)."""
    return TransportError(
        f"CAN receive failed: the bus backend could not read what arrived ({_text(exc)}); another "
        "program reading the same port, or a damaged line"
    )


def _receive_failed(exc: can.CanError, where: str) -> TransportClosedError:
    """python-can's error on a receive, with what caused it in words a user can act on: bytes that
    are not the backend's protocol (python-can's slcan on a port that speaks another framing raises
    "Could not read from serial device" over a UnicodeDecodeError), or a port that closed."""
    cause = exc.__cause__ or exc.__context__
    if isinstance(cause, UnicodeError | ValueError):
        return TransportClosedError(
            f"CAN receive failed: {exc} ({_text(cause)}): what arrives on {where} is not what the bus "
            "interface reads (SLCAN lines for -i slcan); check that it is the CAN adapter's port — a "
            "controller served with --serial speaks the serial framing: connect with --serial PORT"
        )
    if isinstance(cause, OSError):
        return TransportClosedError(f"CAN receive failed: {exc} ({_text(cause)}): did the controller stop?")
    return TransportClosedError(f"CAN receive failed: {exc}")


class CanTransport(Transport):
    """Messages over classic CAN with 11-bit identifiers. Frames of other node ids are ignored."""

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int = 1,
        *,
        own_bus: bool = True,
        port_lock: int | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(node_id, **kwargs)
        self.bus = bus
        self._own_bus = own_bus
        self._port_lock = port_lock  # a descriptor holding the lock on the bus's serial port, if any
        self.reassembler = CanReassembler(self.seed)
        self._tag = 0
        self.foreign = 0
        self.where_text = f"CAN {getattr(bus, 'channel_info', 'bus')}"

    @classmethod
    def open(
        cls,
        *,
        interface: str = "virtual",
        channel: str | int = "armsim",
        bitrate: int | None = 1_000_000,
        node_id: int = 1,
        **kwargs: Any,
    ) -> CanTransport:
        """Open a python-can bus (``interface``/``channel``/``bitrate``, as python-can names them),
        exactly as given: python-can's configuration (``CAN_*``, ``~/.canrc``) is not read here, but by
        the command-line options (:mod:`protocol.cli.link_options`)."""
        options: dict[str, Any] = {"interface": interface, "channel": channel, "ignore_config": True}
        if bitrate is not None and interface != "virtual":
            options["bitrate"] = bitrate
        if interface == "slcan":
            options["sleep_after_open"] = 0
        try:
            bus = can.Bus(**options)
        except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
            raise TransportError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
        transport = cls(bus, node_id, **kwargs)
        transport.where_text = f"CAN {interface}:{channel}"
        return transport

    @property
    def where(self) -> str:
        return self.where_text

    @property
    def stats(self) -> dict[str, int]:
        r = self.reassembler
        return {
            **super().stats,
            "bad_frames": r.bad_frames,
            "bad_setpoints": r.bad_setpoints,
            "foreign": self.foreign,
        }

    def _send_raw(self, message: Message) -> None:
        self._tag = (self._tag + 1) & 3
        self._put(to_frames(message, self.node_id, self.seed, self._tag))

    def send_frames(self, frames: Iterable[tuple[int, bytes]]) -> None:
        """Put frames on the bus, in order, that the sender mapped itself (the C firmware's), as
        :meth:`send` puts its frames. Raises :class:`TransportClosedError` if the bus fails."""
        with self._send_lock:
            if self._closed:
                raise TransportClosedError("transport is closed")
            self.sent += self._put(frames)

    def _put(self, frames: Iterable[tuple[int, bytes]]) -> int:
        """Put ``frames`` on the bus in order, each handed to the listener; returns how many.
        Raises :class:`TransportClosedError` if the bus fails."""
        send, listener, message = self.bus.send, self.listener, can.Message
        count = 0
        try:
            for arbitration_id, data in frames:
                frame = message(arbitration_id=arbitration_id, data=data, is_extended_id=False, check=True)
                send(frame)
                count += 1
                if listener is not None:  # logged as a Tx frame, stamped as received ones are
                    frame.timestamp, frame.is_rx = time.time(), False
                    self._log_frame(frame)
        except can.CanError as exc:
            raise TransportClosedError(f"CAN send failed: {exc}") from exc
        except Exception as exc:  # a backend's own failure on what it was given or its port's state
            raise TransportClosedError(f"CAN send failed in the bus backend: {_text(exc)}") from exc
        return count

    def read_frames(self, most: int) -> list[can.Message]:
        """Up to ``most`` frames the bus has waiting, without waiting: the one look a tick of a
        device that reassembles its frames itself. Raises :class:`TransportClosedError` (or
        :class:`TransportError` for a backend's own failure) as :meth:`recv` does."""
        if self._closed:
            raise TransportClosedError("transport is closed")
        recv, listener = self.bus.recv, self.listener
        if most < 1:
            return []
        try:
            frame = recv(0)
            if frame is None:  # most ticks: nothing waiting
                return []
            out: list[can.Message] = []
            while True:
                if listener is not None:
                    if not frame.timestamp:
                        frame.timestamp = time.time()
                    self._log_frame(frame)
                out.append(frame)
                if len(out) >= most:
                    break
                frame = recv(0)
                if frame is None:
                    break
        except can.CanError as exc:
            raise _receive_failed(exc, self.where) from exc
        except Exception as exc:
            raise _backend_failed(exc) from exc
        return out

    @property
    def rx_dropped(self) -> int:
        """Frames the bus's own receive buffer dropped, where it counts them (the simulator's SLCAN
        adapter does)."""
        return int(getattr(self.bus, "rx_dropped", 0))

    def _recv_raw(self, timeout: float) -> list[Message]:
        out: list[Message] = []
        try:
            if self.budget is not None:  # a device's look: at most the frames the bus carries in a tick
                frame, more = self.bus.recv(0), self.budget.per_tick - 1
            else:  # a bus that never falls quiet must not hold a reader in one read forever
                frame, more = self.bus.recv(timeout), MAX_FRAMES_PER_READ
            for _ in range(more):
                if frame is None:
                    return out
                self._take(frame, out)
                frame = self.bus.recv(0)
            if frame is not None:
                self._take(frame, out)
        except can.CanError as exc:
            raise _receive_failed(exc, self.where) from exc
        except Exception as exc:
            raise _backend_failed(exc) from exc
        return out

    def _take(self, frame: can.Message, out: list[Message]) -> None:
        if self.listener is not None:
            if not frame.timestamp:  # a bus that stamps nothing (the SLCAN adapter's device side)
                frame.timestamp = time.time()
            self._log_frame(frame)
        if frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame:
            self.foreign += 1
            return
        done = self.reassembler.feed(frame.arbitration_id, bytes(frame.data))
        if done is None:
            return
        node, message = done
        if node != self.node_id:
            self.foreign += 1
            self.foreign_nodes.add(node)
            return
        out.append(message)

    def _close_raw(self) -> None:
        try:
            if self._own_bus:
                # closing a link whose other end is gone: nothing is left to do
                with contextlib.suppress(can.CanError, OSError):
                    self.bus.shutdown()
        finally:
            if self._port_lock is not None:
                os.close(self._port_lock)
                self._port_lock = None
