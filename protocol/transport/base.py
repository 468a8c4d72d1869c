"""The transport base class: it owns ``send``, ``recv(timeout)`` and the timeout loop; each backend
implements only the raw parts (python-can's ``BusABC`` pattern)."""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from types import TracebackType
from typing import Any, Protocol

from protocol.crc import crc16_seed
from protocol.errors import TransportClosedError, TransportTimeoutError
from protocol.messages import SCHEMA_FINGERPRINT, Message
from protocol.transport.budget import ReceiveBudget

__all__ = ["FrameListener", "Transport"]


class FrameListener(Protocol):
    """What a transport hands every frame it sends and receives to: a python-can ``Listener``
    (``can.Logger(path)`` writes a bus log), called with one ``can.Message`` at a time."""

    def __call__(self, msg: Any, /) -> None: ...

    def stop(self) -> None: ...


class Transport(ABC):
    """A message link to one device, identified by ``node_id``.

    ``recv(timeout)`` returns the next message or ``None`` when ``timeout`` (seconds; 0 polls,
    ``None`` waits forever) passes; :meth:`recv_or_raise` raises :class:`TransportTimeoutError`
    instead. The transport never reads the clock except to bound a blocking wait, so code driven by
    ticks can poll it with ``timeout=0``. Use it as a context manager to close it.

    ``budget``: a device's receive budget (:mod:`protocol.transport.budget`): each raw read then
    takes at most the line's rate into a bounded buffer, and what does not fit is dropped and
    counted in :attr:`rx_dropped`. A device reads once a tick with :meth:`poll`.
    """

    def __init__(
        self,
        node_id: int,
        fingerprint: int = SCHEMA_FINGERPRINT,
        *,
        listener: FrameListener | None = None,
        own_listener: bool = True,
        budget: ReceiveBudget | None = None,
    ) -> None:
        self.node_id = node_id
        self.budget = budget
        # sees every frame sent (is_rx False) and received, e.g. a can.Logger; stopped on close if
        # owned (one listener may outlive several transports: a log of many links)
        self.listener = listener
        self._own_listener = own_listener
        self.fingerprint = fingerprint
        self.seed = crc16_seed(fingerprint)
        self._inbox: deque[Message] = deque()
        self._closed = False
        self._send_lock = threading.Lock()  # a host's keep-alive thread sends beside its main thread
        self._log_lock = threading.Lock()  # ... while the main thread receives: one frame logged at a time
        self.sent = 0
        self.received = 0
        self.foreign_nodes: set[int] = set()  # node ids of well-formed frames for other nodes seen

    @property
    def where(self) -> str:
        """The link in words, for messages (``serial /dev/ttyUSB0``, ``CAN virtual channel x``)."""
        return type(self).__name__

    @abstractmethod
    def _send_raw(self, message: Message) -> None:
        """Put one message on the link."""

    @abstractmethod
    def _recv_raw(self, timeout: float) -> list[Message]:
        """Wait up to ``timeout`` seconds for bytes or frames; return the messages they completed."""

    def attach(self, listener: FrameListener, *, own: bool = True) -> None:
        """Hand every frame from now on to ``listener`` too; ``own``: stop it when this closes."""
        self.listener, self._own_listener = listener, own

    def _log_frame(self, frame: Any) -> None:
        """Hand one frame to the listener (there is one), never two at once: a log file written from
        the sending and the receiving thread together interleaves its lines."""
        assert self.listener is not None
        with self._log_lock:
            self.listener(frame)

    def _close_raw(self) -> None:  # noqa: B027 - optional hook
        """Release the link (a backend that owns nothing needs no override)."""

    @property
    def rx_dropped(self) -> int:
        """Units (bytes or frames) the receive buffer dropped because it was full (with a budget)."""
        return 0

    @property
    def stats(self) -> dict[str, int]:
        """Counters of what the link saw: sent, received, and the backend's drops."""
        return {"sent": self.sent, "received": self.received, "rx_dropped": self.rx_dropped}

    def send(self, message: Message) -> None:
        """Put ``message`` on the link, whole: sends from several threads never interleave."""
        with self._send_lock:
            if self._closed:
                raise TransportClosedError("transport is closed")
            self._send_raw(message)
            self.sent += 1

    def recv(self, timeout: float | None = 0.0) -> Message | None:
        if self._inbox:
            self.received += 1
            return self._inbox.popleft()
        if self._closed:
            raise TransportClosedError("transport is closed")
        if timeout == 0:  # a poll (the device's, every tick): one look, and no clock read
            self._inbox.extend(self._recv_raw(0.0))
            if self._inbox:
                self.received += 1
                return self._inbox.popleft()
            return None
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = 0.1 if deadline is None else max(0.0, deadline - time.monotonic())
            self._inbox.extend(self._recv_raw(remaining))
            if self._inbox:
                self.received += 1
                return self._inbox.popleft()
            if deadline is not None and time.monotonic() >= deadline:
                return None

    def poll(self) -> list[Message]:
        """One look at the link, as a device takes it once a tick: the messages waiting and those
        one raw read completes (within the budget, if any). Reads no clock."""
        if self._closed:
            raise TransportClosedError("transport is closed")
        out = list(self._inbox)
        self._inbox.clear()
        out.extend(self._recv_raw(0.0))
        self.received += len(out)
        return out

    def recv_or_raise(self, timeout: float) -> Message:
        message = self.recv(timeout)
        if message is None:
            raise TransportTimeoutError(f"no message within {timeout:g} s")
        return message

    def close(self) -> None:
        with self._send_lock:
            closing, self._closed = not self._closed, True
        if closing:
            try:
                self._close_raw()
            finally:
                if self.listener is not None and self._own_listener:
                    self.listener.stop()

    def __enter__(self) -> Transport:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
