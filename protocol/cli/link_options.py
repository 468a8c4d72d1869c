"""The link options of both programs, ``armhost run`` (the host) and ``armsim-device serve`` (the
device): one set, parsed and opened here.

- ``--serial URL`` — a serial link: a device path, a pty, or any pyserial URL (``loop://``,
  ``spy://…``, ``socket://127.0.0.1:PORT``, ``rfc2217://…``); ``--baudrate`` its rate.
- a CAN link — python-can's own bus options, as ``can.logger`` and ``can.viewer`` take them
  (:func:`can.cli.add_bus_arguments`): ``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``,
  ``--fd``, ``--data-bitrate``, ``--timing``, ``--bus-kwargs k=v …``. Whatever they leave out comes
  from python-can's configuration, as for any python-can program: ``CAN_INTERFACE``,
  ``CAN_CHANNEL``, ``CAN_BITRATE``, ``CAN_CONFIG`` and the configuration files (``~/.canrc``,
  ``~/.can``, ``~/can.conf``, ``/etc/can.conf``; ``can.ini`` on Windows). Any of them asks for a CAN
  link; ``--can`` asks for the bus the configuration alone names.
- ``--node N`` — the device's node id on the link; ``--log FILE`` — a bus log of every frame the
  link sends and receives, written by python-can (``can.Logger``: the format by the extension,
  ``.asc``, ``.blf``, ``.log``, ``.csv``, ``.mf4``, ``.trc``, ``.txt``, ``.gz``; ``.csv`` keeps no
  Tx/Rx direction, ``.asc``, ``.blf``, ``.log`` and ``.trc`` do). On a serial link
  the messages are logged as the CAN frames they would be on the CAN link (see
  :mod:`protocol.transport.serial`).

A CAN bus not given a bit rate (nor a ``--timing``) anywhere is opened at the protocol's
1 Mbit/s; a ``virtual`` bus takes none. The SLCAN interface is opened without python-can's 2 s wait
for an adapter to reset, unless ``--bus-kwargs sleep_after_open=…`` says otherwise.

:func:`link_options` checks the options without opening anything, :func:`open_link` opens what they
name; a bad option is a :class:`~protocol.errors.TransportError` naming it.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass
from typing import Any, Literal

import can
import can.cli

from protocol.can_mapping import MAX_NODE_ID
from protocol.errors import TransportError
from protocol.session import DeviceConfig
from protocol.transport.base import FrameListener, Transport
from protocol.transport.budget import ReceiveBudget

__all__ = [
    "BUS_OPTIONS",
    "DEFAULT_BAUDRATE",
    "DEFAULT_BITRATE",
    "DEFAULT_NODE",
    "LinkOptions",
    "add_link_arguments",
    "link_options",
    "open_link",
    "open_link_from",
    "open_log",
]

DEFAULT_BITRATE = 1_000_000  # bit/s, the protocol's CAN bit rate
DEFAULT_BAUDRATE = 1_000_000  # the serial line's rate (a pty ignores it)
DEFAULT_NODE = DeviceConfig().node_id

# python-can's namespace keys (can.cli.create_bus_from_namespace) and the options that set them
BUS_OPTIONS = {
    "interface": "-i/--interface",
    "channel": "-c/--channel",
    "bitrate": "-b/--bitrate",
    "fd": "--fd",
    "data_bitrate": "--data-bitrate",
    "timing": "--timing",
    "bus_kwargs": "--bus-kwargs",
}


def add_link_arguments(parser: argparse.ArgumentParser, *, device: bool = False) -> None:
    """Add the link options to ``parser``: ``--serial``, ``--baudrate``, ``--can``, ``--node``,
    ``--log`` and python-can's bus options. ``device``: the help of the device's side (``serve``),
    where ``--serial pty`` and ``-i slcan -c pty`` create a pty (the caller opens those)."""
    group = parser.add_argument_group(
        "link",
        "--serial, or a python-can bus: the bus arguments, and python-can's configuration "
        "(CAN_INTERFACE, ~/.canrc…) for what they leave out",
    )
    group.add_argument(
        "--serial",
        metavar="pty|URL" if device else "URL",
        default=None,
        help=(
            "serve on a new pty (its path is printed), or on a serial device or pyserial URL"
            if device
            else "a serial port: a device, a pty (e.g. the one 'armsim-device serve --serial pty' printed) "
            "or a pyserial URL (socket://127.0.0.1:PORT, spy://…)"
        ),
    )
    group.add_argument(
        "--baudrate",
        type=int,
        default=None,
        metavar="BAUD",
        help=f"the serial line's rate (default: {DEFAULT_BAUDRATE})",
    )
    group.add_argument(
        "--can",
        action="store_true",
        help="a python-can bus as python-can's configuration names it (implied by any bus argument)",
    )
    group.add_argument(
        "--node",
        type=int,
        default=None,
        metavar="N",
        help=f"the device's node id on the link, 0..{MAX_NODE_ID} (default: {DEFAULT_NODE})",
    )
    group.add_argument(
        "--log",
        metavar="FILE",
        default=None,
        help="write a bus log of every frame the link sends and receives (the in-process link too), with "
        "python-can's writers, the format by the extension (.asc, .blf, .log, .csv …); on a serial link "
        "its messages as the CAN frames they would be",
    )
    can.cli.add_bus_arguments(
        parser,
        group_title=f"bus arguments (python-can; a bit rate given nowhere is {DEFAULT_BITRATE})"
        + (": -i slcan -c pty presents an SLCAN adapter on a new pty" if device else ""),
    )


@dataclass(frozen=True)
class LinkOptions:
    """The link the options name, checked, not opened. ``kind`` is ``None`` when none was asked for
    (the host then runs its controller in-process); ``bus`` holds python-can's options as given."""

    kind: Literal["serial", "can"] | None
    serial: str | None
    baudrate: int
    bus: argparse.Namespace
    node_id: int
    node_given: bool
    log: str | None

    @property
    def bus_given(self) -> dict[str, Any]:
        return dict(vars(self.bus))


