"""The C device against the Python model, tick by tick, on real links: the harness of
``tests/test_firmware_c_device.py`` (hypothesis draws the knobs) and ``bench/bench_device.py``.

:class:`Twins` builds two rigs of one robot and pose, one on each firmware — the C device
(:class:`~firmware_sim.firmware.native_protocol.NativeDevice`: ISR, session, receive budget, framing
or CAN mapping, Telemetry, all C) and the Python model (its ISR with
:class:`~protocol.session.DeviceEndpoint` and the transport's own budget and framing) — each on its
own link of one kind: a serial line (:func:`~protocol.transport.socketpair.socket_pair`: both
devices read what was written before their tick, which a pty does not promise) or a python-can
``virtual`` bus. Every tick the same host traffic is written to both links,
both rigs step, and everything is compared: the bytes or frames each device put on its link, the
duties, torques and sensed state of the ISR, the reference, the plant's state, the session's state,
faults, counters and FIFO, and what the receive path dropped. A difference raises :class:`Mismatch`.

:func:`run_scenario` drives them with host traffic a seed and :class:`Knobs` draw: sessions opened,
refused and taken over; commands in any order; setpoint streams that follow the reference smoothly
and ones that break the position, velocity and implied-speed limits, the horizon, the sequence and
the FIFO; host heartbeats and host silence (watchdog, host lost); garbage, damaged frames (bit flips,
truncation), frames for other nodes and floods beyond the receive budget.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import random
import socket
from dataclasses import dataclass
from typing import Any

import can

from firmware_sim.errors import SimConfigError
from firmware_sim.firmware import native_protocol
from firmware_sim.rig import Rig, RigConfig
from protocol.can_mapping import to_frames
from protocol.framing import encode_frame
from protocol.messages import (
    PROTOCOL_VERSION,
    SCHEMA_FINGERPRINT,
    Command,
    CommandCode,
    Hello,
    HostHeartbeat,
    Message,
    Setpoint,
)
from protocol.robot import Actuator, Robot
from protocol.session import DeviceConfig
from protocol.transport import CanTransport, SerialTransport
from protocol.transport.budget import ReceiveBudget
from protocol.transport.socketpair import socket_pair

__all__ = ["KNOB_CHOICES", "Knobs", "Mismatch", "Twins", "run_scenario"]

_channels = itertools.count()


class Mismatch(AssertionError):
    """The C device and the Python model differ: in what, and at which tick."""


class _Side:
    """One rig on its link, with the host's end of the link."""

    def __init__(
        self, robot: Robot, config: RigConfig, link: str, budget: ReceiveBudget, actuator: Actuator | None
    ) -> None:
        self.link = link
        if link == "serial":
            device_end, host_end = socket_pair()
            self.host_sock: socket.socket | None = host_end.sock
            transport: SerialTransport | CanTransport = SerialTransport(device_end, budget=budget)
            self.host_bus: can.BusABC | None = None
        else:
            channel = f"twins-{os.getpid()}-{next(_channels)}"
            transport = CanTransport.open(channel=channel, budget=budget)
            self.host_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
            self.host_sock = None
        self.transport = transport
        try:
            self.rig = Rig(robot, transport, config, actuator)
        except BaseException:
            self.close()
            raise
        self.rig.log_digest = False

    def write(self, unit: bytes | tuple[int, bytes, bool]) -> None:
        if self.host_sock is not None:
            assert isinstance(unit, bytes)
            self.host_sock.sendall(unit)
        else:
            assert self.host_bus is not None and isinstance(unit, tuple)
            arbitration_id, data, extended = unit
            self.host_bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended))

    def output(self) -> list[Any]:
        """What the device put on its link since the last call: bytes, or (id, data) frames."""
        if self.host_sock is not None:
            chunks = []
            while True:
                try:
                    chunk = self.host_sock.recv(1 << 16)
                except BlockingIOError:
                    break
                if not chunk:
                    break
                chunks.append(chunk)
            return [b"".join(chunks)]
        assert self.host_bus is not None
        frames = []
        while (frame := self.host_bus.recv(0)) is not None:
            frames.append((frame.arbitration_id, bytes(frame.data)))
        return frames

    def observe(self) -> dict[str, Any]:
        rig = self.rig
        ep = rig.endpoint
        assert ep is not None
        c, r = rig.controller, rig.reference
        return {
            "out": self.output(),
            "duty": list(c.duty),
            "torque": list(c.torque),
            "position": list(c.position),
            "velocity": list(c.velocity),
            "saturated": c.saturated,
            "ref.position": list(r.position),
            "ref.holding": r.holding,
            "ref.queued": r.queued,
            "plant": rig.state,
            "enabled": rig.enabled,
            "state": ep.state,
            "faults": ep.faults,
            "session": ep.session,
            "expected_seq": ep.expected_seq,
            "credit_limit": ep.credit_limit,
            "applied": ep.applied,
            "retired": ep.retired,
            "rejected": ep.rejected,
            "taken": ep.taken,
            "streams_ended": ep.streams_ended,
            "streams_ran_dry": ep.streams_ran_dry,
            "fifo": len(ep.fifo),
            "rx_dropped": rig.rx_dropped,
            "events": list(ep.events),
        }

    def close(self) -> None:
        self.transport.close()
        if self.host_sock is not None:
            self.host_sock.close()
        if self.host_bus is not None:
            self.host_bus.shutdown()


