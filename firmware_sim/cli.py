"""``python -m firmware_sim serve`` (also ``armsim-device serve``): the virtual controller as a
process of its own, behind the kind of port real hardware presents.

- ``--serial pty`` creates a pseudo-terminal and prints its path (``--serial DEVICE`` or a pyserial
  URL opens one, at ``--baudrate``); the host connects with pyserial: ``armhost run --serial
  /dev/pts/N``.
- ``-i slcan -c pty`` presents the controller's CAN side as an SLCAN (Lawicel) USB-CAN adapter on a
  new pty and prints its path; any python-can client connects with ``interface="slcan"``:
  ``armhost run -i slcan -c /dev/pts/M``.
- ``-i INTERFACE -c CHANNEL`` (``-b``, ``--bus-kwargs``…, python-can's bus options; what they leave
  out comes from python-can's configuration, ``CAN_INTERFACE`` or ``~/.canrc``; ``--can`` for that
  alone) joins a python-can bus (``-i socketcan -c vcan0``).
- ``--log FILE`` writes a bus log (``.asc``, ``.blf``, ``.log``, ``.csv``…) of the device's traffic.

``--firmware c`` (the default where it is built) runs the C firmware, ``--firmware python`` the
Python model it is held to bit for bit; the start-up line says which runs.

``--target qemu`` runs the firmware image itself on QEMU's emulated Cortex-M4 (``mps2-an386``,
``make image``; the Debian package qemu-system-arm), the plant in this process, one frame each way
on its second UART every tick (docs/PIL.md): a processor in the loop. Its protocol UART is presented
as a pty (``--serial pty``, the default there), and it runs in lockstep unless ``--realtime``. The
protocol is paced: a tick waits until the emulated UART has taken what its main loop needs of the
host's bytes, and what it sent is on the pty before the next (Telemetry is not decimated). On exit
it adds the instructions per ISR the emulator saw, the protocol's bytes and QEMU's start-up time.

``--realtime`` (the default but for ``--target qemu``) paces the 1 kHz control interrupt by the
wall clock; ``--lockstep`` runs ticks as fast as possible. A status line is printed every
``--status-every`` seconds and the timing statistics on exit (SIGINT or SIGTERM, or after
``--duration``). It opens no network socket (``--target qemu``: only to QEMU, on 127.0.0.1).
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, NoReturn

from firmware_sim.analyzer import AnalyzerConfig
from firmware_sim.errors import SimConfigError
from firmware_sim.firmware.native import DEFAULT_FIRMWARE, FIRMWARES, FirmwareName
from firmware_sim.rig import Pacer, Rig, RigConfig, check_initial_pose
from protocol.cli.link_options import LinkOptions, add_link_arguments, link_options
from protocol.errors import ProtocolError
from protocol.robot import Robot, load_robot
from protocol.session import DeviceConfig
from protocol.transport.base import Transport

if TYPE_CHECKING:
    from firmware_sim.pil import Emulator, PilDevice, ProtocolRelay

__all__ = ["main"]


HELP = (__doc__ or "").replace("``", "")  # the module doc, as plain text for --help


FIRMWARE_NAMES = {"c": "C", "python": "Python model"}
SERIAL_TELEMETRY_TICKS = 5
CAN_TELEMETRY_TICKS = 20
"""Telemetry every 20 ticks on CAN: with the analyzer's readings, heartbeats and acks the device then
sends about 530 frames/s while streaming, where python-can 4.6's slcan interface reads 1,500 frames/s
beside two CPU-bound processes and 4,000 on an idle machine here (bench/bench_slcan.py), before the
host's own work on each; at 200 Hz it sent about 1,200 and the host fell behind on a loaded machine."""


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one ``error: …`` line naming the command (and exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("armsim")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="armsim-device", description=HELP.split("\n\n")[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=Parser)
    serve = sub.add_parser(
        "serve",
        help="run the virtual controller until stopped",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_link_arguments(serve, device=True)
    pace = serve.add_mutually_exclusive_group()
    pace.add_argument(
        "--realtime",
        dest="realtime",
        action="store_true",
        default=None,
        help="pace the control interrupt by the wall clock (default, but for --target qemu)",
    )
    pace.add_argument(
        "--lockstep",
        dest="realtime",
        action="store_false",
        help="run ticks as fast as possible (the default for --target qemu)",
    )
    serve.add_argument(
        "--target",
        choices=("rig", "qemu"),
        default="rig",
        help="rig: the firmware in this process (default); qemu: the firmware image on QEMU's "
        "mps2-an386, processor in the loop (docs/PIL.md)",
    )
    serve.add_argument(
        "--image",
        metavar="ELF",
        default=None,
        help="--target qemu: the image (default: build/mps2_an386/firmware.elf, built by make image)",
    )
    serve.add_argument("--robot", metavar="FILE", default=None, help="robot description TOML")
    serve.add_argument(
        "--firmware",
        choices=FIRMWARES,
        default=DEFAULT_FIRMWARE,
        help=f"the C firmware or the Python model it is held to bit for bit (default: {DEFAULT_FIRMWARE})",
    )
    serve.add_argument(
        "--initial",
        default="0,0,0",
        metavar="θ0,θ1,θ2",
        help="pose at power-up, degrees, every joint: base yaw, shoulder, elbow (default: 0,0,0)",
    )
    serve.add_argument(
        "--status-every",
        type=float,
        default=1.0,
        metavar="S",
        help="seconds between status lines; 0 for none (default: 1)",
    )
    serve.add_argument(
        "--duration",
        type=float,
        default=math.inf,
        metavar="S",
        help="stop after S seconds of controller time (with --lockstep: simulated seconds); "
        "default: until SIGINT or SIGTERM",
    )
    serve.add_argument(
        "--telemetry-every",
        type=int,
        default=None,
        metavar="TICKS",
        help=f"ticks between telemetry messages (default: {SERIAL_TELEMETRY_TICKS} on a serial line, "
        f"200 Hz; {CAN_TELEMETRY_TICKS} on CAN, 50 Hz, which python-can's slcan interface reads on a "
        "loaded machine: docs/PROTOCOL.md)",
    )
    serve.set_defaults(func=serve_command)
    return parser


def open_link(options: LinkOptions, rate_hz: int) -> tuple[Transport, str]:
    """The device side of the link ``options`` name, with the receive budget of a controller ticked
    at ``rate_hz``, and the line that tells the host what to open (``serial: /dev/pts/N``, ``slcan:
    /dev/pts/M``, ``can: socketcan:vcan0``)."""
    from protocol.cli.link_options import open_link as open_options

    if options.kind == "serial" and options.serial == "pty":
        from protocol.transport.pty import PtyPort  # POSIX only: imported where it is used

        port = PtyPort()
        transport, _ = open_options(options, port=port, rate_hz=rate_hz)
        return transport, f"serial: {port.slave_path}"
    bus = options.bus_given
    if options.kind == "can" and bus.get("interface") == "slcan" and bus.get("channel") == "pty":
        from firmware_sim.hil.slcan import SlcanDeviceBus

        device_bus = SlcanDeviceBus()
        transport, _ = open_options(options, bus=device_bus, rate_hz=rate_hz)
        return transport, f"slcan: {device_bus.slave_path}"
    transport, where = open_options(options, rate_hz=rate_hz)
    kind, _, rest = where.partition(" ")
    return transport, f"{kind}: {rest}"


def serve_command(args: argparse.Namespace) -> int:
    link = link_options(args)
    if args.target == "qemu":
        return serve_qemu(args, link)
    if args.realtime is None:
        args.realtime = True
    if link.kind is None:
        raise SimConfigError(
            "a link is needed: --serial pty|URL, or a python-can bus (-i slcan -c pty, -i INTERFACE -c "
            "CHANNEL, or --can for the bus python-can's configuration names)"
        )
    node = link.node_id
    robot = load_robot(args.robot)
    telemetry = SERIAL_TELEMETRY_TICKS if link.kind == "serial" else CAN_TELEMETRY_TICKS
    config = _serve_config(args, robot, node, telemetry, args.firmware)
    transport, where = open_link(link, config.rate_hz)
    try:
        rig = Rig(robot, transport, config)  # raises SimConfigError for a robot it cannot represent
    except BaseException:
        transport.close()
        raise
    rig.log_digest = False
    mode = "realtime" if args.realtime else "lockstep"
    header = (
        f"controller node {node} at {config.rate_hz} Hz, {mode}, robot {robot.name}, "
        f"actuator {robot.actuator.name}, firmware {FIRMWARE_NAMES[rig.firmware]}"
    )
    try:
        _serve_ticks(args, rig, where, header, bool(args.realtime))
    finally:
        transport.close()
    return 0


def _serve_config(
    args: argparse.Namespace, robot: Robot, node: int, telemetry_default: int, firmware: FirmwareName
) -> RigConfig:
    """The served rig's configuration from serve's options, each checked (SimConfigError)."""
    pose = _pose(args, robot)
    telemetry = telemetry_default if args.telemetry_every is None else args.telemetry_every
    if telemetry < 1:
        raise SimConfigError("--telemetry-every: must be at least 1")
    if not (math.isfinite(args.status_every) and args.status_every >= 0):
        raise SimConfigError(f"--status-every: expected seconds ≥ 0, got {args.status_every:g}")
    if not args.duration > 0:  # NaN fails too; inf is the default (until stopped)
        raise SimConfigError(f"--duration: expected seconds > 0, got {args.duration:g}")
    return RigConfig(
        initial_deg=pose,
        telemetry_ticks=telemetry,
        device=DeviceConfig(node_id=node),
        # the last minute of readings (the host has them all): memory stays bounded while serving
        analyzer=AnalyzerConfig(keep_readings=round(60 / AnalyzerConfig().update_interval_s)),
        firmware=firmware,
    )


def _serve_ticks(args: argparse.Namespace, rig: Rig, where: str, header: str, realtime: bool) -> None:
    """Serve ``rig`` until SIGINT/SIGTERM or ``--duration``: the link and the header printed, a
    status line every ``--status-every`` seconds, and on the way out the ticks run (and the timing,
    paced by the wall clock when ``realtime``)."""
    stop = [False]

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop[0] = True

    if threading.current_thread() is threading.main_thread():  # only there can Python take signals
        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
    print(where, flush=True)
    print(header, flush=True)
    rate = rig.config.rate_hz
    pacer = Pacer(rate)
    began = time.perf_counter()
    next_status = began + args.status_every if args.status_every > 0 else math.inf
    ticks = math.inf if math.isinf(args.duration) else round(args.duration * rate)
    k = 0
    try:
        while not stop[0] and k < ticks:
            if realtime:
                pacer.wait(k)
            rig.step()
            k += 1
            if k % 50 == 0 and time.perf_counter() >= next_status:
                next_status += args.status_every
                print(status(rig, pacer if realtime else None, time.perf_counter() - began), flush=True)
    finally:
        elapsed = time.perf_counter() - began
        print(
            f"stopped after {k} ticks ({k / rate:.2f} s simulated in {elapsed:.2f} s, "
            f"{k / max(elapsed, 1e-9):.0f} ticks/s)",
            flush=True,
        )
        if realtime:
            print("timing: " + pacer.stats().line(), flush=True)


def _pose(args: argparse.Namespace, robot: Robot) -> tuple[float, float, float]:
    try:
        t0, t1, t2 = (float(v) for v in args.initial.split(","))
    except ValueError:
        raise SimConfigError(
            f"--initial: expected 'θ0,θ1,θ2' in degrees (base yaw, shoulder, elbow), got {args.initial!r}"
        ) from None
    try:
        check_initial_pose(robot, (t0, t1, t2))
    except SimConfigError as exc:
        raise SimConfigError(f"--initial: {exc}") from None
    return t0, t1, t2


def serve_qemu(args: argparse.Namespace, link: LinkOptions) -> int:
    """``serve --target qemu``: the image on the emulator, this process its plant (docs/PIL.md)."""
    from firmware_sim.pil import Emulator, PilDevice, ProtocolRelay, default_image
    from protocol.crc import crc16_seed
    from protocol.messages import SCHEMA_FINGERPRINT
    from protocol.transport.budget import ReceiveBudget

    if link.kind == "can" or (link.kind == "serial" and link.serial != "pty") or args.log:
        raise SimConfigError(
            "--target qemu: the image's protocol UART is presented as a pty (--serial pty, the default); "
            "no CAN link or bus log"
        )
    if args.firmware != DEFAULT_FIRMWARE and args.firmware != "c":
        raise SimConfigError("--target qemu runs the C firmware's image: --firmware python does not apply")
    robot = load_robot(args.robot)
    realtime = bool(args.realtime)
    config = _serve_config(args, robot, link.node_id, SERIAL_TELEMETRY_TICKS, DEFAULT_FIRMWARE)
    rig = Rig(robot, None, config)
    if rig.k != _image_constants(robot):
        raise SimConfigError(
            "--target qemu: the image is built with the default robot's constants at 1000 Hz "
            "(fw_constants_default.h); this robot's differ"
        )
    emulator = Emulator(Path(args.image) if args.image else default_image())
    relay: ProtocolRelay | None = None
    try:
        budget = ReceiveBudget.serial(link.baudrate, config.rate_hz)
        relay = ProtocolRelay(emulator.protocol)
        device = PilDevice(
            emulator,
            rig,
            config.device,
            seed=crc16_seed(SCHEMA_FINGERPRINT),
            budget=budget,
            sense=lambda: rig.encoders.read(rig.state[:3]),
            port=relay,
        )
        rig.attach(device)
        return _serve_loop(
            args, rig, config, f"serial: {relay.slave_path}", realtime, device, emulator, relay
        )
    finally:
        if relay is not None:
            relay.close()
        emulator.close()


def _image_constants(robot: Robot) -> object:
    from firmware_sim.firmware.constants import build_constants

    return build_constants(robot, robot.actuator, rate_hz=1000)


def _serve_loop(
    args: argparse.Namespace,
    rig: Rig,
    config: RigConfig,
    where: str,
    realtime: bool,
    device: PilDevice,
    emulator: Emulator,
    relay: ProtocolRelay,
) -> int:
    robot = rig.robot
    header = (
        f"controller node {config.device.node_id} at {config.rate_hz} Hz, "
        f"{'realtime' if realtime else 'lockstep'}, robot {robot.name}, actuator {robot.actuator.name}, "
        f"firmware C image on qemu-system-arm mps2-an386 (processor in the loop; started in "
        f"{emulator.startup_s:.2f} s), telemetry every {config.telemetry_ticks} ticks (not decimated: "
        "the UART sends at once), each tick held until UART0 has taken the host's bytes (docs/PIL.md)"
    )
    _serve_ticks(args, rig, where, header, realtime)
    print("emulator: " + device.stats().line() + f"; QEMU started in {emulator.startup_s:.3f} s", flush=True)
    print("protocol: " + device.pacing_line(), flush=True)
    if relay.dropped:
        print(f"protocol pty: {relay.dropped} bytes dropped while nobody read", flush=True)
    emulator.exit()
    return 0


def status(rig: Rig, pacer: Pacer | None, elapsed: float) -> str:
    ep = rig.endpoint if rig.endpoint is not None else rig.device
    assert ep is not None
    line = (
        f"t={elapsed:7.2f} s tick {rig.tick} {ep.state.name} faults {ep.faults.names()} "
        f"applied {ep.taken} streams {ep.streams_ended} "
        f"θ=({', '.join(f'{math.degrees(q):.1f}°' for q in rig.state[:3])}) rx dropped {rig.rx_dropped}"
    )
    if pacer is not None and pacer.recent:
        recent = sorted(pacer.recent)
        line += (
            f" lateness p99 {recent[int(0.99 * (len(recent) - 1))] * 1e3:.3f} ms overruns {pacer.overruns}"
        )
    return line


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``armsim-device`` with ``argv``; returns the exit status. Ctrl-C before the controller
    serves is one ``error: interrupted`` line and 130; while it serves, SIGINT and SIGTERM stop it
    cleanly (status 0, with its timing statistics)."""
    from protocol.cli.console import Console

    console = Console()

    def command() -> int:
        parser = build_parser()
        args = parser.parse_args(argv)
        console.configure(debug=args.debug)
        try:
            return int(args.func(args))
        except (ProtocolError, ValueError, OSError) as exc:
            if args.debug or isinstance(exc, BrokenPipeError):
                raise
            console.error(str(exc))
            return 1

    return console.run(command)
