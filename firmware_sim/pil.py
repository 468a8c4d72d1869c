"""Processor in the loop: the firmware image on QEMU's ``mps2-an386`` (an emulated Cortex-M4), the
plant in this process.

:class:`Emulator` starts ``qemu-system-arm`` with the image (``make image``) under ``-icount
shift=3,align=off,sleep=off``, its two UARTs on loopback sockets it connects to (127.0.0.1 only):
UART1 is the plant link, UART0 the protocol. :class:`PilDevice` is the rig's
:class:`~firmware_sim.rig.Device` on the plant link, so ``Rig.attach(PilDevice(...))`` makes a rig
built without a link the plant of the emulated MCU; it exchanges one frame each way a tick
(docs/PIL.md). :class:`ProtocolRelay` presents UART0 to the host as a pty (the bytes pass
untouched; what the pty has no room for is dropped, as a line nobody reads).

The firmware ticks on each sensor frame, so emulated time and the plant's cannot drift apart; and
the protocol is paced (:class:`ProtocolPort`): a tick waits until UART0 has taken every byte the
host wrote before it, and what the firmware sent is in the pty before the next tick, so the slow
emulated UART slows the ticks, not the wire, as the in-process rig reads its socket pair.
"""

from __future__ import annotations

import contextlib
import shutil
import socket
import subprocess
import time
from array import array
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from firmware_sim.errors import SimConfigError
from firmware_sim.rig import Rig
from protocol.messages import DeviceState, FaultFlags
from protocol.session import DeviceConfig
from protocol.transport.budget import ReceiveBudget
from protocol.transport.pty import PtyPort

__all__ = [
    "QEMU_PACKAGE",
    "Emulator",
    "PilDevice",
    "PilError",
    "PilStats",
    "ProtocolPort",
    "ProtocolRelay",
    "default_image",
    "find_qemu",
]

QEMU_PACKAGE = "qemu-system-arm"
ROOT = Path(__file__).resolve().parents[1]
PIL_VERSION = 2
INSTRUCTIONS_PER_CYCLE = 5
"""``-icount shift=3``: an instruction is 2³ ns of emulated time, a cycle of the 25 MHz clock 40 ns,
so SysTick counts once every five instructions (the count is exact to five instructions)."""

# docs/PIL.md: the first byte of a frame
CONFIG, EXIT, MAIN_LOOP, ADC, READINGS_SHIFT = 0x80, 0x40, 0x01, 0x02, 2
READY, CONFIGURED, TICK, ENABLED, STATUS, REFUSED = 0x52, 0x4B, 0x80, 0x04, 0x08, 0x10
CONFIG_REFUSALS = {1: "a frame it could not read", 2: "the session's configuration or limits", 3: "the link"}
EXIT_STATUS = {3: "a fault (a refused tick or constants)", 4: "a plant frame it could not read"}


class PilError(SimConfigError):
    """The emulator or the image failed: it would not start, it exited, or it answered nonsense."""


def find_qemu() -> str | None:
    """The path of ``qemu-system-arm``, or ``None`` (Debian package qemu-system-arm)."""
    return shutil.which("qemu-system-arm")


def default_image() -> Path:
    """The image ``make image`` builds. In a source tree with the toolchain, ``make image`` runs first
    every time (it rebuilds only what changed, in well under a second when nothing did): an image
    older than the firmware's sources would run another firmware than the rig's, silently. Raises
    :class:`PilError` when the build fails or there is no image."""
    elf = ROOT / "build" / "mps2_an386" / "firmware.elf"
    if (ROOT / "Makefile").exists() and shutil.which("arm-none-eabi-gcc"):
        made = subprocess.run(
            ["make", "--no-print-directory", "-s", "image"],
            cwd=ROOT,
            check=False,
            capture_output=True,
            text=True,
        )
        if made.returncode != 0:
            why = (made.stderr.strip().splitlines() or ["make image failed"])[-1]
            raise PilError(f"the firmware image did not build: {why}")
    if not elf.exists():
        raise PilError(
            f"no firmware image at {elf}: run 'make image' (it needs the Debian package gcc-arm-none-eabi)"
        )
    return elf


def _zigzag(value: int) -> int:
    return 2 * value if value >= 0 else -2 * value - 1


def _varint(value: int, out: bytearray) -> None:
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)


def _signed(value: int, out: bytearray) -> None:
    _varint(_zigzag(value), out)


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.at = data, 0

    def u8(self) -> int:
        self.at += 1
        return self.data[self.at - 1]

    def varint(self) -> int:
        value = shift = 0
        while True:
            byte = self.u8()
            value |= (byte & 0x7F) << shift
            if byte < 0x80:
                return value
            shift += 7

    def signed(self) -> int:
        z = self.varint()
        return -(z >> 1) - 1 if z & 1 else z >> 1


