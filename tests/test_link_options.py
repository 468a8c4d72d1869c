"""The one set of link options (:mod:`protocol.cli.link_options`) that ``armhost run`` and
``armsim-device serve`` share: python-can's bus arguments and configuration, pyserial URLs, ``--node``,
``--log`` on every link, and refusals that leave nothing open."""

from __future__ import annotations

import argparse
import itertools
import os
import threading
import time
from pathlib import Path

import can
import pytest

from firmware_sim.cli import build_parser
from protocol.can_mapping import CanReassembler, to_frames
from protocol.cli.link_options import add_link_arguments, link_options, open_link_from
from protocol.errors import TransportError
from protocol.messages import DeviceState, FaultFlags, Heartbeat, Message, Setpoint, Telemetry
from protocol.session import HostClient
from protocol.transport import CanTransport, SerialTransport
from protocol.transport.pty import PtyPort

_channels = itertools.count()
MESSAGES: list[Message] = [
    Setpoint(7, 1234, (0.1, -0.2, 0.3), (1.0, -1.0, 0.5), (0.01, 0.02, -0.03)),
    Heartbeat(99, DeviceState.STREAMING, FaultFlags.NONE),
    Telemetry(5, 1.25, 0b101, 7, (1.0, 2.0, 3.0), (0.5, 0.0, -0.5), (0.1, 0.2, 0.3)),
]


@pytest.fixture
def channel() -> str:
    return f"options-{os.getpid()}-{next(_channels)}"


