"""A fuzz target for the controller's receive path: deframer, decoder and session endpoint.

Inputs are serial byte strings written into a real pyserial ``loop://`` port that the device's
serial transport reads: random bytes, and valid frames (hellos, commands, in-order and out-of-order
setpoints within and beyond the joint and velocity limits) mutated by bit flips, truncation,
insertion, deletion, duplication and splicing. After each input the endpoint services its link
for one tick. Invariants: nothing but the documented errors is raised (none escapes the device's
receive path at all), every input is consumed in bounded time, and every setpoint the endpoint
accepts is within the limits — the rig's own validator is the one under test.

With ``native`` (``--native``) every input is also fed to the C firmware's deframer and decoder
(:mod:`firmware_sim.firmware.native_protocol`) beside the Python model of them
(:class:`~protocol.framing.Deframer` and :func:`~protocol.messages.decode`), byte for byte what the
device's link read (its own transmissions too, which ``loop://`` hands back), and to the C session
endpoint on a link of its own: any frame, counter, message or refusal in which they differ, and
any answer, acceptance, refusal or state of the C endpoint that is not the model's, is a violation.

``python -m firmware_sim.fuzz [N] [--seed S] [--native]`` runs N inputs and prints the counters.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import serial

from firmware_sim.errors import SimConfigError
from firmware_sim.rig import Rig
from protocol.errors import DecodeError
from protocol.framing import Deframer, Frame, encode_frame
from protocol.messages import (
    PROTOCOL_VERSION,
    SCHEMA_FINGERPRINT,
    VELOCITY,
    Command,
    CommandCode,
    FaultCode,
    Hello,
    Message,
    Setpoint,
    decode,
)
from protocol.robot import Robot, load_robot
from protocol.session import DeviceConfig, DeviceEndpoint
from protocol.transport import SerialTransport

__all__ = ["FuzzReport", "fuzz"]


@dataclass
class FuzzReport:
    inputs: int = 0
    bytes: int = 0
    accepted: int = 0
    rejected: int = 0
    bad_frames: int = 0
    bad_messages: int = 0
    violations: list[str] = field(default_factory=list)
    seconds: float = 0.0
    native_frames: int | None = None  # with native: frames the C deframer passed (as the model did)
    native_bad_messages: int | None = None  # of this node's, the C decoder refused (as the model did)

    def line(self) -> str:
        text = (
            f"{self.inputs} inputs ({self.bytes} bytes) in {self.seconds:.1f} s "
            f"({self.inputs / max(self.seconds, 1e-9):.0f}/s): {self.accepted} setpoints accepted, "
            f"{self.rejected} refused, {self.bad_frames} bad frames, {self.bad_messages} bad messages, "
            f"{len(self.violations)} violations"
        )
        if self.native_frames is not None:
            text += (
                f"; C deframer and decoder beside the Python model: {self.native_frames} frames, "
                f"{self.native_bad_messages} bad messages"
            )
        return text


def _decoded(decoder: Callable[[int, bytes], Message], frame: Frame) -> Message | str:
    try:
        return decoder(frame.msg_id, frame.payload)
    except DecodeError as exc:
        return f"{type(exc).__name__}: {exc}"


class NativeCheck:
    """The C firmware's deframer and decoder beside their Python model, fed the same bytes: what
    either gives that the other does not is a violation. Raises
    :class:`~firmware_sim.errors.SimConfigError` if the C protocol extension is not built."""

    def __init__(self, seed: int, node_id: int) -> None:
        from firmware_sim.firmware import native_protocol

        self._native = native_protocol
        self.c = native_protocol.NativeDeframer(seed)
        self.model = Deframer(seed)
        self.node_id = node_id
        self.bad_messages = 0

    def check(self, data: bytes, where: str) -> list[str]:
        got, want = self.c.feed(data), self.model.feed(data)
        if got != want:
            return [f"{where}: the C deframer gave {got}, the model {want}"]
        c, m = self.c, self.model
        if (c.frames, c.bad_frames, c.dropped_bytes) != (m.frames, m.bad_frames, m.dropped_bytes):
            return [
                f"{where}: the C deframer counted {(c.frames, c.bad_frames, c.dropped_bytes)} "
                f"(frames, bad, dropped bytes), the model {(m.frames, m.bad_frames, m.dropped_bytes)}"
            ]
        problems = []
        for frame in want:
            if frame.node_id != self.node_id:
                continue
            mine, theirs = _decoded(self._native.decode, frame), _decoded(decode, frame)
            if mine != theirs:
                problems.append(f"{where}: the C decoder gave {mine!r}, the model {theirs!r}")
            elif isinstance(theirs, str):
                self.bad_messages += 1
        return problems


class _EndpointTwin:
    """The C firmware's session endpoint (:class:`NativeDeviceEndpoint`) on a ``loop://`` link of its
    own, with the same configuration and validator as the model's: after each input, what it
    accepted, refused and sent, and its state, must be the model's."""

    def __init__(self, config: DeviceConfig, validate: Callable[[Setpoint], FaultCode | None]) -> None:
        from firmware_sim.firmware.native_protocol import NativeDeviceEndpoint

        self.port = serial.serial_for_url("loop://", timeout=0)
        self.tap = _TappedPort(self.port)
        self.link = SerialTransport(self.tap)
        self.accepted = 0
        self.endpoint = NativeDeviceEndpoint(self.link, config, validate=validate, on_accept=self._accept)

    def _accept(self, sp: Setpoint) -> None:
        self.accepted += 1

    def check(self, model: DeviceEndpoint, accepted: int, sent: bytes, where: str) -> list[str]:
        ep = self.endpoint
        got = (self.accepted, ep.rejected, ep.state, ep.faults, ep.expected_seq, len(ep.fifo), ep.session)
        want = (accepted, model.rejected, model.state, model.faults, model.expected_seq, len(model.fifo),
                model.session)  # fmt: skip
        problems = []
        if got != want:
            problems.append(f"{where}: the C endpoint is at {got}, the model at {want}")
        if bytes(self.tap.sent) != sent:
            problems.append(f"{where}: the C endpoint sent {bytes(self.tap.sent)!r}, the model {sent!r}")
        self.tap.sent.clear()
        return problems

    def close(self) -> None:
        self.link.close()