class Emulator:
    """``qemu-system-arm -M mps2-an386`` running ``image``, its UART0 (protocol) and UART1 (plant)
    on loopback sockets. ``startup_s`` is the time from starting QEMU to the firmware's first frame.
    Raises :class:`PilError` where QEMU is missing, or the image does not announce itself."""

    def __init__(self, image: Path, *, timeout: float = 20.0) -> None:
        qemu = find_qemu()
        if qemu is None:
            raise PilError(f"qemu-system-arm not found: install the Debian package {QEMU_PACKAGE}")
        listeners = [socket.create_server(("127.0.0.1", 0)) for _ in range(2)]
        ports = [s.getsockname()[1] for s in listeners]
        self.command = [
            qemu, "-M", "mps2-an386", "-nographic", "-monitor", "none", "-nodefaults",
            "-icount", "shift=3,align=off,sleep=off",
            "-semihosting-config", "enable=on,target=native",
            "-serial", f"tcp:127.0.0.1:{ports[0]},nodelay=on",
            "-serial", f"tcp:127.0.0.1:{ports[1]},nodelay=on",
            "-kernel", str(image),
        ]  # fmt: skip
        began = time.perf_counter()
        self.proc = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, start_new_session=True)  # fmt: skip
        try:
            conns = []
            for listener in listeners:
                listener.settimeout(timeout)
                try:
                    conn, _ = listener.accept()
                except TimeoutError:
                    raise PilError(
                        f"qemu-system-arm did not connect its UARTs within {timeout:g} s"
                    ) from None
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conns.append(conn)
            self.protocol, self.plant = conns
            self.plant.settimeout(timeout)
            self._buffer = bytearray()
            ready = self.receive()
            self.startup_s = time.perf_counter() - began
            if len(ready) != 3 or ready[0] != READY or ready[1] != PIL_VERSION:
                raise PilError(f"the image announced {ready.hex()}, not processor in the loop v{PIL_VERSION}")
            self.joints = ready[2]
        except BaseException:
            self.close()
            raise
        finally:
            for listener in listeners:
                listener.close()

    def send(self, frame: bytes) -> None:
        """One frame on the plant link (its length byte is added here)."""
        self.plant.sendall(bytes((len(frame),)) + frame)

    def receive(self) -> bytes:
        """The next frame the firmware sends on the plant link."""
        buf = self._buffer
        while not buf or len(buf) < 1 + buf[0]:
            try:
                chunk = self.plant.recv(4096)
            except TimeoutError:
                raise PilError("the emulated MCU stopped answering on its plant link") from None
            if not chunk:
                raise PilError(f"the emulated MCU ended: {self._ended()}")
            buf += chunk
        n = buf[0]
        frame = bytes(buf[1 : 1 + n])
        del buf[: 1 + n]
        return frame

    def _ended(self) -> str:
        try:
            status = self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            return "its plant link closed"
        err = (self.proc.stderr.read() if self.proc.stderr else b"").decode(errors="replace").strip()
        what = EXIT_STATUS.get(status, f"exit status {status}")
        return what + (f" ({err.splitlines()[-1]})" if err else "")

    def exit(self, timeout: float = 5.0) -> int | None:
        """Ask the firmware to end the run (semihosting exit); its exit status, or ``None``."""
        try:
            self.send(bytes((EXIT,)))
            return self.proc.wait(timeout=timeout)
        except (OSError, subprocess.TimeoutExpired):
            return None

    def close(self) -> None:
        for name in ("protocol", "plant"):
            conn = getattr(self, name, None)
            if conn is not None:
                conn.close()
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()


class ProtocolPort(Protocol):
    """The protocol UART's far side as the lockstep drives it (docs/PIL.md, pacing): each tick
    first passes on what the host sent since the last (the tick frame tells the firmware how many
    bytes, and its tick waits until UART0 has received them all), and after the answer passes on
    the bytes the firmware sent in that main loop (the answer says how many; QEMU wrote them
    before the answer)."""

    def forward(self) -> int:
        """Send the firmware what the host sent since the last call; the number of bytes."""
        ...

    def deliver(self, n: int) -> None:
        """Take the next ``n`` bytes the firmware sent (they are on their way) to the host."""
        ...