class Twins:
    """Two rigs, the C device's and the Python model's, on links of one kind (see the module doc).
    Raises :class:`SimConfigError` where the C device is not built."""

    def __init__(self, robot: Robot, config: RigConfig, link: str, actuator: Actuator | None = None) -> None:
        if not native_protocol.AVAILABLE:
            raise SimConfigError("the C device is not built (or ARMSIM_NO_EXTENSIONS is set)")
        rate = config.rate_hz
        budget = (
            ReceiveBudget.serial(1_000_000, rate) if link == "serial" else ReceiveBudget.can(1_000_000, rate)
        )
        self.link = link
        self.c = _Side(robot, dataclasses.replace(config, firmware="c"), link, budget, actuator)
        try:
            self.python = _Side(robot, dataclasses.replace(config, firmware="python"), link, budget, actuator)
        except BaseException:
            self.c.close()
            raise
        if self.c.rig.device is None or self.python.rig.device is not None:
            self.close()
            raise SimConfigError("the rigs did not get the C device and the Python model")
        self.ticks = 0
        self.node_id = config.device.node_id
        self.seed = self.c.transport.seed

    def write(self, unit: bytes | tuple[int, bytes, bool]) -> None:
        self.c.write(unit)
        self.python.write(unit)

    def step(self) -> None:
        """One tick of both, then every output compared (:class:`Mismatch`)."""
        self.c.rig.step()
        self.python.rig.step()
        tick = self.ticks
        self.ticks += 1
        got, want = self.c.observe(), self.python.observe()
        for name, value in want.items():
            if got[name] != value:
                raise Mismatch(f"tick {tick}, {self.link}: {name}: C {got[name]!r}, Python {value!r}")

    @property
    def reference(self) -> Rig:
        """The Python model's rig (where the host's traffic is aimed from)."""
        return self.python.rig

    def close(self) -> None:
        self.c.close()
        self.python.close()


@dataclass(frozen=True, slots=True)
class Knobs:
    """How hostile the host and the link are: the share of ticks with each kind of traffic."""

    garbage: float = 0.01  # random bytes (serial) or random frames (CAN)
    damage: float = 0.05  # a valid frame with a flipped bit, cut short or for another node
    violate: float = 0.05  # a setpoint that breaks a limit, the horizon or the sequence
    commands: float = 0.01  # a command or a Hello at any time
    silence: float = 0.002  # the host falls silent for up to 1.5 s (watchdog, host lost)
    flood: float = 0.0005  # more than the receive budget takes at once
    stream_every: int = 10  # ticks between setpoints of a stream


