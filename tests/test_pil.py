"""Processor in the loop (firmware_sim/pil.py, docs/PIL.md): the firmware image on QEMU's
mps2-an386 as the plant's device, against the same C device in process, on the same scripted host
bytes: every message each sends, Telemetry sample by sample, the plant's energy; the faults of the
hardening tests (garbage, bad CRC, a setpoint beyond a limit, the watchdog, a host killed
mid-stream) give the same answers on the real instruction set."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
from served import Served

from firmware_sim.firmware import native_protocol
from firmware_sim.pil import Emulator, PilDevice, default_image
from firmware_sim.rig import Rig, RigConfig
from protocol.crc import crc16_seed
from protocol.framing import Deframer, encode_frame
from protocol.messages import (
    PROTOCOL_VERSION,
    SCHEMA_FINGERPRINT,
    Command,
    CommandCode,
    FaultFlags,
    Hello,
    HostHeartbeat,
    Message,
    Reject,
    Setpoint,
    Telemetry,
    decode,
)
from protocol.robot import load_robot
from protocol.session import DeviceConfig
from protocol.transport import SerialTransport
from protocol.transport.budget import ReceiveBudget
from protocol.transport.socketpair import socket_pair

ROOT = Path(__file__).resolve().parents[1]
ROBOT = load_robot()
SEED = crc16_seed(SCHEMA_FINGERPRINT)
BUDGET = ReceiveBudget.serial(1_000_000, 1000)

pytestmark = [
    pytest.mark.skipif(
        shutil.which("qemu-system-arm") is None,
        reason="qemu-system-arm not found (Debian package qemu-system-arm)",
    ),
    pytest.mark.skipif(
        shutil.which("arm-none-eabi-gcc") is None,
        reason="arm-none-eabi-gcc not found (Debian package gcc-arm-none-eabi)",
    ),
    pytest.mark.skipif(not native_protocol.AVAILABLE, reason="the C device extension is not built"),
]


@pytest.fixture(scope="module")
def image(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("pil-image")
    out = subprocess.run(
        ["make", "--no-print-directory", "-s", "image", f"IMAGE_DIR={folder}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    return folder / "firmware.elf"


def frame(message: Message) -> bytes:
    return encode_frame(message.ID, 1, message.encode(), SEED)


class Pair:
    """The C device in process (on a socket pair) and the image on the emulator (its UART0 socket),
    each the device of a plant of its own, fed the same host bytes at the same ticks."""

    def __init__(self, image: Path, initial: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        config = RigConfig(initial_deg=initial, telemetry_ticks=5)
        self.device_end, self.host_end = socket_pair()
        self.rig = Rig(ROBOT, SerialTransport(self.device_end, budget=BUDGET), config)
        self.plant = Rig(ROBOT, None, config)
        self.emulator = Emulator(image)
        plant = self.plant
        self.pil = PilDevice(
            self.emulator,
            plant,
            DeviceConfig(),
            seed=SEED,
            budget=BUDGET,
            sense=lambda: plant.encoders.read(plant.state[:3]),
            port=self,
        )
        plant.attach(self.pil)
        self.emulator.protocol.settimeout(10)
        self.heard: tuple[bytearray, bytearray] = (bytearray(), bytearray())
        self._written = 0

    # the emulator's protocol port (firmware_sim.pil.ProtocolPort)
    def forward(self) -> int:
        n, self._written = self._written, 0
        return n

    def deliver(self, n: int) -> None:
        while n > 0:
            data = self.emulator.protocol.recv(n)
            assert data
            self.heard[1].extend(data)
            n -= len(data)

    def write(self, data: bytes) -> None:
        """Host bytes, in before the next tick's main loop on both: the emulator's next tick waits
        until its UART has taken them (the pacing of docs/PIL.md), as the socket pair has them."""
        self.host_end.write(data)
        self.emulator.protocol.sendall(data)
        self._written += len(data)

    def step(self, ticks: int = 1) -> None:
        for _ in range(ticks):
            self.rig.step()
            self.plant.step()
        self._listen()

    def _listen(self) -> None:
        while data := self.host_end.read(65536):
            self.heard[0].extend(data)

    def messages(self) -> tuple[list[Message], list[Message]]:
        self._listen()
        out: list[list[Message]] = []
        for stream in self.heard:
            frames = Deframer(SEED).feed(bytes(stream))
            out.append([decode(f.msg_id, f.payload) for f in frames])
        return out[0], out[1]

    def close(self) -> None:
        self.emulator.exit()
        self.emulator.close()
        self.device_end.close()
        self.host_end.close()


@pytest.fixture
def pair(image: Path) -> Iterator[Pair]:
    p = Pair(image)
    yield p
    p.close()


def stream(pair: Pair, start_tick: int, count: int, first_seq: int = 0) -> None:
    """A smooth shoulder move of ``count`` setpoints 10 ticks apart from ``start_tick``, each written
    a few ticks before it is due."""
    for i in range(count):
        s = (i + 1) / count
        q1 = 0.3 * (s - math.sin(2 * math.pi * s) / (2 * math.pi))
        v1 = 0.3 * (1 - math.cos(2 * math.pi * s)) * 100 / count
        target = start_tick + 10 * (i + 1)
        pair.write(frame(Setpoint(first_seq + i, target, (0.0, q1, 0.0), (0.0, v1, 0.0), (0.0, 0.0, 0.0))))
        pair.step(10)


def open_session(pair: Pair) -> None:
    pair.write(frame(Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 7)) + frame(Command(CommandCode.ENABLE, 1)))
    pair.step(20)


def test_a_short_move_gives_the_same_telemetry_sample_by_sample(pair: Pair) -> None:
    pair.step(5)
    open_session(pair)
    stream(pair, pair.rig.tick + 5, 30)
    pair.step(200)
    ours, theirs = pair.messages()
    telemetry = [m for m in ours if isinstance(m, Telemetry)]
    assert len(telemetry) > 100
    assert ours == theirs  # every message, Telemetry sample by sample, in order
    assert pair.rig.state == pair.plant.state and pair.rig.energy == pair.plant.energy
    assert pair.plant.state[1] > 0.2  # it moved
    stats = pair.pil.stats()
    assert 1500 < stats.isr_max < 4000 and stats.isr_mean > 200


def test_garbage_bad_crc_and_a_setpoint_beyond_a_limit_give_the_same_answers(pair: Pair) -> None:
    open_session(pair)
    damaged = bytearray(frame(HostHeartbeat(1)))
    damaged[2] ^= 0x55  # the CRC no longer matches
    pair.write(bytes(damaged) + os.urandom(300).replace(b"\0", b"\1") + b"\0")
    pair.step(20)
    beyond = math.radians(ROBOT.limits.theta1_deg[1]) + 0.5
    pair.write(frame(Setpoint(0, pair.rig.tick + 30, (0.0, beyond, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))))
    pair.step(50)
    ours, theirs = pair.messages()
    assert ours == theirs
    assert any(isinstance(m, Reject) for m in ours)
    assert pair.rig.state == pair.plant.state


def test_the_watchdog_latches_at_the_same_tick(pair: Pair) -> None:
    open_session(pair)
    stream(pair, pair.rig.tick + 5, 5)
    # the host goes silent with setpoints still due far ahead: the watchdog latches
    pair.write(frame(Setpoint(5, pair.rig.tick + 2000, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))))
    pair.step(DeviceConfig().watchdog_ticks + 100)
    ours, theirs = pair.messages()
    assert ours == theirs
    assert pair.pil.faults == pair.rig.endpoint.faults != FaultFlags.NONE  # type: ignore[union-attr]
    assert pair.rig.state == pair.plant.state


MOVE = ["--start", "0,0", "--goal", "90,0", "--method", "equal-time", "--compare", "linear"]


def test_host_killed_mid_stream_on_the_emulator_leaves_the_arm_held_and_the_fault_latched() -> None:
    served = Served("--target", "qemu")
    try:
        host = subprocess.Popen(
            [sys.executable, "-m", "host", "run", *MOVE, "--serial", served.port],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        served.wait_for("STREAMING", applied=40, timeout=60)
        host.send_signal(signal.SIGKILL)
        host.wait()
        fault = served.wait_for("FAULT", timeout=30)
        assert fault.group(3) in ("WATCHDOG", "HOST_LOST")
        settled = int(fault.group(1)) + 1500
        first = served.wait_for("FAULT", after_tick=settled, timeout=30)
        later = served.wait_for("FAULT", after_tick=int(first.group(1)) + 300, timeout=30)
        assert first.group(0).split("θ=")[0].split()[2:] == later.group(0).split("θ=")[0].split()[2:]
        theta = [line for line in served.output if line.startswith("t=")][-2:]
        assert theta[0].split("θ=")[1].split(")")[0] == theta[1].split("θ=")[1].split(")")[0]  # held
    finally:
        out = served.stop()
    assert "instructions per ISR" in out and "QEMU started in" in out


class _ServedInProcess:
    """The reference of the end-to-end test: the in-process C firmware on a socket pair in lockstep,
    with the timing of a served session (host.devices.LinkedController's): one rig for the whole
    run, idle ``idle`` ticks before the host connects, each motion after the unmeasured move to its
    start, streamed ``lead_s`` = 0.25 s ahead."""

    realtime = False
    link = "in process, served timing"
    firmware = "c"

    def __init__(self, robot: object, idle: int) -> None:
        from protocol.cli.link_options import DEFAULT_BAUDRATE
        from protocol.session import HostClient

        self.device_s = 0.0
        device_end, host_end = socket_pair()
        budget = ReceiveBudget.serial(DEFAULT_BAUDRATE, 1000)
        config = RigConfig(telemetry_ticks=5, firmware="c")
        self.rig = rig = Rig(ROBOT, SerialTransport(device_end, budget=budget), config)
        rig.log_digest = False
        for _ in range(idle):
            rig.step()
        self.client = HostClient(
            SerialTransport(host_end),
            clock=lambda: rig.tick / config.rate_hz,
            idle=rig.step,
            reply_timeout=0.05,
            retries=20,
            device_timeout=2.0,
        )
        self.client.connect()
        self.client.enable()

    def run_path(  # type: ignore[no-untyped-def]
        self, trajectory, *, method, every, window_s, resistance_ohm, progress=None, feed_forward=None
    ):
        from host.streaming import move_to
        from host.streaming import stream as stream_path

        start = (float(trajectory.q[0, 0]), float(trajectory.q[0, 1]))
        vmax, amax = trajectory.velocity_limit, trajectory.acceleration_limit
        move_to(self.client, start, velocity_limit=vmax, acceleration_limit=amax)
        return stream_path(
            self.client, trajectory, method=method, resistance_ohm=resistance_ohm, every=every,
            window_s=window_s, lead_s=0.25, progress=progress, feed_forward=feed_forward,
        )  # fmt: skip

    def close(self) -> None:
        pass


def test_serve_builds_the_image_again_when_the_firmware_is_newer() -> None:
    """serve --target qemu's image is never older than the firmware's sources: it once ran an image
    built before the drive changed (issue 19's gearbox blend), 108 µJ off the in-process C firmware
    on the linear path, with nothing said."""
    elf = default_image()
    os.utime(elf, (1, 1))  # older than every source
    assert default_image() == elf
    sources = [*ROOT.glob("firmware_sim/firmware/c/*.[ch]"), *ROOT.glob("firmware_sim/firmware/c/board/*/*")]
    assert elf.stat().st_mtime >= max(p.stat().st_mtime for p in sources)


RUN = ["run", "--start", "0,0", "--goal", "90,0", "--compare", "linear", "--json"]


def _paths(text: str) -> dict[str, dict[str, float]]:
    import json

    return {p["method"]: p for p in json.loads(text)["paths"]}


def test_armhost_run_through_serve_target_qemu_gives_the_in_process_energies(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 18's Done-when run, end to end: armhost run against serve --target qemu's pty gives the
    energies of the in-process C firmware with a served session's timing, to the analyzer's µJ."""
    served = Served("--target", "qemu")
    try:
        # the arm settles on its controller for about 0.85 s after power-up (a start at tick 349
        # measures 0.230832 J, one at 849 or later 0.230790 J): the host comes in after it
        served.wait_for("DISABLED", after_tick=1000, timeout=30)
        host = subprocess.run(
            [sys.executable, "-m", "host", *RUN, "--serial", served.port],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        out = served.stop()
    assert host.returncode == 0, host.stderr
    qemu = _paths(host.stdout)
    import host.cli.run as run_cli
    from host.cli import main as armhost

    monkeypatch.setattr(run_cli, "_controller", lambda *_: _ServedInProcess(ROBOT, idle=1000))
    capsys.readouterr()
    assert armhost(RUN) == 0
    ours = _paths(capsys.readouterr().out)
    for method in ("optimal", "linear"):
        q, o = qemu[method], ours[method]
        assert q["setpoints"] == q["applied"] == o["applied"] == 102
        # The host picks each start from the tick it last heard, in its own (wall-clock) time: a start
        # a few hundred ticks later moves an energy by a few µJ (docs/PIL.md: 0-80 ticks none, 200
        # ticks 3 µJ). Without the pacing the linear path came 1,777 µJ off, or its stream ran dry.
        assert abs(q["energy_j"] - o["energy_j"]) <= 10e-6, (method, q["energy_j"], o["energy_j"])
        assert abs(q["max_tracking_error_rad"] - o["max_tracking_error_rad"]) < 5e-5
    assert "instructions per ISR" in out
