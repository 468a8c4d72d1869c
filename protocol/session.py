"""The session layer, both roles side by side: the host's :class:`HostClient` and the device's
:class:`DeviceEndpoint` (docs/PROTOCOL.md, "Session").

Delivery contract: setpoints carry 16-bit sequence numbers; the device accepts only the next one
expected, so every accepted setpoint is accepted once and in order; a gap is dropped and reported
(``AckFlags.GAP``), a repeat ignored (``AckFlags.DUPLICATE``). The host keeps what is not yet
acknowledged and sends it again from the first unacknowledged one (go-back-N) when acks stop
advancing or report a gap.

Flow control: the device's ``credit_limit`` = setpoints retired + FIFO depth (mod 2¹⁶). The host
never sends a sequence number at or beyond it, so the FIFO cannot overflow; since the limit never
decreases, a late or reordered ack is harmless.

End of stream: when the device applies the last setpoint in its FIFO with nothing queued behind
it, the stream has run dry: it goes to HOLDING at that setpoint and says so (:class:`StreamEnd`),
no fault. Watchdog: while streaming, ``watchdog_ticks`` without any message from the host latches
``FaultCode.WATCHDOG``; while enabled, ``host_timeout_ticks`` of silence latches ``HOST_LOST``.

The device endpoint reads no clock: it runs on the firmware's integer ticks, passed in. The host
client's clock is a constructor parameter (``time.monotonic`` by default).
"""

from __future__ import annotations

