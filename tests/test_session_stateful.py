"""The session under a hostile link, as a hypothesis state machine.

Host client and device endpoint run in lockstep over a python-can ``virtual`` bus — and, in the
second machine, over the serial framing on a pty pair — through fault injectors that drop,
duplicate, reorder, delay and corrupt in both directions. Whatever the schedule:

- every setpoint the device applies was submitted, and they are applied at most once, in order;
- the host never overruns the device's credit (FIFO_OVERFLOW never latches) and never sends a
  malformed setpoint (BAD_SETPOINT never latches);
- the watchdog fires no earlier than its deadline and within one tick after it;
- STOP and CLEAR_FAULT end a stream under loss too: what was pending is dropped, never applied
  later, and the next stream starts cleanly;
- at the end, everything submitted since the last STOP or CLEAR_FAULT has been applied, or the
  session ended in a fault that the host was told about.
"""

from __future__ import annotations

import itertools
import os
from typing import Any

import can
import serial
from hypothesis import HealthCheck, Phase, event, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, initialize, invariant, precondition, rule
from session_harness import Lockstep

from protocol.errors import DeviceFaultError
from protocol.messages import DeviceState, FaultCode
from protocol.session import DeviceConfig
from protocol.transport import CanTransport, SerialTransport
from protocol.transport.faults import FaultPlan, FaultyBus, FaultyPort
from protocol.transport.pty import PtyPort

_channels = itertools.count()

plans = st.builds(
    FaultPlan,
    drop=st.sampled_from([0.0, 0.05, 0.2]),
    duplicate=st.sampled_from([0.0, 0.05, 0.2]),
    reorder=st.sampled_from([0.0, 0.05, 0.2]),
    delay=st.sampled_from([0.0, 0.02, 0.1]),
    corrupt=st.sampled_from([0.0, 0.05, 0.2]),
    max_hold=st.integers(1, 4),
)

CONFIG = DeviceConfig(fifo_depth=8, watchdog_ticks=150, host_timeout_ticks=60_000, heartbeat_ticks=25)