def link_options(namespace: argparse.Namespace) -> LinkOptions:
    """Check the link options in ``namespace`` (from :func:`add_link_arguments`); raises
    :class:`TransportError` naming the option that is wrong. Opens nothing."""
    bus = argparse.Namespace(**{key: getattr(namespace, key) for key in BUS_OPTIONS if key in namespace})
    serial_url = getattr(namespace, "serial", None)
    given = [BUS_OPTIONS[key] for key in vars(bus)] + (["--can"] if getattr(namespace, "can", False) else [])
    if serial_url is not None and given:
        raise TransportError(f"--serial: a serial link takes no CAN bus options (got {', '.join(given)})")
    kind: Literal["serial", "can"] | None = "serial" if serial_url is not None else "can" if given else None
    baudrate = getattr(namespace, "baudrate", None)
    if baudrate is not None:
        if kind != "serial":
            raise TransportError(
                "--baudrate: the rate of a serial link (--serial); a CAN bus takes -b/--bitrate"
            )
        if baudrate <= 0:
            raise TransportError(f"--baudrate: must be a positive number of baud, got {baudrate}")
    for key in ("bitrate", "data_bitrate"):
        value = getattr(bus, key, None)
        if value is not None and value <= 0:
            raise TransportError(f"{BUS_OPTIONS[key]}: must be a positive number of bit/s, got {value}")
    node = getattr(namespace, "node", None)
    if node is not None and not 0 <= node <= MAX_NODE_ID:
        raise TransportError(f"--node: must be 0..{MAX_NODE_ID}, got {node}")
    return LinkOptions(
        kind=kind,
        serial=serial_url,
        baudrate=DEFAULT_BAUDRATE if baudrate is None else baudrate,
        bus=bus,
        node_id=DEFAULT_NODE if node is None else node,
        node_given=node is not None,
        log=getattr(namespace, "log", None),
    )


def open_log(path: str) -> can.Listener:
    """python-can's writer for ``path`` (``can.Logger``: the format by the extension), as the
    listener of a link; :class:`TransportError` naming ``--log`` if it cannot be written."""
    try:
        return can.Logger(path)
    except ValueError as exc:  # python-can: a file type it cannot write
        raise TransportError(f"--log: {exc}") from None
    except OSError as exc:
        raise TransportError(f"--log: cannot write {path}: {exc.strerror or exc}") from None


