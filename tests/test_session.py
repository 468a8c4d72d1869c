"""The session contract, scripted: handshake, commands, streaming exactly once in order, flow
control, the watchdog's timing, host loss, rejected setpoints and latched faults."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import pytest
from session_harness import Lockstep

from protocol.errors import DeviceFaultError, SchemaMismatchError, TransportTimeoutError
from protocol.limits import Limits
from protocol.messages import (
    PROTOCOL_VERSION,
    SETPOINT_HORIZON,
    Ack,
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
    JointInfo,
    Message,
    Reject,
    Setpoint,
    StreamEnd,
)
from protocol.session import DeviceConfig, DeviceEndpoint, seq_diff
from protocol.transport import CanTransport, SerialTransport, Transport
from protocol.transport.pty import PtyPort

_channels = itertools.count()


def pair(**kwargs: object) -> tuple[CanTransport, CanTransport]:
    channel = f"session-{os.getpid()}-{next(_channels)}"
    return CanTransport.open(channel=channel, **kwargs), CanTransport.open(channel=channel)  # type: ignore[arg-type]


@pytest.fixture
def rig() -> Iterator[Lockstep]:
    host, device = pair()
    # the watchdog above the harness's 50 ms host heartbeat, the host timeout above that
    rig = Lockstep(host, device, DeviceConfig(fifo_depth=8, watchdog_ticks=120, host_timeout_ticks=500))
    yield rig
    host.close()
    device.close()


def connect(rig: Lockstep) -> None:
    info = rig.host.connect()
    assert info.fifo_depth == rig.config.fifo_depth and info.joint_count == 3
    assert rig.host.enable().status is CommandStatus.OK


def test_seq_diff() -> None:
    assert seq_diff(0, 65535) == 1 and seq_diff(65535, 0) == -1 and seq_diff(5, 5) == 0
    assert seq_diff(32767, 0) == 32767 and seq_diff(32768, 0) == -32768


def test_handshake_and_commands(rig: Lockstep) -> None:
    info = rig.host.connect()
    assert info.state is DeviceState.DISABLED and info.faults == 0 and info.node_id == 1
    assert rig.host.enable().state is DeviceState.HOLDING
    assert rig.host.disable().state is DeviceState.DISABLED


def test_schema_mismatch_is_refused() -> None:
    host, device = pair(fingerprint=0x12345678)
    rig = Lockstep(host, device)
    with pytest.raises(SchemaMismatchError, match="schema 0x"):
        rig.host.connect()
    host.close()
    device.close()


def test_stream_applied_once_in_order_and_never_beyond_credit(rig: Lockstep) -> None:
    connect(rig)
    n = 300  # wraps nothing, but crosses the 8-deep FIFO many times
    for k in range(n):
        rig.host.submit(rig.now + 5 + k // 2, (0.001 * k, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    peak = 0
    while len(rig.applied) < n:
        rig.run(1)
        peak = max(peak, len(rig.device.fifo))
        assert rig.host.in_flight <= rig.config.fifo_depth
    assert [sp.seq for sp in rig.applied] == list(range(n))
    assert peak <= rig.config.fifo_depth
    rig.host.stop()
    assert rig.device.state is DeviceState.HOLDING


def test_sequence_numbers_wrap() -> None:
    port = PtyPort()
    device, host = SerialTransport(port), SerialTransport.open(url=port.slave_path)
    rig = Lockstep(host, device, DeviceConfig(fifo_depth=255, watchdog_ticks=1000, host_timeout_ticks=5000))
    try:
        connect(rig)
        n = 66000
        for _ in range(n):
            rig.host.submit(rig.now + 1, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
        while len(rig.applied) < n:
            rig.run(1)
        seqs = [sp.seq for sp in rig.applied]
        assert seqs == [k & 0xFFFF for k in range(n)]
        assert rig.host.acked == n
    finally:
        host.close()
        device.close()


def test_watchdog_fires_when_the_host_falls_silent_while_streaming(rig: Lockstep) -> None:
    connect(rig)
    for k in range(5):  # far ahead: the stream is still running when the host goes quiet
        rig.host.submit(rig.now + 450 + k, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    rig.run(5)
    assert rig.device.state is DeviceState.STREAMING
    deadline = rig.device.watchdog_deadline
    assert deadline is not None
    fired = None
    for _ in range(300):
        rig.tick()  # the host says nothing at all: no setpoint, no heartbeat
        if fired is None and rig.device.state is DeviceState.FAULT:
            fired = rig.now - 1  # the tick whose service latched it
    assert fired is not None and deadline <= fired <= deadline + 1
    assert rig.device.faults == FaultFlags.WATCHDOG and rig.applied == []
    # latched: setpoints are refused until cleared, and the fault is reported on reconnection,
    # with the silence it latched on as its detail
    reports: list[FaultReport] = []
    rig.host.subscribe(lambda m: reports.append(m) if isinstance(m, FaultReport) else None)
    info = rig.host.connect()
    assert info.state is DeviceState.FAULT and info.faults == FaultFlags.WATCHDOG
    rig.run(2, pump=False)
    with pytest.raises(DeviceFaultError, match="watchdog"):
        rig.host.pump()
    # the latch's own report (still on the link) and the handshake's, both with the same detail
    assert {(r.code, r.detail) for r in reports} == {(FaultCode.WATCHDOG, rig.config.watchdog_ticks)}
    assert rig.host.clear_fault().state is DeviceState.HOLDING
    assert rig.device.faults == FaultFlags.NONE


def test_a_heartbeating_host_keeps_the_watchdog_away(rig: Lockstep) -> None:
    connect(rig)
    rig.host.submit(rig.now + 300, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    rig.run(290)  # beyond the watchdog's 120 ticks, with only heartbeats from the host
    assert rig.device.state is DeviceState.STREAMING and rig.device.faults == FaultFlags.NONE


def test_a_stream_that_runs_dry_ends_in_holding_without_a_fault(rig: Lockstep) -> None:
    connect(rig)
    first = rig.now + 5
    for k in range(5):
        rig.host.submit(first + 2 * k, (0.01 * k, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    ends: list[StreamEnd] = []
    rig.host.subscribe(lambda m: ends.append(m) if isinstance(m, StreamEnd) else None)
    states = []
    for _ in range(rig.config.host_timeout_ticks // 2):  # long past every watchdog
        rig.run(1)
        states.append((rig.now - 1, rig.device.state))
    last_target = first + 8
    assert [sp.seq for sp in rig.applied] == [0, 1, 2, 3, 4]
    # streaming up to the last setpoint's target tick, holding from its end on, no fault
    assert {s for t, s in states if first <= t < last_target} == {DeviceState.STREAMING}
    assert {s for t, s in states if t >= last_target} == {DeviceState.HOLDING}
    assert rig.device.faults == FaultFlags.NONE and rig.host.fault is None
    assert ends == [StreamEnd(last_target, 4, 5)]
    assert rig.host.stream_ends == 1 and rig.host.applied == 5 and rig.device.streams_ran_dry == 1


def test_a_setpoint_after_the_end_starts_a_new_stream_in_sequence(rig: Lockstep) -> None:
    connect(rig)
    rig.host.submit(rig.now + 3, (0.1, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    rig.run(10)
    assert rig.device.state is DeviceState.HOLDING and rig.host.stream_ends == 1
    rig.host.submit(rig.now + 3, (0.2, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    rig.run(2)  # the host sends it after this tick; the device takes it in at the next
    assert rig.device.state is DeviceState.STREAMING  # no fence: the sequence went on
    rig.run(10)
    assert [(sp.seq, sp.position[0]) for sp in rig.applied] == [(0, 0.1), (1, 0.2)]
    assert rig.host.stream_ends == 2 and rig.device.faults == FaultFlags.NONE


def test_a_setpoint_whose_target_tick_has_passed_is_applied_at_once(rig: Lockstep) -> None:
    connect(rig)
    rig.run(20)
    rig.host.submit(rig.now - 10, (0.3, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    rig.host.pump()  # sent now; the device takes it in the tick it arrives
    arrival = rig.now
    rig.run(1)
    assert [sp.seq for sp in rig.applied] == [0] and rig.device.faults == FaultFlags.NONE
    assert rig.host.last_stream_end is not None and rig.host.last_stream_end.tick == arrival


def test_out_of_range_setpoint_is_rejected_never_applied() -> None:
    host, device = pair()

    def validate(sp: Setpoint) -> FaultCode | None:
        return FaultCode.POSITION_LIMIT if abs(sp.position[0]) > 1.0 else None

    rig = Lockstep(host, device, DeviceConfig(watchdog_ticks=1000), validate)
    connect(rig)
    rig.host.submit(rig.now + 3, (0.5, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    rig.host.submit(rig.now + 4, (2.0, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    rig.host.submit(rig.now + 5, (0.6, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    with pytest.raises(DeviceFaultError, match="joint position limit") as err:
        rig.run(50)
    assert err.value.code == FaultCode.POSITION_LIMIT
    # the refused one and everything after it never reach the arm; the fault also drops the FIFO
    assert [sp.position[0] for sp in rig.applied] in ([], [0.5])
    assert rig.device.state is DeviceState.FAULT
    assert rig.host.enable().status is CommandStatus.REFUSED  # latched until cleared
    host.close()
    device.close()


def test_host_lost_latches(rig: Lockstep) -> None:
    connect(rig)
    rig.run(rig.config.host_timeout_ticks + 2, pump=False)  # the host falls silent
    assert rig.device.faults == FaultFlags.HOST_LOST
    assert rig.device.state is DeviceState.FAULT


def test_silent_device_is_reported(rig: Lockstep) -> None:
    connect(rig)
    rig.clock.now += 10.0
    with pytest.raises(TransportTimeoutError, match="silent"):
        rig.host.pump()


def test_wrong_joint_count_is_rejected(rig: Lockstep) -> None:
    connect(rig)
    rig.host.submit(rig.now + 2, (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    with pytest.raises(DeviceFaultError, match="malformed"):
        rig.run(10)
    assert rig.applied == []


def test_setpoints_while_disabled_are_refused(rig: Lockstep) -> None:
    rig.host.connect()
    rig.host.submit(rig.now + 2, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    with pytest.raises(DeviceFaultError, match="not enabled"):
        rig.run(10)
    assert rig.applied == []


@pytest.mark.skipif(
    not __import__("test_transport")._socketcan_available(), reason="no SocketCAN vcan0 on this kernel"
)
def test_stream_over_socketcan_vcan() -> None:
    host, device = (CanTransport.open(interface="socketcan", channel="vcan0") for _ in range(2))
    rig = Lockstep(host, device, DeviceConfig(watchdog_ticks=1000))
    try:
        connect(rig)
        for k in range(200):
            rig.host.submit(rig.now + 2 + k, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
        while len(rig.applied) < 200:
            rig.run(1)
        assert [sp.seq for sp in rig.applied] == list(range(200))
    finally:
        host.close()
        device.close()


def test_a_repeated_command_runs_once() -> None:
    host, device = pair()
    endpoint = DeviceEndpoint(device, DeviceConfig())
    try:
        host.send(Hello(PROTOCOL_VERSION, device.fingerprint, 5))
        endpoint.service(0)
        host.send(Command(CommandCode.ENABLE, 1))
        endpoint.service(1)
        endpoint.latch(FaultCode.OVERCURRENT)
        host.send(Command(CommandCode.CLEAR_FAULT, 2))
        endpoint.service(2)
        assert endpoint.faults == 0
        endpoint.latch(FaultCode.OVERCURRENT)
        host.send(Command(CommandCode.CLEAR_FAULT, 2))  # the same command again (a retry, a duplicate)
        endpoint.service(3)
        assert endpoint.faults == FaultFlags.OVERCURRENT, "a repeat must not run again"
        replies = [m for m in iter(lambda: host.recv(0.05), None) if isinstance(m, CommandResult)]
        assert [r.seq for r in replies] == [1, 2, 2]  # the repeat is answered from the stored result
        host.send(Command(CommandCode.CLEAR_FAULT, 1))  # an older one delivered late: ignored
        endpoint.service(4)
        assert endpoint.faults == FaultFlags.OVERCURRENT
    finally:
        host.close()
        device.close()


def test_refused_enable_keeps_the_drive_off(rig: Lockstep) -> None:
    rig.host.connect()
    rig.device.latch(FaultCode.OVERCURRENT)  # latched while disabled
    result = rig.host.enable()
    assert result.status is CommandStatus.REFUSED and result.state is DeviceState.DISABLED


def test_a_stale_fault_does_not_survive_a_new_session(rig: Lockstep) -> None:
    connect(rig)
    rig.device.latch(FaultCode.OVERCURRENT)
    rig.run(3, pump=False)
    with pytest.raises(DeviceFaultError):
        rig.host.pump()
    rig.device.faults = FaultFlags.NONE  # cleared out of band (a power cycle: disabled again)
    rig.device.state = DeviceState.DISABLED
    info = rig.host.connect()
    assert info.faults == 0
    rig.run(3)  # no stale fault raised


def test_stop_then_a_new_stream_starts_cleanly(rig: Lockstep) -> None:
    connect(rig)
    for k in range(20):
        rig.host.submit(rig.now + 50 + k, (0.001 * k, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    rig.run(5)  # some accepted, none due yet
    result = rig.host.stop()
    assert result.state is DeviceState.HOLDING and rig.applied == []
    assert result.next_seq == rig.device.expected_seq  # the host goes on from where the device is
    for k in range(5):
        rig.host.submit(rig.now + 5 + k, (1.0 + 0.001 * k, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
    rig.run(20)  # all due: the stream ran dry
    assert [round(sp.position[0], 3) for sp in rig.applied] == [1.0, 1.001, 1.002, 1.003, 1.004]


class AckEater(Transport):
    """A device link that loses the device's Acks while ``eating`` (a fault injector for one case)."""

    def __init__(self, inner: CanTransport) -> None:
        super().__init__(inner.node_id)
        self.inner = inner
        self.eating = False

    def _send_raw(self, message: Message) -> None:
        if not (self.eating and isinstance(message, Ack)):
            self.inner.send(message)

    def _recv_raw(self, timeout: float) -> list[Message]:
        message = self.inner.recv(timeout)
        return [] if message is None else [message]

    def _close_raw(self) -> None:
        self.inner.close()


