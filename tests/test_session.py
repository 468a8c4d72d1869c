"""The session contract, scripted: handshake, commands, streaming exactly once in order, flow
control, the watchdog's timing, host loss, rejected setpoints and latched faults."""

from __future__ import annotations

import itertools
import os
from collections.abc import Iterator

import pytest
from session_harness import Lockstep

from protocol.errors import DeviceFaultError, SchemaMismatchError, TransportTimeoutError
from protocol.messages import (
    Command,
    CommandCode,
    CommandResult,
    CommandStatus,
    DeviceState,
    FaultCode,
    Setpoint,
)
from protocol.session import DeviceConfig, DeviceEndpoint, seq_diff
from protocol.transport import CanTransport, SerialTransport
from protocol.transport.pty import PtyPort

_channels = itertools.count()


def pair(**kwargs: object) -> tuple[CanTransport, CanTransport]:
    channel = f"session-{os.getpid()}-{next(_channels)}"
    return CanTransport.open(channel=channel, **kwargs), CanTransport.open(channel=channel)  # type: ignore[arg-type]


@pytest.fixture
def rig() -> Iterator[Lockstep]:
    host, device = pair()
    rig = Lockstep(host, device, DeviceConfig(fifo_depth=8, watchdog_ticks=20, host_timeout_ticks=500))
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


def test_watchdog_fires_at_its_timeout(rig: Lockstep) -> None:
    connect(rig)
    last_target = rig.now + 10
    for k in range(5):
        rig.host.submit(last_target - 4 + k, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
    fired = None
    for _ in range(200):
        rig.tick()
        try:
            rig.host.pump()
        except DeviceFaultError as exc:
            assert exc.code == FaultCode.WATCHDOG
        if fired is None and rig.device.state is DeviceState.FAULT:
            fired = rig.now - 1  # the tick whose service latched it
    assert len(rig.applied) == 5
    deadline = last_target + rig.config.watchdog_ticks
    assert fired is not None and deadline <= fired <= deadline + 1
    assert rig.device.faults == 1 << FaultCode.WATCHDOG
    # latched: setpoints are refused until cleared, and the fault is reported on reconnection
    info = rig.host.connect()
    assert info.state is DeviceState.FAULT and info.faults == 1 << FaultCode.WATCHDOG
    rig.run(2, pump=False)
    with pytest.raises(DeviceFaultError, match="watchdog"):
        rig.host.pump()
    assert rig.host.clear_fault().state is DeviceState.HOLDING
    assert rig.device.faults == 0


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
        for _ in range(50):
            rig.run(1)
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
    assert rig.device.faults == 1 << FaultCode.HOST_LOST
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
        assert endpoint.faults == 1 << FaultCode.OVERCURRENT, "a repeat must not run again"
        replies = [m for m in iter(lambda: host.recv(0.05), None) if isinstance(m, CommandResult)]
        assert [r.seq for r in replies] == [1, 2, 2]  # the repeat is answered from the stored result
        host.send(Command(CommandCode.CLEAR_FAULT, 1))  # an older one delivered late: ignored
        endpoint.service(4)
        assert endpoint.faults == 1 << FaultCode.OVERCURRENT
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
    rig.device.faults = 0  # cleared out of band (a power cycle)
    rig.device.state = DeviceState.HOLDING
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
    rig.run(20)  # all due, and within the watchdog's 20 ticks after the last
    assert [round(sp.position[0], 3) for sp in rig.applied] == [1.0, 1.001, 1.002, 1.003, 1.004]
