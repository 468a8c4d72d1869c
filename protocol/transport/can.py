"""CAN transport: the CAN mapping (:mod:`protocol.can_mapping`) over any python-can bus."""

from __future__ import annotations

import argparse
import contextlib
import time
from typing import Any

import can

from protocol.can_mapping import CanReassembler, to_frames
from protocol.errors import TransportClosedError, TransportError
from protocol.messages import Message
from protocol.transport.base import Transport

__all__ = ["CanTransport", "add_arguments", "from_arguments"]

MAX_FRAMES_PER_READ = 64  # a bus that never falls quiet must not hold a reader in one read forever


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's usual bus arguments: ``--interface``, ``--channel``, ``--bitrate``, ``--node``."""
    group = parser.add_argument_group("CAN bus (python-can)")
    group.add_argument(
        "--interface",
        default="virtual",
        help="python-can interface: virtual, socketcan, slcan, pcan, … (default: virtual)",
    )
    group.add_argument(
        "--channel", default="armsim", help="bus channel, e.g. vcan0 or /dev/ttyACM0 (default: armsim)"
    )
    group.add_argument("--bitrate", type=int, default=1_000_000, help="bit rate in bit/s (default: 1000000)")
    group.add_argument("--node", type=int, default=1, help="device node id 0..31 (default: 1)")


def from_arguments(args: argparse.Namespace) -> CanTransport:
    """Open the transport the :func:`add_arguments` options describe."""
    return CanTransport.open(
        interface=args.interface, channel=args.channel, bitrate=args.bitrate, node_id=args.node
    )


class CanTransport(Transport):
    """Messages over classic CAN with 11-bit identifiers. Frames of other node ids are ignored."""

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int = 1,
        *,
        own_bus: bool = True,
        listener: can.Listener | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(node_id, **kwargs)
        self.bus = bus
        self.listener = listener  # sees every frame sent and received, e.g. a can.Logger
        self._own_bus = own_bus
        self.reassembler = CanReassembler(self.seed)
        self._tag = 0
        self.foreign = 0
        self._where = f"CAN {getattr(bus, 'channel_info', 'bus')}"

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
        """Open a python-can bus (``interface``/``channel``/``bitrate``, as python-can names them)."""
        options: dict[str, Any] = {"interface": interface, "channel": channel}
        if bitrate is not None and interface != "virtual":
            options["bitrate"] = bitrate
        if interface == "slcan":
            options["sleep_after_open"] = 0
        try:
            bus = can.Bus(**options)
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            raise TransportError(f"cannot open CAN bus {interface}:{channel}: {exc}") from exc
        transport = cls(bus, node_id, **kwargs)
        transport._where = f"CAN {interface}:{channel}"
        return transport

    @property
    def where(self) -> str:
        return self._where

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
        try:
            for arbitration_id, data in to_frames(message, self.node_id, self.seed, self._tag):
                frame = can.Message(
                    arbitration_id=arbitration_id, data=data, is_extended_id=False, check=True
                )
                self.bus.send(frame)
                if self.listener is not None:  # logged as a Tx frame, stamped as received ones are
                    frame.timestamp, frame.is_rx = time.time(), False
                    self.listener(frame)
        except can.CanError as exc:
            raise TransportClosedError(f"CAN send failed: {exc}") from exc

    def _recv_raw(self, timeout: float) -> list[Message]:
        out: list[Message] = []
        try:
            frame = self.bus.recv(timeout)
            for _ in range(MAX_FRAMES_PER_READ):
                if frame is None:
                    break
                self._take(frame, out)
                frame = self.bus.recv(0)
            else:
                if frame is not None:
                    self._take(frame, out)
        except can.CanError as exc:
            raise TransportClosedError(f"CAN receive failed: {exc}") from exc
        return out

    def _take(self, frame: can.Message, out: list[Message]) -> None:
        if self.listener is not None:
            self.listener(frame)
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
        if self.listener is not None:
            self.listener.stop()
        if self._own_bus:
            # closing a link whose other end is gone: nothing is left to do
            with contextlib.suppress(can.CanError, OSError):
                self.bus.shutdown()