class SessionMachine(RuleBasedStateMachine):
    """The machine; subclasses choose the link."""

    def make_links(self, plan: FaultPlan, seed: int) -> tuple[Any, Any, list[Any]]:
        raise NotImplementedError

    def __init__(self) -> None:
        super().__init__()
        self.rig: Lockstep | None = None
        self.submitted: list[tuple[int, float]] = []  # (target tick, position of joint 0)
        self.faulted = False
        self.last_target = 0
        self.epoch = 0  # index of the first submission since the last STOP or CLEAR_FAULT
        self.dropped: set[int] = set()  # submissions a STOP or CLEAR_FAULT ended before they applied

    @initialize(plan=plans, seed=st.integers(0, 2**32 - 1))
    def open_session(self, plan: FaultPlan, seed: int) -> None:
        host_link, device_link, self.injectors = self.make_links(plan, seed)
        self.rig = Lockstep(host_link, device_link, CONFIG)
        self.rig.host.connect()
        self.rig.host.enable()

    @property
    def r(self) -> Lockstep:
        assert self.rig is not None
        return self.rig

    @precondition(lambda self: not self.faulted)
    @rule(count=st.integers(1, 12), spacing=st.integers(0, 3))
    def submit(self, count: int, spacing: int) -> None:
        start = max(self.r.now + 2, self.last_target + 1)
        for k in range(count):
            target = start + k * spacing
            position = 0.001 * len(self.submitted)
            self.r.host.submit(target, (position, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3)
            self.submitted.append((target, position))
            self.last_target = max(self.last_target, target)

    @precondition(lambda self: not self.faulted)
    @rule()
    def stop(self) -> None:
        """End the stream (a blocking command over the lossy link)."""
        self.r.host.stop()
        self.end_stream()

    @precondition(lambda self: self.faulted)
    @rule()
    def clear_fault(self) -> None:
        self.r.host.clear_fault()
        self.faulted = False
        self.end_stream()

    def end_stream(self) -> None:
        """The device has answered STOP or CLEAR_FAULT: what it had not applied is gone for good."""
        applied = set(self.applied_indices())
        self.dropped |= set(range(self.epoch, len(self.submitted))) - applied
        self.epoch = len(self.submitted)

    @rule(ticks=st.integers(1, 40))
    def run(self, ticks: int) -> None:
        for _ in range(ticks):
            self.step()

    @rule(ticks=st.integers(100, 300))
    def pause(self, ticks: int) -> None:
        """A long run without new setpoints: the stream may stop long enough for the watchdog."""
        self.run(ticks)

    @rule()
    def release_delayed(self) -> None:
        for injector in self.injectors:
            injector.release()

    def step(self) -> None:
        rig = self.r
        before = rig.device.state
        deadline = max(rig.device._last_rx_tick, rig.device._last_target_tick) + CONFIG.watchdog_ticks
        tick = rig.now
        rig.tick()
        if before is DeviceState.STREAMING and rig.device.faults & (1 << FaultCode.WATCHDOG):
            assert deadline <= tick <= deadline + 1, f"watchdog fired at {tick}, deadline {deadline}"
            event("watchdog fired while streaming")
        assert not rig.device.faults & (1 << FaultCode.FIFO_OVERFLOW), "the host overran its credit"
        assert not rig.device.faults & (1 << FaultCode.BAD_SETPOINT)
        if rig.device.faults:
            self.faulted = True
        try:
            rig.host.pump()
        except DeviceFaultError:
            self.faulted = True

    @invariant()
    def applied_exactly_once_in_order(self) -> None:
        if self.rig is None:
            return
        indices = self.applied_indices()
        assert indices == sorted(set(indices)), "applied at most once, in submission order"
        assert not self.dropped & set(indices), "a setpoint of a stopped stream was applied later"
        for k, sp in zip(indices, self.r.applied, strict=True):
            assert sp.target_tick == self.submitted[k][0]

    def applied_indices(self) -> list[int]:
        """Which submissions were applied (each setpoint's θ0 position is 0.001 × its index)."""
        indices = [round(sp.position[0] / 0.001) for sp in self.r.applied]
        for k, sp in zip(indices, self.r.applied, strict=True):
            assert 0 <= k < len(self.submitted) and abs(sp.position[0] - self.submitted[k][1]) < 1e-9
        return indices

    def teardown(self) -> None:
        if self.rig is None:
            return
        try:

            def complete() -> bool:
                return set(range(self.epoch, len(self.submitted))) <= set(self.applied_indices())

            for _ in range(20_000):
                if self.faulted or complete():
                    break
                if self.r.now % 50 == 0:
                    self.release_delayed()
                self.step()
            if self.faulted:
                # the session ended in a fault: the host must be told (the link may need a while)
                for _ in range(5_000):
                    if self.r.host.fault is not None or self.r.host.device_state is DeviceState.FAULT:
                        break
                    if self.r.now % 50 == 0:
                        self.release_delayed()
                    self.step()
                assert self.r.host.fault is not None or self.r.host.device_state is DeviceState.FAULT
            else:
                assert complete(), "everything submitted since the last stop was applied"
            self.applied_exactly_once_in_order()
        finally:
            self.close()

    def close(self) -> None:
        self.r.host_link.close()
        self.r.device_link.close()


class CanSessionMachine(SessionMachine):
    def make_links(self, plan: FaultPlan, seed: int) -> tuple[Any, Any, list[Any]]:
        channel = f"stateful-{os.getpid()}-{next(_channels)}"
        host_bus = FaultyBus(can.Bus(interface="virtual", channel=channel), plan, seed)
        device_bus = FaultyBus(can.Bus(interface="virtual", channel=channel), plan, seed + 1)
        return CanTransport(host_bus), CanTransport(device_bus), [host_bus, device_bus]


class SerialSessionMachine(SessionMachine):
    def make_links(self, plan: FaultPlan, seed: int) -> tuple[Any, Any, list[Any]]:
        pty = PtyPort()
        host_port = FaultyPort(serial.serial_for_url(pty.slave_path, timeout=0), plan, seed)
        device_port = FaultyPort(pty, plan, seed + 1)
        return SerialTransport(host_port), SerialTransport(device_port), [host_port, device_port]


stateful = settings(
    max_examples=60,
    stateful_step_count=30,
    deadline=None,
    derandomize=True,
    phases=[Phase.explicit, Phase.reuse, Phase.generate],
    suppress_health_check=[HealthCheck.too_slow],
)

TestCanSession = stateful(CanSessionMachine).TestCase
TestSerialSession = stateful(SerialSessionMachine).TestCase