KNOB_CHOICES: dict[str, tuple[Any, ...]] = {
    "garbage": (0.0, 0.01, 0.1),
    "damage": (0.0, 0.05, 0.3),
    "violate": (0.0, 0.05, 0.3),
    "commands": (0.001, 0.01, 0.05),
    "silence": (0.0, 0.002, 0.01),
    "flood": (0.0, 0.0005, 0.005),
    "stream_every": (1, 5, 10, 20),
}


class _Host:
    """The traffic of a host (and of everything else on the line) for the twins."""

    def __init__(self, twins: Twins, rng: random.Random, knobs: Knobs) -> None:
        self.t, self.rng, self.k = twins, rng, knobs
        self.session = rng.randrange(0x10000)
        self.tag = 0
        self.last: tuple[float, ...] | None = None
        self.silent_until = -1
        self.heartbeats = 0

    def units(self, message: Message, node: int | None = None) -> list[bytes | tuple[int, bytes, bool]]:
        node = self.t.node_id if node is None else node
        if self.t.link == "serial":
            return [encode_frame(message.ID, node, message.encode(), self.t.seed)]
        self.tag = (self.tag + 1) & 3
        return [(i, d, False) for i, d in to_frames(message, node & 31, self.t.seed, self.tag)]

    def send(self, message: Message) -> None:
        rng, k = self.rng, self.k
        units = self.units(message, rng.choice((2, 5, 31)) if rng.random() < k.damage / 4 else None)
        if rng.random() < k.damage:
            i = rng.randrange(len(units))
            units[i] = self.damaged(units[i])
        for unit in units:
            self.t.write(unit)

    def damaged(self, unit: bytes | tuple[int, bytes, bool]) -> bytes | tuple[int, bytes, bool]:
        rng = self.rng
        if isinstance(unit, bytes):
            data = bytearray(unit)
            if rng.random() < 0.5:
                data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
            else:
                data = data[: rng.randrange(1, len(data))]
            return bytes(data)
        arbitration_id, payload, extended = unit
        data = bytearray(payload)
        if data and rng.random() < 0.7:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        else:
            arbitration_id ^= 1 << rng.randrange(11)
        return arbitration_id, bytes(data), extended

    def garbage(self) -> None:
        rng = self.rng
        if self.t.link == "serial":
            self.t.write(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))))
        else:
            n = rng.randrange(0, 9)
            extended = rng.random() < 0.2
            self.t.write((rng.randrange(1 << (29 if extended else 11)), rng.randbytes(n), extended))

    def flood(self) -> None:
        rng = self.rng
        if self.t.link == "serial":
            self.t.write(rng.randbytes(rng.randrange(3000, 9000)))
        else:
            for _ in range(rng.randrange(10, 80)):
                self.t.write((rng.randrange(0x800), rng.randbytes(8), False))

    def setpoint(self, tick: int) -> Setpoint:
        rng, ref = self.rng, self.t.reference
        ep = ref.endpoint
        assert ep is not None
        base = self.last if self.last is not None else ref._reference_rad()
        seq, lead = ep.expected_seq, 3 * self.k.stream_every + 20
        velocity = tuple(rng.choice((0.0, 0.2, -0.3, 0.5)) for _ in base)
        step = self.k.stream_every / ref.config.rate_hz
        position = tuple(p + v * step for p, v in zip(base, velocity, strict=True))
        if rng.random() < self.k.violate:
            kind = rng.randrange(6)
            if kind == 0:  # beyond the joint limits, or a jump the velocity limit forbids
                position = tuple(p + rng.choice((-4.0, 0.5, 3.5)) for p in position)
            elif kind == 1:
                velocity = tuple(rng.choice((2.2, -9.0, 30.0)) for _ in velocity)
            elif kind == 2:
                lead = rng.choice((0, -5, 65536, 70000, -(2**31)))
            elif kind == 3:
                seq += rng.choice((1, -1, 2, 0x400))
            elif kind == 4:  # a burst: more than the FIFO holds
                target = (tick + lead) & 0xFFFFFFFF
                for _ in range(40):
                    self.send(
                        Setpoint(ep.expected_seq & 0xFFFF, target, position, velocity, (0.0,) * len(position))
                    )
            else:
                position = (math.nan, *position[1:])
        message = Setpoint(
            seq & 0xFFFF, (tick + lead) & 0xFFFFFFFF, position, velocity, (0.0,) * len(position)
        )
        if all(math.isfinite(p) for p in position):
            self.last = position
        return message

    def tick(self, tick: int) -> None:
        rng, k = self.rng, self.k
        ref = self.t.reference
        ep = ref.endpoint
        assert ep is not None
        if tick == 0:
            self.send(Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, self.session))
            self.send(Command(CommandCode.ENABLE, 1))
            return
        if rng.random() < k.garbage:
            self.garbage()
        if rng.random() < k.flood:
            self.flood()
        if tick < self.silent_until:
            return
        if rng.random() < k.silence:
            self.silent_until = tick + rng.randrange(50, 1500)
            return
        if rng.random() < k.commands:
            kind = rng.randrange(6)
            if kind == 0:
                version = rng.choice((PROTOCOL_VERSION, PROTOCOL_VERSION, 2))
                session = rng.choice((self.session, self.session, rng.randrange(0x10000)))
                self.send(Hello(version, SCHEMA_FINGERPRINT, session))
            else:
                code = rng.choice((CommandCode.ENABLE, CommandCode.ENABLE, CommandCode.STOP,
                                   CommandCode.CLEAR_FAULT, CommandCode.DISABLE))  # fmt: skip
                self.send(Command(code, rng.randrange(256)))
            self.last = None
        if tick % 100 == 0:
            self.heartbeats += 1
            self.send(HostHeartbeat(self.heartbeats))
        if tick % k.stream_every == 0:
            if ep.state.name in ("HOLDING", "STREAMING"):
                self.send(self.setpoint(tick))
            else:
                self.last = None
                if ep.faults and rng.random() < 0.05:
                    self.send(Command(CommandCode.CLEAR_FAULT, rng.randrange(256)))
                elif ep.state.name == "DISABLED" and rng.random() < 0.05:
                    self.send(Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, self.session))
                    self.send(Command(CommandCode.ENABLE, rng.randrange(256)))


def run_scenario(
    robot: Robot,
    link: str,
    seed: int,
    knobs: Knobs,
    ticks: int,
    config: RigConfig | None = None,
    actuator: Actuator | None = None,
) -> Twins:
    """``ticks`` ticks of both rigs (of ``robot`` with ``actuator``, default its own) under the traffic
    ``seed`` and ``knobs`` draw (see the module doc); returns the twins, closed. Raises
    :class:`Mismatch` at the first difference."""
    rng = random.Random(seed)
    if config is None:
        t1 = rng.uniform(robot.limits.theta1_deg[0] + 5, robot.limits.theta1_deg[1] - 5)
        t2 = rng.uniform(robot.limits.theta2_deg[0] + 5, robot.limits.theta2_deg[1] - 5)
        config = RigConfig(
            initial_deg=(0.0, t1, t2),
            telemetry_ticks=rng.choice((1, 5, 10, 20)),
            device=DeviceConfig(node_id=rng.choice((1, 1, 7))),
        )
    twins = Twins(robot, config, link, actuator)
    try:
        host = _Host(twins, rng, knobs)
        for tick in range(ticks):
            host.tick(tick)
            twins.step()
    finally:
        twins.close()
    return twins