def test_a_host_left_without_credit_by_lost_acks_gets_it_back() -> None:
    # FIFO of 4: the host sends 4 setpoints, which are acknowledged on arrival (credit still 4);
    # the acks sent as they are applied, which raise the credit, are all lost. Nothing is in flight
    # to retransmit: only the ack the device sends with every heartbeat gives the credit back.
    host, device = pair()
    link = AckEater(device)
    config = DeviceConfig(fifo_depth=4, watchdog_ticks=1000, host_timeout_ticks=5000, heartbeat_ticks=50)
    rig = Lockstep(host, link, config)
    try:
        connect(rig)
        start = rig.now + 40
        for k in range(8):
            rig.host.submit(start + k, (0.001 * k, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
        rig.run(30)
        assert rig.host.acked == 4 and rig.host.in_flight == 0 and rig.applied == []
        link.eating = True
        rig.run(20)  # the first four are applied; every ack about it is lost
        link.eating = False
        assert [sp.seq for sp in rig.applied] == [0, 1, 2, 3] and rig.host.acked == 4
        rig.run(2 * config.heartbeat_ticks)
        assert [sp.seq for sp in rig.applied] == list(range(8)), "credit came back with a heartbeat's ack"
    finally:
        host.close()
        link.close()


def test_refusals_answer_and_latch_as_the_document_says() -> None:
    # docs/PROTOCOL.md, "Refusals and faults", row by row, as a scripted exchange with the endpoint.
    host, device = pair()
    limits = Limits.from_radians([(-1.0, 1.0)] * 3, 2.0)
    config = DeviceConfig(fifo_depth=2, watchdog_ticks=60000, host_timeout_ticks=60000)
    ep = DeviceEndpoint(device, config, joint_info=limits.to_joint_info(), reference=lambda: (0.0,) * 3)
    tick = [0]

    def send(*messages: Message) -> list[Message]:
        for m in messages:
            host.send(m)
        tick[0] += 1
        ep.service(tick[0])
        return [m for m in iter(lambda: host.recv(0.05), None) if not isinstance(m, Heartbeat | Ack)]

    def setpoint(
        seq: int, position: float = 0.0, velocity: float = 0.0, joints: int = 3, target: int = 10_000
    ) -> Setpoint:
        return Setpoint(seq, target, (position,) * joints, (velocity,) * joints, (0.0,) * joints)

    command_seq = [0]

    def command(code: CommandCode) -> CommandResult:
        command_seq[0] += 1
        (result,) = [m for m in send(Command(code, command_seq[0])) if isinstance(m, CommandResult)]
        return result

    try:
        replies = send(Hello(PROTOCOL_VERSION ^ 0x80, ep.transport.fingerprint, 7))  # another version
        assert [type(m) for m in replies] == [DeviceInfo] and ep.session is None
        send(Hello(PROTOCOL_VERSION, ep.transport.fingerprint, 7))
        assert send(setpoint(0)) == [Reject(0, FaultCode.NOT_ENABLED)] and ep.faults == FaultFlags.NONE
        command(CommandCode.ENABLE)
        # wrong joint count: refused, latched, detail = its seq
        assert send(setpoint(0, joints=2)) == [
            Reject(0, FaultCode.BAD_SETPOINT), FaultReport(tick[0], FaultCode.BAD_SETPOINT, 1, 0)
        ]  # fmt: skip
        ep.latch(FaultCode.OVERCURRENT)
        # while in FAULT: the lowest latched code, nothing new latched
        assert send(setpoint(0))[-1:] == [Reject(0, FaultCode.BAD_SETPOINT)]
        assert ep.faults == FaultFlags.BAD_SETPOINT | FaultFlags.OVERCURRENT
        assert command(CommandCode.ENABLE).status is CommandStatus.REFUSED
        seq = command(CommandCode.CLEAR_FAULT).next_seq
        # the FIFO full: the one beyond the credit is refused and latches FIFO_OVERFLOW
        replies = send(setpoint(seq), setpoint(seq + 1), setpoint(seq + 2))
        assert replies[0] == Reject(seq + 2, FaultCode.FIFO_OVERFLOW)
        assert replies[1] == FaultReport(tick[0], FaultCode.FIFO_OVERFLOW, 1, seq + 2)
        seq = command(CommandCode.CLEAR_FAULT).next_seq
        assert send(setpoint(seq, position=1.1))[0] == Reject(seq, FaultCode.POSITION_LIMIT)
        seq = command(CommandCode.CLEAR_FAULT).next_seq
        assert send(setpoint(seq, velocity=-2.001))[0] == Reject(seq, FaultCode.VELOCITY_LIMIT)
        assert ep.faults == FaultFlags.VELOCITY_LIMIT and ep.state is DeviceState.FAULT
        # a jump from the reference (0) that the velocity limit cannot make in the ticks given: 0.5
        # rad in 100 ticks at 2 rad/s; the velocity field 0 does not excuse it
        seq = command(CommandCode.CLEAR_FAULT).next_seq
        jump = setpoint(seq, position=0.5, target=tick[0] + 101)
        assert send(jump)[0] == Reject(seq, FaultCode.VELOCITY_LIMIT)
        # the same from the stream's previous setpoint: 0.21 rad in 100 ticks is beyond, 0.19 within
        seq = command(CommandCode.CLEAR_FAULT).next_seq
        start = tick[0] + 300
        assert send(setpoint(seq, target=start)) == []
        assert send(setpoint(seq + 1, position=0.21, target=start + 100))[0] == Reject(
            seq + 1, FaultCode.VELOCITY_LIMIT
        )
        seq = command(CommandCode.CLEAR_FAULT).next_seq
        assert send(setpoint(seq, target=start), setpoint(seq + 1, position=0.19, target=start + 100)) == []
        # a target tick beyond the setpoint horizon
        seq = command(CommandCode.CLEAR_FAULT).next_seq
        far = tick[0] + 1 + SETPOINT_HORIZON + 1
        assert send(setpoint(seq, target=far))[0] == Reject(seq, FaultCode.BAD_SETPOINT)
        assert ep.state is DeviceState.FAULT
        # CLEAR_FAULT while DISABLED: faults cleared, still DISABLED; ENABLE then accepted
        command(CommandCode.DISABLE)
        assert ep.faults == FaultFlags.BAD_SETPOINT and ep.state is DeviceState.DISABLED
        result = command(CommandCode.CLEAR_FAULT)
        assert result.state is DeviceState.DISABLED and ep.faults == FaultFlags.NONE
        assert command(CommandCode.ENABLE).state is DeviceState.HOLDING
    finally:
        host.close()
        device.close()


def test_subscribers_get_every_message_until_they_unsubscribe(rig: Lockstep) -> None:
    got: list[Message] = []
    unsubscribe = rig.host.subscribe(got.append)
    rig.host.connect()
    assert {DeviceInfo, JointInfo, Heartbeat} <= {type(m) for m in got}
    unsubscribe()
    unsubscribe()  # a second call does nothing
    count = len(got)
    rig.run(300)
    assert len(got) == count


def test_a_silent_device_error_says_what_to_check(rig: Lockstep) -> None:
    connect(rig)
    rig.clock.now += 10.0
    with pytest.raises(TransportTimeoutError) as err:
        rig.host.pump()
    text = str(err.value)
    for hint in ("silent for", "controller is running", "CAN virtual:session-", "node id is 1", "bit rate"):
        assert hint in text, text


def test_no_answer_names_the_node_ids_that_did_answer() -> None:
    # The controller is node 5; the host asks node 1: no reply, and the error says node 5 was heard.
    channel = f"session-{os.getpid()}-{next(_channels)}"
    host = CanTransport.open(channel=channel, node_id=1)
    device = CanTransport.open(channel=channel, node_id=5)
    rig = Lockstep(host, device, DeviceConfig(node_id=5))
    rig.host.retries = 2
    try:
        with pytest.raises(TransportTimeoutError) as err:
            rig.host.connect()
        text = str(err.value)
        assert "no reply to Hello after 3 tries" in text and "node id is 1" in text
        assert "frames from node id 5 did arrive" in text, text
    finally:
        host.close()
        device.close()


def test_clear_fault_with_nothing_latched_keeps_the_stream(rig: Lockstep) -> None:
    # A doc-only client found CLEAR_FAULT mid-stream with no fault dropping the FIFO but staying
    # STREAMING, with no StreamEnd, until WATCHDOG latched 0.42 s later: now it changes nothing.
    connect(rig)
    for k in range(10):
        rig.host.submit(50 + 10 * k, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    rig.run(60)
    assert rig.device.state is DeviceState.STREAMING
    result = rig.host.clear_fault()
    assert result.status is CommandStatus.OK and result.state is DeviceState.STREAMING
    rig.run(200)
    assert [sp.seq for sp in rig.applied] == list(range(10)), "every setpoint applied"
    assert rig.host.stream_ends == 1 and rig.device.state is DeviceState.HOLDING
    assert rig.device.faults == FaultFlags.NONE


def test_no_command_runs_and_no_setpoint_is_taken_before_a_session() -> None:
    # A doc-only client enabled the drive and had a setpoint acked with no Hello at all: a host that
    # never says Hello could drive the arm past the one-host rule. Now nothing runs without a session.
    host, device = pair()
    endpoint = DeviceEndpoint(device, DeviceConfig())
    try:
        host.send(Command(CommandCode.ENABLE, 1))
        host.send(Setpoint(0, 100, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3))
        endpoint.service(1)
        replies = [m for m in iter(lambda: host.recv(0.05), None) if isinstance(m, CommandResult | Reject)]
        assert replies[0] == CommandResult(
            CommandCode.ENABLE, 1, CommandStatus.REFUSED, DeviceState.DISABLED, 0, 0
        )
        assert replies[1] == Reject(0, FaultCode.NOT_ENABLED)
        assert endpoint.state is DeviceState.DISABLED and not endpoint.fifo
    finally:
        host.close()
        device.close()


def test_a_target_tick_just_past_modulo_2_32_is_due_at_once() -> None:
    # The horizon judges a target tick's lead modulo 2^32 (the wire's 32 bits), and taking setpoints
    # when due compared them plainly: at tick 3 a target of 2^32 - 8 (tick - 11) passed as past, yet
    # was never taken, and the device stayed STREAMING (found porting the endpoint to C).
    host, device = pair()
    endpoint = DeviceEndpoint(device, DeviceConfig())
    try:
        host.send(Hello(PROTOCOL_VERSION, device.fingerprint, 5))
        endpoint.service(1)
        host.send(Command(CommandCode.ENABLE, 1))
        endpoint.service(2)
        host.send(Setpoint(0, 2**32 - 8, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3))
        endpoint.service(3)
        assert [sp.seq for sp in endpoint.take_due(3)] == [0]
        assert endpoint.state is DeviceState.HOLDING
    finally:
        host.close()
        device.close()
