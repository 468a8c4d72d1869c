"""The host's side of the session (:class:`HostClient`): handshake, commands, and setpoint
streaming with flow control and retransmission. Its clock is a constructor parameter."""

from __future__ import annotations

import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence

from protocol.errors import (
    DeviceFaultError,
    ProtocolError,
    SchemaMismatchError,
    SessionError,
    TransportTimeoutError,
)
from protocol.limits import Limits
from protocol.messages import (
    FAULT_TEXT,
    LATCHED,
    PROTOCOL_VERSION,
    Ack,
    AckFlags,
    Command,
    CommandCode,
    CommandResult,
    DeviceInfo,
    DeviceState,
    FaultCode,
    FaultFlags,
    FaultReport,
    Heartbeat,
    Hello,
    HostHeartbeat,
    JointInfo,
    Message,
    Reject,
    Setpoint,
    StreamEnd,
)
from protocol.session.common import (
    seq_diff,
)
from protocol.transport.base import Transport

DRAIN_LIMIT = 64
"""The most messages the host handles per receive before it goes on to send (setpoints the credit
allows, its heartbeat): a device that sends faster than the host reads must not silence the host."""


class HostClient:
    """The host's side: handshake, commands, and setpoint streaming with flow control and
    retransmission. Call :meth:`pump` often (or use :meth:`wait_until`); blocking calls call ``idle``
    while they wait, if given (lockstep simulation advances the device there). :meth:`pump` raises
    :class:`DeviceFaultError` when the device reports a fault and :class:`TransportTimeoutError`
    when the device falls silent for ``device_timeout`` seconds.

    After :meth:`connect`: ``info`` (DeviceInfo), ``joint_info`` (JointInfo) and ``limits`` (the
    device's :class:`~protocol.limits.Limits`). Counters: ``applied`` (setpoints the device has
    applied this session, as far as its reports have told), ``stream_ends`` (streams that ran dry,
    reported by StreamEnd; the last one in ``last_stream_end``). :meth:`subscribe` delivers every
    message received to a callback.
    """

    def __init__(
        self,
        transport: Transport,
        *,
        clock: Callable[[], float] = time.monotonic,
        retransmit_timeout: float = 0.05,
        heartbeat_period: float = 0.05,
        reply_timeout: float = 0.5,
        device_timeout: float = 2.0,
        retries: int = 4,
        idle: Callable[[], None] | None = None,
    ) -> None:
        self.transport = transport
        self.clock = clock
        self.retransmit_timeout = retransmit_timeout
        self.heartbeat_period = heartbeat_period
        self.reply_timeout = reply_timeout
        self.device_timeout = device_timeout
        self.retries = retries
        self.idle = idle  # called while waiting; in lockstep it advances the simulated device
        self.info: DeviceInfo | None = None
        self.joint_info: JointInfo | None = None
        self.limits: Limits | None = None
        self.device_state: DeviceState | None = None
        self.device_faults = FaultFlags.NONE
        self.fault: DeviceFaultError | None = None
        self.retransmissions = 0
        self._subscribers: list[Callable[[Message], None]] = []
        self._replies: deque[Message] = deque()
        self._reset_stream()
        self._heartbeats = 0
        self._heartbeat_lock = threading.Lock()
        self._command_seq = 0
        self.stale_acks = 0  # acks that claimed more than was ever sent (ignored)
        self.busy: DeviceInfo | None = None  # the device's answer that another session holds it
        self.intruder: SessionError | None = None  # another host's commands or setpoints were seen
        self._connecting = False
        self.session = secrets.randbits(16)
        now = clock()
        self._next_heartbeat = now
        self._last_rx = now

    def _reset_stream(self) -> None:
        self._pending: deque[Setpoint] = deque()  # from acked onwards: sent-unacked, then unsent
        self.submitted = 0  # absolute counts of setpoints (sequence numbers unwrapped)
        self.acked = 0
        self.applied = 0  # setpoints the device applied this session (its reports, unwrapped)
        self.stream_ends = 0
        self.last_stream_end: StreamEnd | None = None
        self._sent = 0  # next absolute index to transmit
        self._sent_high = 0
        self._credit = 0
        self._progress_at = self.clock()
        self._rewound_at = -1

    def subscribe(self, callback: Callable[[Message], None]) -> Callable[[], None]:
        """Call ``callback`` with every message received from now on (after the client has taken
        what it needs from it), in order of arrival; returns the function that unsubscribes it
        (calling that again does nothing). Exceptions the callback raises propagate out of the
        call that received the message."""
        self._subscribers.append(callback)

        def unsubscribe() -> None:
            if callback in self._subscribers:
                self._subscribers.remove(callback)

        return unsubscribe

    # --- session -------------------------------------------------------------------------------------

    def connect(self) -> DeviceInfo:
        """Handshake: Hello, then the device's DeviceInfo and JointInfo. Raises
        :class:`SchemaMismatchError` if the device speaks another schema, :class:`SessionError` if
        its JointInfo contradicts its DeviceInfo, :class:`TransportTimeoutError` if it does not answer."""
        self.session = (self.session + 1) & 0xFFFF
        session = self.session
        hello = Hello(PROTOCOL_VERSION, self.transport.fingerprint, session)
        self.busy = None
        self._connecting = True
        try:
            info = self._request(hello, lambda m: isinstance(m, DeviceInfo) and m.session == session)
        except TransportTimeoutError as exc:
            if self.busy is not None:
                raise SessionError(
                    f"the controller on {self.transport.where} is in another host's session "
                    f"({self.busy.state.name.lower()}): one host per controller; wait until that host "
                    "is done (it hands the controller back disabled) or stop it"
                ) from exc
            raise
        finally:
            self._connecting = False
        assert isinstance(info, DeviceInfo)
        if info.protocol_version != PROTOCOL_VERSION or info.schema_fingerprint != self.transport.fingerprint:
            raise SchemaMismatchError(
                f"device speaks protocol {info.protocol_version} schema 0x{info.schema_fingerprint:08x}, "
                f"this host {PROTOCOL_VERSION} schema 0x{self.transport.fingerprint:08x}: "
                "build both from the same protocol definitions"
            )
        joints = self._request(
            hello, lambda m: isinstance(m, JointInfo) and m.session == session, resend_first=False
        )
        assert isinstance(joints, JointInfo)
        if len(joints.axis) != info.joint_count:
            raise SessionError(
                f"device announced {info.joint_count} joints in DeviceInfo, {len(joints.axis)} in JointInfo"
            )
        self.info, self.joint_info, self.limits = info, joints, Limits.from_joint_info(joints)
        self.device_state, self.device_faults = info.state, info.faults
        self.fault = None  # a new session: what the device reports now is what holds
        codes = info.faults.codes()
        if codes:
            self.fault = DeviceFaultError(
                f"device fault latched before this session: {info.faults.text()}", codes[0]
            )
        self._reset_stream()
        self._credit = info.fifo_depth
        self._command_seq = 0
        return info

    def command(self, code: CommandCode) -> CommandResult:
        """Send a command and wait for its result (commands are idempotent, so retries are safe)."""
        self._command_seq = (self._command_seq + 1) & 0xFF
        seq = self._command_seq
        fencing = code in (CommandCode.STOP, CommandCode.DISABLE, CommandCode.CLEAR_FAULT)
        result = self._request(
            Command(code, seq), lambda m: isinstance(m, CommandResult) and m.code == code and m.seq == seq
        )
        assert isinstance(result, CommandResult)
        self.device_state = result.state
        if code is CommandCode.CLEAR_FAULT:
            self.fault = None
            self.device_faults = FaultFlags.NONE
        if fencing:
            self._rebase(result.next_seq)
        return result

    def _rebase(self, next_seq: int) -> None:
        """The device ended the stream and expects ``next_seq``: drop what is pending and go on from there.
        (Setpoints it dropped are not retransmitted: a stopped stream stays stopped.)"""
        fifo = self.info.fifo_depth if self.info else 0
        base = self._unwrap(next_seq, self._sent_high)
        self._pending.clear()
        self.submitted = self.acked = self._sent = self._sent_high = base
        self._credit = base + fifo
        self._progress_at = self.clock()
        self._rewound_at = -1

    def enable(self) -> CommandResult:
        return self.command(CommandCode.ENABLE)

    def disable(self) -> CommandResult:
        return self.command(CommandCode.DISABLE)

    def clear_fault(self) -> CommandResult:
        return self.command(CommandCode.CLEAR_FAULT)

    def stop(self) -> CommandResult:
        """End the stream: the device drops what it has not applied, decelerates and holds."""
        return self.command(CommandCode.STOP)

    def _request(
        self, message: Message, is_reply: Callable[[Message], bool], *, resend_first: bool = True
    ) -> Message:
        """Send ``message`` until a reply ``is_reply`` accepts arrives; raises
        :class:`TransportTimeoutError` after ``retries + 1`` tries. With ``resend_first`` false the
        first try only waits (the message was just sent and its answer may be on its way already)."""
        if resend_first:
            for stale in [r for r in self._replies if is_reply(r)]:
                self._replies.remove(stale)
        for attempt in range(self.retries + 1):
            if resend_first or attempt:
                self.transport.send(message)
            deadline = self.clock() + self.reply_timeout
            while True:
                for reply in list(self._replies):
                    if is_reply(reply):
                        self._replies.remove(reply)
                        return reply
                if self.clock() >= deadline:
                    break
                self._receive(self._wait(deadline), check_faults=False)
        raise TransportTimeoutError(
            f"no reply to {type(message).__name__} after {self.retries + 1} tries of "
            f"{self.reply_timeout:g} s: {self._silence_hint()}"
        )

    def _silence_hint(self) -> str:
        """What to check when the device does not answer, with what the link has seen."""
        link = self.transport
        hint = (
            f"check that the controller is running, that {link.where} is the port or bus channel it "
            f"is on, that its node id is {link.node_id}, and that the baud rate (serial) or bit rate "
            "(CAN) are the controller's"
        )
        if link.foreign_nodes:
            nodes = ", ".join(str(n) for n in sorted(link.foreign_nodes))
            hint += f"; frames from node id {nodes} did arrive: is that the controller's node id?"
        return hint

    # --- streaming -----------------------------------------------------------------------------------

    def submit(self, target_tick: int, position: Sequence[float], velocity: Sequence[float],
               torque: Sequence[float]) -> int:  # fmt: skip
        """Queue a setpoint; returns its absolute index (its sequence number is that mod 2¹⁶)."""
        index = self.submitted
        self._pending.append(
            Setpoint(index & 0xFFFF, target_tick, tuple(position), tuple(velocity), tuple(torque))
        )
        self.submitted += 1
        return index

    @property
    def in_flight(self) -> int:
        return self._sent - self.acked

    def pump(self, timeout: float = 0.0) -> None:
        """Receive what arrived (waiting up to ``timeout`` for the first), then send what the credit
        allows, retransmit when due and send a heartbeat when due."""
        self._receive(timeout, check_faults=True)
        now = self.clock()
        if self._sent > self.acked and now - self._progress_at > self.retransmit_timeout:
            self._rewind(now)
        limit = min(self._credit, self.submitted)
        pending, send = self._pending, self.transport.send
        while self._sent < limit:
            send(pending[self._sent - self.acked])
            self._sent += 1
        self._sent_high = max(self._sent_high, self._sent)
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self.heartbeat_period
            self._send_heartbeat()

    def _send_heartbeat(self) -> None:
        with self._heartbeat_lock:
            self._heartbeats += 1
            count = self._heartbeats
        self.transport.send(HostHeartbeat(count & 0xFFFFFFFF))

    def keep_alive(self, period: float | None = None) -> Callable[[], None]:
        """Send a HostHeartbeat every ``period`` seconds (default: the heartbeat period) of the wall
        clock from a thread of its own, until the function returned is called or the link fails, so
        that the device hears from this host however busy its own thread is (planning, streaming on
        a loaded machine). For a host on a real link; a lockstep host's heartbeats follow its clock
        (:meth:`pump`). Raises ValueError for a period that is not positive."""
        period = self.heartbeat_period if period is None else period
        if not period > 0:
            raise ValueError(f"keep-alive period must be positive, got {period!r}")
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(period):
                try:
                    self._send_heartbeat()
                except (ProtocolError, OSError):  # the link is gone: the main thread will say so
                    return

        thread = threading.Thread(target=beat, name="armsim-keep-alive", daemon=True)
        thread.start()

        def halt() -> None:
            stop.set()
            if thread is not threading.current_thread():
                thread.join(timeout=5 * period + 2.0)

        return halt

    def wait_until(self, done: Callable[[], bool], timeout: float) -> None:
        """Pump until ``done()``; raises :class:`TransportTimeoutError` after ``timeout`` seconds."""
        deadline = self.clock() + timeout
        while not done():
            if self.clock() > deadline:
                raise TransportTimeoutError(f"timed out after {timeout:g} s")
            self.pump(self._wait(deadline))

    def _wait(self, deadline: float) -> float:
        """How long one receive may block: not at all when an idle hook drives the device."""
        if self.idle is not None:
            self.idle()
            return 0.0
        return min(0.001, max(0.0, deadline - self.clock()))

    def _rewind(self, now: float) -> None:
        if self._sent > self.acked:
            self.retransmissions += self._sent - self.acked
            self._sent = self.acked
        self._progress_at = now
        self._rewound_at = self.acked

    def _receive(self, timeout: float, check_faults: bool) -> None:
        transport = self.transport
        message = transport.recv(timeout)
        now = self.clock()
        if message is None and now - self._last_rx > self.device_timeout:
            raise TransportTimeoutError(
                f"the device has been silent for {now - self._last_rx:.1f} s: {self._silence_hint()}"
            )
        handled = 0
        while message is not None:
            self._last_rx = now
            self._handle(message, now)
            for callback in list(self._subscribers):
                callback(message)
            handled += 1
            if handled >= DRAIN_LIMIT:  # a flood must not keep the host from sending (the watchdog)
                break
            message = transport.recv(0)
        if self.intruder is not None:
            raise self.intruder
        if check_faults and self.fault is not None:
            raise self.fault

    def _unwrap(self, seq: int, reference: int) -> int:
        return reference + seq_diff(seq, reference & 0xFFFF)

    def _count_applied(self, applied: int) -> None:
        """Take a reported applied count (mod 2¹⁶); one beyond what was ever sent is stale (a report
        of an earlier session) and ignored."""
        count = self._unwrap(applied, self.applied)
        if self.applied < count <= self._sent_high:
            self.applied = count

    def _handle(self, message: Message, now: float) -> None:
        if isinstance(message, Ack):
            acked = self._unwrap(message.next_seq, self.acked)
            depth = self.info.fifo_depth if self.info else 0
            credit = self._unwrap(message.credit_limit, self.acked)
            if acked > self._sent_high or credit > self._sent_high + depth:
                # Claims more than was ever sent: the device has already moved on to the sequence a
                # command's result is about to give, or this is a frame delayed past a wrap of the
                # 16-bit numbers (indistinguishable from a future one). Either way it says nothing.
                self.stale_acks += 1
                return
            if acked > self.acked:
                for _ in range(acked - self.acked):
                    self._pending.popleft()
                self.acked = acked
                self._progress_at = now
                self._sent = max(self._sent, acked)
            self._credit = max(self._credit, credit)
            self._count_applied(message.applied)
            if message.flags & AckFlags.GAP and self._rewound_at != self.acked:
                self._rewind(now)
        elif isinstance(message, StreamEnd):
            self._count_applied(message.applied)
            self.stream_ends += 1
            self.last_stream_end = message
        elif isinstance(message, Reject):
            self.fault = DeviceFaultError(
                f"device rejected setpoint {message.seq}: {FAULT_TEXT[message.reason]}", message.reason
            )
        elif isinstance(message, FaultReport):
            if message.active and message.code in LATCHED:
                self.device_faults |= FaultFlags.of(message.code)
                if self.fault is None:
                    self.fault = DeviceFaultError(f"device fault: {FAULT_TEXT[message.code]}", message.code)
        elif isinstance(message, Heartbeat):
            self.device_state, self.device_faults = message.state, message.faults
            self._replies.append(message)
            if message.state is DeviceState.FAULT and self.fault is None:
                codes = message.faults.codes()
                self.fault = DeviceFaultError(
                    f"device in fault: {message.faults.text()}", codes[0] if codes else FaultCode.NONE
                )
        elif isinstance(message, CommandResult):
            self._count_applied(message.applied)
            self._replies.append(message)
        elif isinstance(message, DeviceInfo):
            if message.session != self.session:  # another session's number
                if self._connecting:  # our Hello answered so: another host holds the controller
                    self.busy = message
                elif self.intruder is None:  # another host's Hello taken: it has the controller now
                    self.intruder = SessionError(
                        f"another host opened a session on the controller on {self.transport.where}: "
                        "one host per controller"
                    )
            self._replies.append(message)
        elif isinstance(message, JointInfo):
            self._replies.append(message)
        elif isinstance(message, Command | Setpoint) and self.intruder is None:
            # a host's message on a link where only the device should answer us: another host is
            # commanding this controller (a shared CAN bus); its Hello and heartbeats are harmless
            self.intruder = SessionError(
                f"another host is sending {type(message).__name__}s to the controller on "
                f"{self.transport.where}: one host per controller"
            )
        if len(self._replies) > 64:
            self._replies.popleft()