@dataclass(frozen=True, slots=True)
class PilStats:
    """Instructions of the firmware's control ISR and main loop per tick, from the emulator
    (SysTick at the processor clock, five instructions a count: :data:`INSTRUCTIONS_PER_CYCLE`)."""

    ticks: int
    isr_mean: float
    isr_max: int
    isr_worst_tick: int
    main_mean: float
    main_max: int
    main_worst_tick: int

    def line(self) -> str:
        return (
            f"instructions per ISR mean {self.isr_mean:.0f} max {self.isr_max} (tick {self.isr_worst_tick}); "
            f"per main loop mean {self.main_mean:.0f} max {self.main_max} (tick {self.main_worst_tick}); "
            f"over {self.ticks} ticks (SysTick, -icount shift=3: to {INSTRUCTIONS_PER_CYCLE} instructions)"
        )


class PilDevice:
    """The rig's :class:`~firmware_sim.rig.Device` on the emulated MCU's plant link.

    ``sense`` gives the encoder counts of the plant as they are now: after a tick's main loop they
    are the next tick's, so each tick is one exchange (the main loop's inputs and the next ISR's
    counts out, the next duties and the device's state back) and the state the rig reads after
    :meth:`main_loop` is the firmware's after it. Raises :class:`PilError` for a configuration the
    firmware refuses and when the emulator fails."""

    def __init__(
        self,
        emulator: Emulator,
        rig: Rig,
        config: DeviceConfig,
        *,
        seed: int,
        budget: ReceiveBudget,
        sense: Callable[[], list[int]],
        port: ProtocolPort,
    ) -> None:
        self.emulator, self.sense, self.port = emulator, sense, port
        info = rig.joint_info()
        frame = bytearray((CONFIG,))
        frame += config.node_id.to_bytes(1, "little") + config.joint_count.to_bytes(1, "little")
        for value in (config.fifo_depth, config.control_rate_hz, config.watchdog_ticks,
                      config.host_timeout_ticks, config.heartbeat_ticks):  # fmt: skip
            frame += value.to_bytes(2, "little")
        frame += bytes((0, config.node_id)) + seed.to_bytes(2, "little")
        for value in (budget.per_tick, budget.capacity, rig.config.telemetry_ticks):
            frame += value.to_bytes(2, "little")
        frame += rig.adc_range_counts.to_bytes(4, "little", signed=True) + bytes((rig.adc_shift,))
        self._counts = list(sense())
        for count in self._counts:
            frame += count.to_bytes(4, "little", signed=True)
        frame += info.encode()
        emulator.send(bytes(frame))
        answer = emulator.receive()
        if len(answer) != 2 or answer[0] != CONFIGURED:
            raise PilError(f"the emulated MCU answered its configuration with {answer.hex()}")
        if answer[1] != 0:
            raise PilError(
                f"the firmware refused its configuration: {CONFIG_REFUSALS.get(answer[1], answer[1])}"
            )
        self._readings: list[tuple[int, int, int, int]] = []
        self._duties: list[int] | None = None  # the next ISR's, answered with the last main loop
        self._next_counts: list[int] = []
        self._enabled = False
        self._state = DeviceState.DISABLED
        self._faults = self._taken = self._streams = self._dropped = 0
        self.tick = 0  # ISRs run
        self.isr_cycles = array("I")
        self.main_cycles = array("I")
        self.exchanges = 0
        self.refused = 0
        self.protocol_in = self.protocol_out = 0  # the protocol's bytes each way so far
        # the exchanges' wall time, those that carried host bytes (and waited for UART0) apart
        self.paced_ticks, self.paced_s, self.plain_ticks, self.plain_s = 0, 0.0, 0, 0.0
        self.longest_s, self.longest_tick, self.longest_bytes = 0.0, 0, 0

    # the Device protocol
    @property
    def enabled(self) -> bool:
        return self._enabled

    @property
    def rx_dropped(self) -> int:
        return self._dropped

    @property
    def state(self) -> DeviceState:
        return self._state

    @property
    def faults(self) -> FaultFlags:
        return FaultFlags(self._faults)

    @property
    def taken(self) -> int:
        return self._taken

    @property
    def streams_ended(self) -> int:
        return self._streams

    def isr(self, counts: list[int], /) -> Sequence[int]:
        if self._duties is None:  # the first tick: no main loop before it
            self._exchange(bytearray((0,)), list(counts))
        elif counts != self._next_counts:
            raise PilError(f"the plant's encoders moved between its main loop and the ISR: {counts}")
        duties, self._duties = self._duties, None
        assert duties is not None
        self.tick += 1
        return duties

    def analyzer(self, power: int, energy: int, power_range: int, flags: int, /) -> None:
        self._readings.append((power, energy, power_range, flags))

    def main_loop(self, adc_counts: Sequence[int] | None, /) -> None:
        readings = self._readings
        while len(readings) > 7:  # at most 7 a frame: the rest go with an extra exchange's main loop
            raise PilError("more than 7 analyzer readings in a tick")
        frame = bytearray(
            (MAIN_LOOP | (ADC if adc_counts is not None else 0) | len(readings) << READINGS_SHIFT,)
        )
        if adc_counts is not None:
            for n in adc_counts:
                _signed(n, frame)
        for power, energy, power_range, flags in readings:
            _signed(power, frame)
            _signed(energy, frame)
            _varint(power_range, frame)
            frame.append(flags)
        readings.clear()
        self._exchange(frame, list(self.sense()))

    def _exchange(self, frame: bytearray, counts: list[int]) -> None:
        forwarded = self.port.forward()
        self.protocol_in += forwarded
        head = bytearray((frame[0],))
        _varint(forwarded, head)
        frame[:1] = head
        for now, before in zip(counts, self._counts, strict=True):
            _signed(now - before, frame)
        self._counts = self._next_counts = counts
        began = time.perf_counter()
        self.emulator.send(bytes(frame))
        r = _Reader(self.emulator.receive())
        took = time.perf_counter() - began
        if took > self.longest_s:
            self.longest_s, self.longest_tick, self.longest_bytes = took, self.tick, forwarded
        if forwarded:
            self.paced_ticks += 1
            self.paced_s += took
        else:
            self.plain_ticks += 1
            self.plain_s += took
        flags = r.u8()
        if not flags & TICK:
            raise PilError(f"the emulated MCU answered a tick with {r.data.hex()}")
        self._duties = [r.signed() for _ in range(3)]
        isr, main, sent = r.varint(), r.varint(), r.varint()
        if sent:
            self.port.deliver(sent)
            self.protocol_out += sent
        self.isr_cycles.append(isr)
        if head[0] & MAIN_LOOP:
            self.main_cycles.append(main)
        if flags & STATUS:
            self._faults, self._taken, self._streams, self._dropped = (r.varint() for _ in range(4))
        self._state = DeviceState(flags & 3)
        self._enabled = bool(flags & ENABLED)
        self.refused += bool(flags & REFUSED)
        self.exchanges += 1

    def pacing_line(self) -> str:
        """The protocol's bytes each way and what waiting for UART0 to take the host's cost."""
        paced = self.paced_s / max(1, self.paced_ticks) * 1e3
        plain = self.plain_s / max(1, self.plain_ticks) * 1e3
        return (
            f"{self.protocol_in} bytes from the host in {self.paced_ticks} ticks, each waiting for UART0 "
            f"to take them ({paced:.2f} ms an exchange, {plain:.2f} ms without), "
            f"{self.protocol_out} bytes to the host; the longest exchange {self.longest_s * 1e3:.1f} ms "
            f"(tick {self.longest_tick}, {self.longest_bytes} bytes from the host)"
        )

    def stats(self) -> PilStats:
        """The instructions each ISR and main loop took so far (ticks count from 0)."""
        k = INSTRUCTIONS_PER_CYCLE
        isr, main = self.isr_cycles[: self.tick], self.main_cycles[: self.tick]
        worst_isr = max(range(len(isr)), key=isr.__getitem__, default=0)
        worst_main = max(range(len(main)), key=main.__getitem__, default=0)
        return PilStats(
            len(isr),
            k * sum(isr) / max(1, len(isr)),
            k * (isr[worst_isr] if isr else 0),
            worst_isr,
            k * sum(main) / max(1, len(main)),
            k * (main[worst_main] if main else 0),
            worst_main,
        )


class ProtocolRelay:
    """The firmware's protocol UART (a socket to QEMU) presented as a new pty, ``slave_path``, the
    bytes untouched, as the lockstep's :class:`ProtocolPort`: no thread of its own, so that what
    the host wrote before a tick is in the firmware before it, and what the firmware sent in a
    tick is in the pty before the next. What the pty has no room for (nobody reading) is dropped
    and counted in ``dropped``, as the rig's own pty does."""

    def __init__(self, conn: socket.socket, *, timeout: float = 10.0) -> None:
        self.conn = conn
        conn.settimeout(timeout)
        self.port = PtyPort()
        self.slave_path = self.port.slave_path

    @property
    def dropped(self) -> int:
        return self.port.dropped

    def forward(self) -> int:
        n = 0
        while data := self.port.read(65536):
            self.conn.sendall(data)
            n += len(data)
        return n

    def deliver(self, n: int) -> None:
        while n > 0:
            try:
                data = self.conn.recv(n)
            except TimeoutError:
                raise PilError("the firmware's protocol bytes did not come out on UART0") from None
            if not data:
                raise PilError("the emulated MCU closed its protocol UART")
            self.port.write(data)
            n -= len(data)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.shutdown(socket.SHUT_RDWR)
        self.port.close()