def open_link(
    options: LinkOptions,
    *,
    port: Any | None = None,
    bus: can.BusABC | None = None,
    listener: FrameListener | None = None,
    rate_hz: int | None = None,
) -> tuple[Transport, str]:
    """Open the link ``options`` name, with its ``--log``; returns the transport and the link in
    words (``serial /dev/pts/3``, ``can slcan:/dev/pts/4``). ``port`` or ``bus``: one the caller
    opened for the link (a pty it created), taken over. ``listener``: a log the caller keeps,
    instead of ``--log``'s. ``rate_hz``: a device's control rate, for a device's side of the link:
    its receive budget (:mod:`protocol.transport.budget`) is the line's rate at ``--baudrate`` or
    the bus's bit rate (:data:`DEFAULT_BITRATE` where none is given) per tick. Nothing is left open
    when it fails."""
    from protocol.transport.can import CanTransport
    from protocol.transport.serial import SerialTransport

    if options.kind is None:
        raise TransportError("no link: --serial URL, or a CAN bus (-i INTERFACE -c CHANNEL, or --can)")
    transport: Transport
    if options.kind == "serial":
        assert options.serial is not None
        budget = None if rate_hz is None else ReceiveBudget.serial(options.baudrate, rate_hz)
        if port is None:
            transport = SerialTransport.open(
                url=options.serial, baudrate=options.baudrate, node_id=options.node_id, budget=budget
            )
            where = f"serial {options.serial}"
        else:
            transport = SerialTransport(port, options.node_id, budget=budget)
            where = f"serial {getattr(port, 'slave_path', None) or options.serial}"
    else:
        lock = None
        if bus is None:
            bus, where, lock = _open_bus(options)
        else:
            where = f"can {getattr(bus, 'channel_info', 'bus')}"
        bitrate = int(options.bus_given.get("bitrate") or DEFAULT_BITRATE)
        budget = None if rate_hz is None else ReceiveBudget.can(bitrate, rate_hz)
        transport = CanTransport(bus, options.node_id, budget=budget, port_lock=lock)
        transport.where_text = "CAN " + where.removeprefix("can ")
    try:
        if listener is not None:
            transport.attach(listener, own=False)
        elif options.log is not None:
            transport.attach(open_log(options.log))
    except BaseException:
        transport.close()
        raise
    return transport, where


def open_link_from(namespace: argparse.Namespace, **kwargs: Any) -> tuple[Transport, str]:
    """:func:`open_link` of :func:`link_options` of ``namespace``."""
    return open_link(link_options(namespace), **kwargs)


def _open_bus(options: LinkOptions) -> tuple[can.BusABC, str, int | None]:
    """The python-can bus of ``options``, through python-can's own :func:`can.cli.create_bus_from_namespace`
    (so its configuration is read as it reads it), the bus in words, and for an ``slcan`` adapter on
    a device path the descriptor holding its lock (:func:`~protocol.transport.serial.lock_port`: one
    host per adapter, as pyserial's ``exclusive`` gives one per serial port)."""
    given = options.bus_given
    wanted = {key: value for key, value in given.items() if key != "bus_kwargs"}
    wanted.update(given.get("bus_kwargs", {}))
    try:
        resolved: dict[str, Any] = dict(can.util.load_config(config=dict(wanted)))
    except can.CanInterfaceNotImplementedError as exc:
        if "interface" not in given and str(exc).endswith('"None"'):
            raise TransportError(
                "no CAN interface named: give -i/--interface, or set CAN_INTERFACE or a python-can "
                "configuration file (~/.canrc)"
            ) from None
        where = "-i/--interface" if "interface" in given else "CAN interface of python-can's configuration"
        raise TransportError(f"{where}: {exc}") from None
    except (ValueError, TypeError) as exc:  # a configuration python-can refuses (a bad port, state…)
        raise TransportError(f"CAN bus configuration: {exc}") from None
    interface, channel = resolved.get("interface"), resolved.get("channel")
    extra: dict[str, Any] = {}
    if interface != "virtual" and resolved.get("bitrate") is None and resolved.get("timing") is None:
        extra["bitrate"] = DEFAULT_BITRATE
    if interface == "slcan" and "sleep_after_open" not in resolved:
        extra["sleep_after_open"] = 0
    where = f"can {interface}:{channel}"
    lock = None
    port = channel.partition("@")[0] if isinstance(channel, str) else ""  # slcan: "PORT[@BAUD]"
    if interface == "slcan" and "://" not in port and os.path.exists(port):
        from protocol.transport.serial import lock_port

        lock = lock_port(port)
    try:
        return can.cli.create_bus_from_namespace(options.bus, **extra), where, lock
    except argparse.ArgumentError as exc:  # python-can wraps what the bus raised; say that
        if lock is not None:
            os.close(lock)
        cause = exc.__cause__ or exc
        raise TransportError(f"cannot open CAN bus {interface}:{channel}: {cause}") from None
    except BaseException:
        if lock is not None:
            os.close(lock)
        raise