@pytest.fixture(autouse=True)
def no_python_can_configuration(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """python-can's configuration as a test sets it: no CAN_* variables, a home of its own (where
    ~/.canrc is read). Returns that home."""
    for name in list(os.environ):
        if name.startswith("CAN_"):
            monkeypatch.delenv(name)
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    if Path("/etc/can.conf").exists():
        pytest.skip("/etc/can.conf configures python-can on this machine")
    return home


def parse(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_link_arguments(parser)
    return parser.parse_args(argv)


def exchange(a: CanTransport | SerialTransport, b: CanTransport | SerialTransport) -> list[Message]:
    for message in MESSAGES:
        a.send(message)
    return [b.recv_or_raise(2.0) for _ in MESSAGES]


def open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


def test_serial_takes_a_pyserial_url_and_a_baud_rate(tmp_path: Path) -> None:
    port = PtyPort()
    trace = tmp_path / "spy.txt"
    host, where = open_link_from(
        parse("--serial", f"spy://{port.slave_path}?file={trace}", "--baudrate", "115200")
    )
    device = SerialTransport(port)
    try:
        assert where == f"serial spy://{port.slave_path}?file={trace}"
        assert isinstance(host, SerialTransport) and host.port.baudrate == 115200  # type: ignore[attr-defined]
        assert exchange(host, device) == MESSAGES
    finally:
        host.close()
        device.close()
    assert trace.stat().st_size > 0  # pyserial's spy saw the traffic


def test_bus_arguments_reach_the_python_can_bus(channel: str) -> None:
    host, where = open_link_from(
        parse("-i", "virtual", "-c", channel, "--node", "3", "--bus-kwargs", "preserve_timestamps=True")
    )
    device = CanTransport.open(channel=channel, node_id=3)
    try:
        assert where == f"can virtual:{channel}" and host.node_id == 3
        assert isinstance(host, CanTransport) and host.bus.preserve_timestamps is True
        assert exchange(host, device) == MESSAGES
    finally:
        host.close()
        device.close()


def slcan_commands(port: PtyPort, *argv: str) -> list[bytes]:
    """The SLCAN commands python-can sends an adapter on ``port`` as the options open it, up to the
    one that opens the channel (each read waits for the port to be readable, at most 5 s)."""
    transport, _ = open_link_from(parse("-i", "slcan", "-c", port.slave_path, *argv))
    port.timeout = 5.0
    try:
        seen = b""
        while b"O\r" not in seen and (more := port.read(4096)):
            seen += more
    finally:
        transport.close()
        port.timeout = 0.0
    return [c for c in seen.split(b"\r") if c]


def test_bit_rate_from_the_option_then_the_environment_then_the_file_then_the_protocols(
    monkeypatch: pytest.MonkeyPatch, no_python_can_configuration: Path
) -> None:
    port = PtyPort()
    try:
        # python-can's SLCAN rate commands: S4 125k, S5 250k, S6 500k, S8 1M
        (no_python_can_configuration / ".canrc").write_text("[default]\nbitrate = 125000\n")
        assert "S4" in map(bytes.decode, slcan_commands(port))
        monkeypatch.setenv("CAN_BITRATE", "250000")
        assert "S5" in map(bytes.decode, slcan_commands(port))
        assert "S6" in map(bytes.decode, slcan_commands(port, "-b", "500000"))
        monkeypatch.delenv("CAN_BITRATE")
        (no_python_can_configuration / ".canrc").unlink()
        assert "S8" in map(bytes.decode, slcan_commands(port))  # the protocol's 1 Mbit/s
    finally:
        port.close()


@pytest.mark.parametrize("source", ["environment", "file"])
def test_the_bus_named_by_python_cans_configuration(
    source: str, channel: str, monkeypatch: pytest.MonkeyPatch, no_python_can_configuration: Path
) -> None:
    if source == "environment":
        monkeypatch.setenv("CAN_INTERFACE", "virtual")
        monkeypatch.setenv("CAN_CHANNEL", channel)
    else:
        (no_python_can_configuration / ".canrc").write_text(
            f"[default]\ninterface = virtual\nchannel = {channel}\n"
        )
    assert link_options(parse()).kind is None  # a configuration alone asks for no link…
    host, where = open_link_from(parse("--can"))  # …--can takes the bus it names
    device = CanTransport.open(channel=channel)
    try:
        assert where == f"can virtual:{channel}"
        assert exchange(host, device) == MESSAGES
    finally:
        host.close()
        device.close()
    other = f"{channel}-other"  # the command line wins over the configuration
    host, where = open_link_from(parse("-c", other))
    host.close()
    assert where == f"can virtual:{other}"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--can"], "no CAN interface named: give -i/--interface, or set CAN_INTERFACE"),
        (["-i", "virtual", "-c", "x", "-b", "0"], "-b/--bitrate: must be a positive number of bit/s, got 0"),
        (["-i", "virtual", "--data-bitrate", "-1"], "--data-bitrate: must be a positive number of bit/s"),
        (
            ["--serial", "loop://", "-c", "x"],
            "--serial: a serial link takes no CAN bus options (got -c/--channel)",
        ),
        (["-i", "virtual", "--baudrate", "9600"], "--baudrate: the rate of a serial link"),
        (["--serial", "loop://", "--baudrate", "0"], "--baudrate: must be a positive number of baud"),
        (["--serial", "loop://", "--node", "32"], "--node: must be 0..31, got 32"),
        (["--serial", "/dev/does-not-exist"], "cannot open serial port '/dev/does-not-exist'"),
        (["-i", "slcan", "-c", "/dev/does-not-exist"], "cannot open CAN bus slcan:/dev/does-not-exist"),
        (["-i", "virtual", "-c", "{channel}", "--log", "bus.unknown"], "--log: No write support"),
        (["--serial", "loop://", "--log", "bus.unknown"], "--log: No write support"),
        (["-i", "slcan", "-c", "{pty}", "--log", "bus.unknown"], "--log: No write support"),
        (["--serial", "{pty}", "--log", "bus.unknown"], "--log: No write support"),
        (["-i", "virtual", "-c", "{channel}", "--log", "/does-not-exist/bus.asc"], "--log: cannot write"),
    ],
)
def test_bad_options_are_refused_and_leave_nothing_open(
    argv: list[str], message: str, channel: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    pty = PtyPort()  # a port that opens: the failure comes after it
    before = open_fds()
    try:
        with pytest.raises(TransportError) as caught:
            open_link_from(parse(*(a.format(channel=channel, pty=pty.slave_path) for a in argv)))
    finally:
        pty.close()
    assert str(caught.value).startswith(message), caught.value
    assert "\n" not in str(caught.value)
    assert open_fds() < before  # no port, pty or log file left open (and the test's pty closed)
    assert channel not in can.interfaces.virtual.channels  # no bus left on the channel
    assert list(work.iterdir()) == []  # and no log file left behind


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["-i", "carrier-pigeon"], "argument -i/--interface: invalid choice: 'carrier-pigeon'"),
        (["-i", "virtual", "-b", "fast"], "argument -b/--bitrate: invalid int value: 'fast'"),
        (["-i", "virtual", "--bus-kwargs", "receive_own_messages"], "Unable to parse bus keyword argument"),
    ],
)
def test_malformed_options_are_usage_errors(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Refused by the parser: one ``error:`` line (the programs' parsers), exit status 2."""
    from firmware_sim.cli import main as serve_main
    from host.cli import main as host_main

    for main, head in ((host_main, ["run", "--start", "0,0", "--goal", "10,0"]), (serve_main, ["serve"])):
        with pytest.raises(SystemExit) as exited:
            main([*head, *argv])
        assert exited.value.code == 2
        out, err = capsys.readouterr()
        assert out == "" and err.startswith("error: ") and err.count("\n") == 1 and message in err, err


def test_a_serial_log_holds_the_messages_as_their_can_frames(tmp_path: Path) -> None:
    """On a serial link --log writes each message as the frames the CAN link carries it in: the
    reassembler of the CAN link reads the messages back from the log, sent (Tx) and received (Rx)."""
    path = tmp_path / "serial.asc"
    host, _ = open_link_from(parse("--serial", "loop://", "--log", str(path)))  # loop://: echoes
    try:
        for message in MESSAGES:
            host.send(message)
        assert [host.recv_or_raise(1.0) for _ in MESSAGES] == MESSAGES
    finally:
        host.close()
    frames = list(can.LogReader(str(path)))
    assert all(not f.is_extended_id for f in frames)
    assert len(frames) == 2 * sum(len(to_frames(m, 1, host.seed)) for m in MESSAGES)
    for rx in (False, True):
        reassembler = CanReassembler(host.seed)
        done = [reassembler.feed(f.arbitration_id, bytes(f.data)) for f in frames if f.is_rx is rx]
        assert [d for d in done if d is not None] == [(1, m) for m in MESSAGES]


def test_socketcan_options_when_the_kernel_has_vcan0() -> None:
    try:
        can.Bus(interface="socketcan", channel="vcan0", ignore_config=True).shutdown()
    except Exception as exc:
        pytest.skip(f"no socketcan vcan0 here: {exc}")
    host, where = open_link_from(parse("-i", "socketcan", "-c", "vcan0"))
    device = CanTransport.open(interface="socketcan", channel="vcan0")
    try:
        assert where == "can socketcan:vcan0" and exchange(host, device) == MESSAGES
    finally:
        host.close()
        device.close()


# --- the device's side: armsim-device serve --------------------------------------------------------


def test_serve_joins_a_python_can_bus_and_logs_it(
    channel: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``armsim-device serve -i virtual -c CHANNEL --log dev.asc`` for 1.5 s of its time, in a thread
    of this process (a virtual bus is in-process only), answers a host on the channel and logs both
    directions."""
    log = tmp_path / "dev.asc"
    argv = [
        "serve",
        "-i",
        "virtual",
        "-c",
        channel,
        "--log",
        str(log),
        "--duration",
        "1.5",
        "--status-every",
        "0",
    ]
    args = build_parser().parse_args(argv)
    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(args.func(args)), daemon=True)
    thread.start()
    deadline = time.monotonic() + 5.0
    while channel not in can.interfaces.virtual.channels and time.monotonic() < deadline:
        time.sleep(0.01)
    with CanTransport.open(channel=channel) as link:
        info = HostClient(link).connect()
        assert info.joint_count == 3
    thread.join(timeout=10)
    assert result == [0]
    assert capsys.readouterr().out.startswith(f"can: virtual:{channel}\n")
    frames = list(can.LogReader(str(log)))
    assert any(not f.is_rx for f in frames) and any(f.is_rx for f in frames)  # its heartbeats, the host's
    assert {f.arbitration_id & 0x1F for f in frames} == {1}  # all of node 1