class _TappedPort:
    """A port that keeps a copy of every byte read from it (what the device's link took in)."""

    def __init__(self, port: serial.SerialBase) -> None:
        self._port = port
        self.taken = bytearray()
        self.sent = bytearray()

    @property
    def timeout(self) -> float | None:
        return self._port.timeout  # type: ignore[no-any-return]

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self._port.timeout = value

    @property
    def in_waiting(self) -> int:
        return int(self._port.in_waiting)

    def write(self, data: bytes, /) -> int | None:
        self.sent += data
        return self._port.write(data)  # type: ignore[no-any-return]

    def read(self, size: int = 1, /) -> bytes:
        data = bytes(self._port.read(size))
        self.taken += data
        return data

    def close(self) -> None:
        self._port.close()


def fuzz(n: int, seed: int = 0, robot: Robot | None = None, *, native: bool = False) -> FuzzReport:
    """Run ``n`` inputs against a device endpoint guarded by the rig's setpoint validator; with
    ``native``, against the C firmware's deframer and decoder too (:class:`NativeCheck`)."""
    robot = robot or load_robot()
    rng = random.Random(seed)
    port = serial.serial_for_url("loop://", timeout=0)
    tap = _TappedPort(port) if native else None
    link = SerialTransport(port if tap is None else tap)
    guard = Rig(robot, None)  # its validator: joint and velocity limits
    lim = robot.limits
    bounds = [tuple(math.radians(v) for v in r) for r in (lim.theta0_deg, lim.theta1_deg, lim.theta2_deg)]
    slack = guard.limits.tolerance_rad + 1e-6  # the tolerance the device accepts, and one wire count
    report = FuzzReport()

    def on_accept(sp: Setpoint) -> None:
        report.accepted += 1
        for j in range(3):
            lo, hi = bounds[j]
            if (
                not lo - slack <= sp.position[j] <= hi + slack
                or abs(sp.velocity[j]) > lim.velocity_rad_s + VELOCITY.scale / 2
            ):
                report.violations.append(f"accepted out-of-limit setpoint {sp}")

    config = DeviceConfig(host_timeout_ticks=60000, watchdog_ticks=60000)
    endpoint = DeviceEndpoint(link, config, validate=guard._validate, on_accept=on_accept)
    seed16 = link.seed
    check = NativeCheck(seed16, link.node_id) if native else None
    twin: _EndpointTwin | None = None
    if native:  # the C session endpoint on a link of its own, fed the same inputs
        twin = _EndpointTwin(config, guard._validate)
    inputs = _Inputs(rng, bounds, seed16)
    began = time.perf_counter()
    for tick in range(n):
        data = inputs.draw()
        port.write(data)
        report.bytes += len(data)
        try:
            endpoint.service(tick)
            endpoint.take_due(tick)
            if twin is not None:
                twin.port.write(data)
                twin.endpoint.service(tick)
                twin.endpoint.take_due(tick)
        except Exception as exc:  # nothing may escape the receive path
            report.violations.append(f"input {tick}: {type(exc).__name__}: {exc}")
            break
        if check is not None and tap is not None:
            report.violations += check.check(bytes(tap.taken), f"input {tick}")
            tap.taken.clear()
        if twin is not None and tap is not None:
            report.violations += twin.check(endpoint, report.accepted, bytes(tap.sent), f"input {tick}")
            tap.sent.clear()
        inputs.resync(endpoint.expected_seq)
        report.inputs += 1
    report.seconds = time.perf_counter() - began
    report.bad_frames = link.deframer.bad_frames
    report.bad_messages = link.bad_messages
    report.rejected = endpoint.rejected
    if twin is not None:
        twin.close()
    if check is not None:
        _native_totals(report, link, check)
    link.close()
    return report