import enum
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from protocol.can_mapping import MAX_NODE_ID
from protocol.errors import (
    DeviceFaultError,
    ProtocolError,
    SchemaMismatchError,
    SessionError,
    TransportTimeoutError,
)
from protocol.limits import Limits
from protocol.messages import (
    ANGLE,
    FAULT_TEXT,
    LATCHED,
    MAX_JOINTS,
    PROTOCOL_VERSION,
    SETPOINT_HORIZON,
    STREAM_FENCE,
    Ack,
    AckFlags,
    Command,
    CommandCode,
    CommandResult,
    CommandStatus,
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
from protocol.transport.base import Transport

__all__ = [
    "DeviceConfig", "DeviceEndpoint", "DeviceEvent", "HostClient", "Validator", "announced_joints",
    "event_text", "seq_diff", "tick_lead",
]  # fmt: skip

SEQ_MOD = 1 << 16
DRAIN_LIMIT = 64
"""The most messages the host handles per receive before it goes on to send (setpoints the credit
allows, its heartbeat): a device that sends faster than the host reads must not silence the host."""
SETPOINT_FAULTS = frozenset(
    {FaultCode.FIFO_OVERFLOW, FaultCode.POSITION_LIMIT, FaultCode.VELOCITY_LIMIT, FaultCode.BAD_SETPOINT}
)


class DeviceEvent(enum.IntEnum):
    """What the device's readable log records (:attr:`DeviceEndpoint.events`), with its values ``a``
    and ``b``; the C firmware's ``proto_event`` numbers them alike."""

    RAN_DRY = 1  # a: the last setpoint's seq
    FAULT = 2  # a: the fault code latched
    HELLO_BUSY = 3  # a: the refused Hello's session; b: the open session | its state << 16
    SESSION_OPENED = 4  # a: the session
    HELLO_REFUSED = 5  # a: the Hello's schema fingerprint
    FAULTS_CLEARED = 6
    STOPPED = 7  # a: the setpoints dropped


def event_text(kind: DeviceEvent, tick: int, a: int = 0, b: int = 0) -> str:
    """The log line of an event at ``tick``: ``"tick 1200: session 7 opened"``."""
    if kind is DeviceEvent.RAN_DRY:
        what = f"stream ran dry after setpoint {a}: holding"
    elif kind is DeviceEvent.FAULT:
        code = FaultCode(a)
        what = f"fault {code.name}: {FAULT_TEXT[code]}"
    elif kind is DeviceEvent.HELLO_BUSY:
        what = f"hello of session {a} refused: session {b & 0xFFFF} is {DeviceState(b >> 16).name}"
    elif kind is DeviceEvent.SESSION_OPENED:
        what = f"session {a} opened"
    elif kind is DeviceEvent.HELLO_REFUSED:
        what = f"hello refused: schema 0x{a:08x}"
    elif kind is DeviceEvent.FAULTS_CLEARED:
        what = "faults cleared"
    else:
        what = f"stop: holding, {a} setpoints dropped"
    return f"tick {tick}: {what}"


def tick_lead(target: int, tick: int) -> int:
    """How far ``target`` (a 32-bit tick, as the wire carries it) is after ``tick``, in ticks, in
    [−2³¹, 2³¹): the one comparison of a setpoint's target tick with the device's, modulo 2³²."""
    return ((target - tick + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


def seq_diff(a: int, b: int) -> int:
    """Signed distance ``a − b`` of two 16-bit sequence numbers, in [−32768, 32767]."""
    return ((a - b + 0x8000) & 0xFFFF) - 0x8000


@dataclass(frozen=True, slots=True)
class DeviceConfig:
    """The device's session parameters (announced in :class:`DeviceInfo`). Times are in ticks."""

    node_id: int = 1
    joint_count: int = 3
    fifo_depth: int = 32
    control_rate_hz: int = 1000
    watchdog_ticks: int = 400
    host_timeout_ticks: int = 1000
    heartbeat_ticks: int = 100

    def __post_init__(self) -> None:
        if not 0 <= self.node_id <= MAX_NODE_ID:
            raise ValueError(f"node_id must be 0..{MAX_NODE_ID}")
        if not 1 <= self.fifo_depth < STREAM_FENCE:  # a fence must clear every window in flight
            raise ValueError(f"fifo_depth must be 1..{STREAM_FENCE - 1}")
        if not 1 <= self.joint_count <= MAX_JOINTS:
            raise ValueError(f"joint_count must be 1..{MAX_JOINTS}")
        for name in ("watchdog_ticks", "host_timeout_ticks", "heartbeat_ticks", "control_rate_hz"):
            if not 1 <= getattr(self, name) <= 0xFFFF:
                raise ValueError(f"{name} must be 1..65535")


Validator = Callable[[Setpoint], FaultCode | None]


def announced_joints(config: DeviceConfig, joint_info: JointInfo | None) -> JointInfo:
    """What a device of ``config`` announces in JointInfo: ``joint_info``, or limits no wider than
    the wire's when it has none. Raises ValueError if it describes another number of joints."""
    if joint_info is None:
        joint_info = Limits.unbounded(config.joint_count).to_joint_info()
    if len(joint_info.axis) != config.joint_count:
        raise ValueError(
            f"joint_info describes {len(joint_info.axis)} joints, the device {config.joint_count}"
        )
    return joint_info


class DeviceEndpoint:
    """The device's side of the session, driven by the firmware's ticks.

    Each tick the firmware calls :meth:`service` (receive, watchdogs, heartbeat, acks) and then
    :meth:`take_due` (setpoints whose target tick has come, in order).

    ``joint_info`` is what the device announces after DeviceInfo (its joints, limits and position
    loop; the session field is filled in); its limits judge every in-order setpoint by the rule of
    :mod:`protocol.limits` (default: none beyond what the wire carries). ``reference``, where given,
    returns where the firmware's reference is now (rad per joint): then the speed a setpoint implies
    is judged too, from the previous setpoint accepted since the FIFO was last dropped (a stream that
    ran dry does not drop it: a late host's next setpoint is judged from its last) or, for the first
    after the FIFO was dropped (enable, STOP, a fault, a new session), from the reference
    (:meth:`~protocol.limits.Limits.step_violation`). A target tick more than
    :data:`~protocol.messages.SETPOINT_HORIZON` ticks ahead is refused as BAD_SETPOINT. ``validate``
    may refuse a setpoint for further reasons. A refused setpoint is answered by Reject, never
    applied, and latches that fault.

    Callbacks to the firmware: ``on_accept`` with each setpoint accepted into the FIFO, in order (the
    interpolator may look ahead); ``on_clear`` whenever the FIFO is dropped (stop, fault, disable, a
    new session): stop following setpoints and hold; ``on_end`` with the last setpoint when the
    stream ran dry: hold at it.

    Raises ValueError if ``joint_info`` does not describe ``config.joint_count`` joints.
    """

    def __init__(
        self,
        transport: Transport,
        config: DeviceConfig,
        validate: Validator | None = None,
        on_accept: Callable[[Setpoint], None] | None = None,
        on_clear: Callable[[], None] | None = None,
        *,
        joint_info: JointInfo | None = None,
        on_end: Callable[[Setpoint], None] | None = None,
        reference: Callable[[], Sequence[float]] | None = None,
    ) -> None:
        self.transport = transport
        self.config = config
        self.joint_info = joint_info = announced_joints(config, joint_info)
        self.limits = Limits.from_joint_info(joint_info)
        self.validate = validate
        self.on_accept = on_accept
        self.on_clear = on_clear
        self.on_end = on_end
        self.reference = reference
        self._previous: tuple[int, tuple[int, ...]] | None = None  # the stream's last: tick, counts
        self.state = DeviceState.DISABLED
        self.faults = FaultFlags.NONE
        self._details: dict[FaultCode, int] = {}
        self.fifo: deque[Setpoint] = deque()
        self.tick = 0
        self.events: deque[str] = deque(maxlen=256)  # a readable log of protocol events
        self._reset_stream()
        self._last_host_tick = 0
        self._next_heartbeat = 0
        self.session: int | None = None
        self._last_command: CommandResult | None = None
        self.rejected = 0  # setpoints answered with Reject
        self.taken = 0  # setpoints applied (taken from the FIFO when due), over every session
        self.streams_ended = 0  # streams ended by STOP, DISABLE or CLEAR_FAULT, over every session
        self.streams_ran_dry = 0  # streams that ended by themselves (StreamEnd), over every session

    def _reset_stream(self) -> None:
        self.fifo.clear()
        self.expected_seq = 0
        self.retired = 0  # since the session began: taken, dropped or fenced (the credit's basis)
        self.applied = 0  # since the session began: taken from the FIFO at their target tick
        self._ack_due = False
        self._ack_flags = AckFlags.NONE

    # --- firmware-facing -----------------------------------------------------------------------------

    def service(self, tick: int) -> None:
        """Handle everything received, run the watchdogs, send a heartbeat (and with it an ack) when
        due, and an ack if setpoints arrived or were applied since the last."""
        self.tick = tick
        transport = self.transport
        for message in transport.poll():  # one look a tick: the receive budget bounds it
            if not (isinstance(message, Hello) and self._busy_for(message.session)):
                self._last_host_tick = tick  # a refused Hello is no sign of the session's host
            self._handle(message)
        self._watchdogs(tick)
        if tick >= self._next_heartbeat:
            self._next_heartbeat = tick + self.config.heartbeat_ticks
            transport.send(Heartbeat(tick & 0xFFFFFFFF, self.state, self.faults))
            # An ack with every heartbeat too: a host whose last ack was lost, with nothing in
            # flight and no credit left, would otherwise wait for one forever.
            self._ack_due = self._ack_due or self.session is not None
        if self._ack_due:
            self._send_ack()

    def take_due(self, tick: int) -> list[Setpoint]:
        """Pop the setpoints due at ``tick`` (target tick ≤ tick), in sequence order. If that empties
        the FIFO the stream has run dry: the device goes to HOLDING at the last one, calls
        ``on_end`` and reports :class:`StreamEnd`."""
        fifo = self.fifo
        if not fifo or tick_lead(fifo[0].target_tick, tick) > 0 or self.state is not DeviceState.STREAMING:
            return []
        due = []
        while fifo and tick_lead(fifo[0].target_tick, tick) <= 0:
            due.append(fifo.popleft())
        self.retired += len(due)
        self.applied += len(due)
        self.taken += len(due)
        self._ack_due = True
        if not fifo:
            last = due[-1]
            self.state = DeviceState.HOLDING
            self.streams_ran_dry += 1
            self.events.append(event_text(DeviceEvent.RAN_DRY, tick, last.seq))
            if self.on_end is not None:
                self.on_end(last)
            self.transport.send(StreamEnd(tick & 0xFFFFFFFF, last.seq, self.applied & 0xFFFF))
        return due

    @property
    def watchdog_deadline(self) -> int | None:
        """The tick at whose service the watchdog latches unless the host is heard from first, or
        ``None`` while not streaming."""
        if self.state is not DeviceState.STREAMING:
            return None
        return self._last_host_tick + self.config.watchdog_ticks

    def _clear(self) -> None:
        """Drop the FIFO. What it held counts as retired, so the credit (retired + depth) stays right."""
        self._previous = None
        self.retired += len(self.fifo)
        self.fifo.clear()
        if self.on_clear is not None:
            self.on_clear()

    def _fence(self) -> None:
        """End the stream's sequence: move the expected number on by :data:`STREAM_FENCE` (retiring
        as many), so that setpoints of the ended stream still in flight fall behind it and are
        ignored."""
        self.expected_seq = (self.expected_seq + STREAM_FENCE) & 0xFFFF
        self.retired += STREAM_FENCE
        self.streams_ended += 1

    def peek(self) -> Setpoint | None:
        """The next setpoint in the FIFO (for interpolation), or ``None``."""
        return self.fifo[0] if self.fifo else None

    def latch(self, code: FaultCode, detail: int = 0) -> None:
        """Latch a fault: drop the FIFO, hold, refuse setpoints until ClearFault, and report it.
        Raises ValueError for a code that never latches."""
        flag = FaultFlags.of(code)
        first = not self.faults & flag
        self.faults |= flag
        if self.state is not DeviceState.DISABLED:
            self.state = DeviceState.FAULT
        self._clear()
        if first:
            self._details[code] = detail & 0xFFFF
            self.events.append(event_text(DeviceEvent.FAULT, self.tick, code))
            self.transport.send(FaultReport(self.tick & 0xFFFFFFFF, code, 1, detail & 0xFFFF))

    @property
    def credit_limit(self) -> int:
        return (self.retired + self.config.fifo_depth) % SEQ_MOD

    # --- protocol ------------------------------------------------------------------------------------

    def _handle(self, message: Message) -> None:
        if isinstance(message, Setpoint):
            self._on_setpoint(message)
        elif isinstance(message, HostHeartbeat):
            pass
        elif isinstance(message, Hello):
            self._on_hello(message)
        elif isinstance(message, Command):
            last = self._last_command
            if last is not None and not 1 <= (message.seq - last.seq) & 0xFF <= 0x7F:  # not newer
                if message.seq == last.seq and message.code == last.code:
                    self.transport.send(last)  # a retry: answer again, do not run again
                return
            status, state = self._on_command(message.code)
            self._last_command = CommandResult(
                message.code, message.seq, status, state, self.expected_seq, self.applied & 0xFFFF
            )
            self.transport.send(self._last_command)
        # Messages only a device sends are ignored: they can only be echoes or foreign traffic.

    def _busy_for(self, session: int) -> bool:
        """Whether a Hello of ``session`` is refused: another session is open and its host holds
        the drive enabled (HOLDING or STREAMING; it stays so only while that host is heard from)."""
        return (
            self.session is not None
            and session != self.session
            and (self.state is DeviceState.STREAMING or self.state is DeviceState.HOLDING)
        )

    def _on_hello(self, hello: Hello) -> None:
        cfg = self.config
        fingerprint = self.transport.fingerprint
        compatible = hello.protocol_version == PROTOCOL_VERSION and hello.schema_fingerprint == fingerprint
        busy = compatible and self._busy_for(hello.session)
        if busy:  # one host at a time: answered with the open session's number, nothing changes
            assert self.session is not None
            busy_with = self.session | self.state << 16
            self.events.append(event_text(DeviceEvent.HELLO_BUSY, self.tick, hello.session, busy_with))
        elif compatible and hello.session != self.session:  # a repeated Hello only gets its answer again
            if self.state is DeviceState.STREAMING:
                self.state = DeviceState.HOLDING
            self._clear()
            self._reset_stream()
            self.session = hello.session
            self._last_command = None
            self.events.append(event_text(DeviceEvent.SESSION_OPENED, self.tick, hello.session))
        elif not compatible:
            self.events.append(event_text(DeviceEvent.HELLO_REFUSED, self.tick, hello.schema_fingerprint))
        answered = self.session if busy and self.session is not None else hello.session
        self.transport.send(
            DeviceInfo(
                PROTOCOL_VERSION, fingerprint, answered, cfg.node_id, cfg.fifo_depth,
                cfg.control_rate_hz, cfg.joint_count, cfg.watchdog_ticks, cfg.host_timeout_ticks,
                self.state, self.faults,
            )
        )  # fmt: skip
        if not compatible or busy:
            return  # the peer could not decode the rest (its CRC seed and layouts differ), or waits
        info = self.joint_info
        self.transport.send(
            JointInfo(
                hello.session, info.velocity_limit, info.position_tolerance, info.natural_frequency,
                info.damping, info.latency_ticks, info.axis, info.position_min, info.position_max,
            )
        )  # fmt: skip
        for code in self.faults.codes():  # report faults latched before this session
            self.transport.send(FaultReport(self.tick & 0xFFFFFFFF, code, 1, self._details.get(code, 0)))

    def _on_command(self, code: CommandCode) -> tuple[CommandStatus, DeviceState]:
        status = CommandStatus.OK
        if self.session is None:  # no host has said Hello: nobody may drive the arm
            return CommandStatus.REFUSED, self.state
        if code is CommandCode.ENABLE:
            if self.faults:
                status = CommandStatus.REFUSED  # and the drive stays as it is
            elif self.state is DeviceState.DISABLED:
                self.state = DeviceState.HOLDING
        elif code is CommandCode.DISABLE:
            self.state = DeviceState.DISABLED
            self._clear()
            self._fence()
        elif code is CommandCode.CLEAR_FAULT and not self.faults:
            pass  # nothing latched: nothing to clear, and a stream goes on
        elif code is CommandCode.CLEAR_FAULT:
            cleared = self.faults
            self.faults = FaultFlags.NONE
            self._details.clear()
            if self.state is DeviceState.FAULT:
                self.state = DeviceState.HOLDING
            for c in cleared.codes():
                self.transport.send(FaultReport(self.tick & 0xFFFFFFFF, c, 0, 0))
            if cleared:
                self.events.append(event_text(DeviceEvent.FAULTS_CLEARED, self.tick))
            self._clear()
            self._fence()
        elif code is CommandCode.STOP:
            if self.state is DeviceState.STREAMING:
                self.state = DeviceState.HOLDING
                self.events.append(event_text(DeviceEvent.STOPPED, self.tick, len(self.fifo)))
            self._clear()
            self._fence()
            self._ack_due = True
        return status, self.state

    def _on_setpoint(self, sp: Setpoint) -> None:
        self._ack_due = True
        if self.state is DeviceState.FAULT or self.state is DeviceState.DISABLED:
            codes = self.faults.codes()
            refusal = FaultCode.NOT_ENABLED if self.state is DeviceState.DISABLED or not codes else codes[0]
            self.rejected += 1
            self.transport.send(Reject(sp.seq, refusal))
            return
        ahead = seq_diff(sp.seq, self.expected_seq)
        if ahead < 0:
            self._ack_flags |= AckFlags.DUPLICATE
            return
        if ahead > 0:
            self._ack_flags |= AckFlags.GAP
            return
        reason: FaultCode | None = None
        counts: tuple[int, ...] | None = None  # its positions as the wire carries them, if judged
        lead = tick_lead(sp.target_tick, self.tick)
        if len(sp.position) != self.config.joint_count or lead > SETPOINT_HORIZON:
            reason = FaultCode.BAD_SETPOINT
        elif len(self.fifo) >= self.config.fifo_depth:
            reason = FaultCode.FIFO_OVERFLOW
        else:
            reason = self.limits.violation(sp)
            counts = None if self.reference is None else tuple(ANGLE.encode(x) for x in sp.position)
            if reason is None and counts is not None:
                reason = self._step_violation(sp.target_tick, counts)
            if reason is None and self.validate is not None:
                reason = self.validate(sp)
        if reason is not None:
            self.rejected += 1
            self.transport.send(Reject(sp.seq, reason))
            self.latch(reason, sp.seq)
            return
        self.fifo.append(sp)
        if counts is not None:  # what the implied-speed rule judges the next one from
            self._previous = (sp.target_tick, counts)
        if self.on_accept is not None:
            self.on_accept(sp)
        self.expected_seq = (self.expected_seq + 1) & 0xFFFF
        self.state = DeviceState.STREAMING

    def _step_violation(self, target_tick: int, after: tuple[int, ...]) -> FaultCode | None:
        """The implied-speed rule for a setpoint at ``target_tick`` to ``after`` (ANGLE counts): from
        the previous one since the FIFO was dropped, or from the reference."""
        assert self.reference is not None
        if self._previous is not None:  # the stream's, or the one that ran dry: a late host restarts
            tick, before = self._previous
            ticks = tick_lead(target_tick, tick)
        else:
            before = tuple(ANGLE.encode(x) for x in self.reference())
            ticks = tick_lead(target_tick, self.tick)
        return self.limits.step_violation(before, after, ticks, self.config.control_rate_hz)

    def _watchdogs(self, tick: int) -> None:
        silent = tick - self._last_host_tick
        if self.state is DeviceState.STREAMING and silent >= self.config.watchdog_ticks:
            self.latch(FaultCode.WATCHDOG, min(silent, 0xFFFF))
        enabled = self.state is DeviceState.STREAMING or self.state is DeviceState.HOLDING
        if enabled and silent >= self.config.host_timeout_ticks:
            self.latch(FaultCode.HOST_LOST, min(silent, 0xFFFF))

    def _send_ack(self) -> None:
        self.transport.send(Ack(self.expected_seq, self.credit_limit, self.applied & 0xFFFF, self._ack_flags))
        self._ack_due = False
        self._ack_flags = AckFlags.NONE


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
