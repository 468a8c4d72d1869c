"""The device's side of the session (:class:`DeviceEndpoint`), driven by the firmware's integer
ticks: it reads no clock."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence

from protocol.limits import Limits
from protocol.messages import (
    ANGLE,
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
from protocol.session.common import (
    SEQ_MOD,
    DeviceConfig,
    DeviceEvent,
    Validator,
    announced_joints,
    event_text,
    seq_diff,
    tick_lead,
)
from protocol.transport.base import Transport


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