class _Inputs:
    """The fuzzer's inputs, drawn from ``rng``: a new session's Hello (2%), a Command (4%), garbage
    (14%), or a Setpoint (80%), wild (beyond the limits) three times in ten, usually in sequence, and
    mutated half of the time."""

    def __init__(self, rng: random.Random, bounds: list[tuple[float, ...]], seed16: int) -> None:
        self.rng, self.bounds, self.seed16 = rng, bounds, seed16
        self.next_seq = 0
        self.session = 1

    def frame(self, message: Message) -> bytes:
        return encode_frame(message.ID, 1, message.encode(), self.seed16)

    def setpoint(self, seq: int, wild: bool) -> Setpoint:
        rng = self.rng

        def angle(j: int) -> float:
            lo, hi = self.bounds[j]
            return rng.uniform(lo - 1.0, hi + 1.0) if wild else rng.uniform(lo, hi)

        top = 5.0 if wild else 2.0

        def speed() -> float:
            return rng.uniform(-top, top)

        return Setpoint(
            seq & 0xFFFF,
            rng.randrange(0, 2**32),
            tuple(angle(j) for j in range(3)),
            tuple(speed() for _ in range(3)),
            tuple(rng.uniform(-0.3, 0.3) for _ in range(3)),
        )

    def draw(self) -> bytes:
        """The next input's bytes."""
        rng = self.rng
        r = rng.random()
        if r < 0.02:
            self.session += 1
            self.next_seq = 0
            return self.frame(Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, self.session & 0xFFFF))
        if r < 0.06:
            code = rng.choice([CommandCode.ENABLE, CommandCode.CLEAR_FAULT, CommandCode.ENABLE])
            return self.frame(Command(code, rng.randrange(256)))
        if r < 0.20:
            return bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
        wild = rng.random() < 0.3
        seq = self.next_seq if rng.random() < 0.8 else rng.randrange(65536)
        data = self.frame(self.setpoint(seq, wild))
        if rng.random() < 0.5:
            return _mutate(data, rng)
        if seq == self.next_seq:
            self.next_seq += 1
        return data

    def resync(self, expected_seq: int) -> None:
        """Follow the sequence number the device expects next (after a refusal or a new session)."""
        if expected_seq != self.next_seq & 0xFFFF:
            self.next_seq = expected_seq


def _native_totals(report: FuzzReport, link: SerialTransport, check: NativeCheck) -> None:
    """The C deframer's and decoder's totals into ``report``, and a violation where they are not the
    device's link's."""
    report.native_frames, report.native_bad_messages = check.c.frames, check.bad_messages
    d, m = link.deframer, check.model  # the model must have seen what the device's link saw
    if (d.frames, d.bad_frames, d.dropped_bytes) != (m.frames, m.bad_frames, m.dropped_bytes):
        report.violations.append("the model of the C deframer was fed other bytes than the device's link")
    if check.bad_messages != link.bad_messages:
        report.violations.append(
            f"the C decoder refused {check.bad_messages} of this node's messages, "
            f"the device's link {link.bad_messages}"
        )


def _mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    kind = rng.randrange(6)
    if kind == 0 and b:
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    elif kind == 1 and b:
        del b[rng.randrange(len(b)) :]
    elif kind == 2:
        pos = rng.randrange(len(b) + 1)
        b[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 8)))
    elif kind == 3 and b:
        del b[rng.randrange(len(b))]
    elif kind == 4:
        b = b + b
    else:
        cut = rng.randrange(len(b) + 1)
        b = b[:cut] + bytes(rng.randrange(256) for _ in range(rng.randint(0, 20))) + b[cut:]
    return bytes(b)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m firmware_sim.fuzz", description=__doc__.splitlines()[0])
    parser.add_argument("inputs", type=int, nargs="?", default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--native",
        action="store_true",
        help="also feed every input to the C firmware's deframer and decoder and compare them with the "
        "Python model (needs the built extension firmware_sim.firmware._protocol)",
    )
    args = parser.parse_args(argv)
    if args.inputs < 1:
        parser.error(f"inputs: must be at least 1, got {args.inputs}")
    try:
        report = fuzz(args.inputs, args.seed, native=args.native)
    except SimConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(report.line())
    for v in report.violations[:10]:
        print("violation:", v)
    return 1 if report.violations else 0


if __name__ == "__main__":
    sys.exit(main())
