"""The C protocol (``c/protocol.h``) behind the Python reference's own interfaces.

The firmware's device side of the protocol is C99 (``firmware_sim/firmware/c/protocol.c``); the
CPython extension ``firmware_sim.firmware._protocol`` binds it. This module gives it the
interfaces of the reference implementation in :mod:`protocol`, so that one test or tool can drive
either and compare:

- :func:`cobs_encode`, :func:`cobs_decode`, :func:`encode_frame`, :func:`decode_frame` and
  :class:`NativeDeframer` — :mod:`protocol.framing`, raising its :class:`FramingError`;
- :func:`encode` and :func:`decode` — ``Message.encode()`` and :func:`protocol.messages.decode`,
  raising the reference's :class:`EncodeError` and :class:`DecodeError` with its words;
- :func:`to_frames` and :class:`NativeCanReassembler` — :mod:`protocol.can_mapping`;
- :class:`NativeDeviceEndpoint` — :class:`protocol.session.DeviceEndpoint`, the same constructor,
  callbacks and attributes, on the firmware's C endpoint (``proto_session``).

The firmware has no floats: its codec takes and gives wire counts (:func:`raw_fields`,
:func:`from_raw`), and the conversion to physical units happens here, as :mod:`protocol.fixed` does it.

:data:`AVAILABLE` says whether the extension is built (``setup.py build_ext``; it is optional, and
skipped with ``ARMSIM_NO_EXTENSIONS=1``). Without it every entry point raises
:class:`~firmware_sim.errors.SimConfigError`.
"""

from __future__ import annotations

import enum
import math
import os
from collections import deque
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any, cast

from firmware_sim.errors import SimConfigError
from protocol.errors import DecodeError, EncodeError, FramingError, UnknownMessageError
from protocol.fixed import INT_RANGES, Fixed, Kind, wire_kind
from protocol.framing import Frame
from protocol.limits import Limits
from protocol.messages import (
    ANGLE,
    MAX_JOINTS,
    REGISTRY,
    DeviceState,
    FaultCode,
    FaultFlags,
    JointInfo,
    Message,
    Setpoint,
)
from protocol.session import DeviceConfig, DeviceEvent, Validator, announced_joints, event_text
from protocol.transport.base import Transport

__all__ = [
    "AVAILABLE", "STATUS_NAMES", "STATUS_TEXT", "NativeCanReassembler", "NativeDeframer",
    "NativeDeviceEndpoint", "RawMessage",
    "cobs_decode", "cobs_encode", "crc16", "decode", "decode_frame", "decode_raw", "encode", "encode_frame",
    "from_raw", "raw_fields", "to_frames",
]  # fmt: skip


def _load() -> ModuleType | None:
    if os.environ.get("ARMSIM_NO_EXTENSIONS", "") not in ("", "0"):
        return None
    try:
        from firmware_sim.firmware import _protocol
    except ImportError:
        return None
    return _protocol


_C = _load()
AVAILABLE = _C is not None

STATUS_NAMES: dict[int, str] = {} if _C is None else {v: k for k, v in _C.STATUS.items()}
"""The C status codes by value: ``0 → "OK"``, ``5 → "CRC_MISMATCH"``, … (``proto_status``)."""

STATUS_TEXT: dict[str, str] = {
    "COBS_ZERO": "COBS data contains 0x00",
    "COBS_OVERRUN": "COBS block runs past the end of the frame",
    "FRAME_TOO_LONG": "frame is longer than any valid frame",
    "FRAME_TOO_SHORT": "frame is shorter than header and CRC",
    "CRC_MISMATCH": "CRC mismatch (damaged frame, or built from another schema)",
    "FRAME_OVERFLOW": "frame longer than any valid frame",
    "PAYLOAD_TOO_LONG": "payload exceeds the largest a frame carries",
    "NO_ROOM": "the output buffer is too small",
    "UNKNOWN_ID": "unknown message id",
    "BAD_LENGTH": "payload of a length no joint count gives",
    "BAD_ENUM": "a value its enum does not define",
    "BAD_FLAGS": "bits its flag set does not define",
    "OUT_OF_RANGE": "raw value outside the field's range",
    "NO_VALUE": "the reserved no-value code is not allowed here",
    "BAD_JOINTS": "per-joint fields need 1..4 values each, all of one length",
    "CAN_BAD_NODE": "node id outside 0..31",
    "CAN_JOINT_LENGTH": "joint setpoint frame of other than 8 bytes",
    "CAN_UNKNOWN_TYPE": "unknown CAN frame type",
    "CAN_LATCH_LENGTH": "setpoint latch of other than 8 bytes",
    "CAN_LATCH_MISMATCH": "latch does not match the joint records received",
    "CAN_SEGMENT_LENGTH": "segment of fewer than 2 or more than 8 bytes",
    "CAN_ABANDONED": "transfer abandoned by a new one",
    "CAN_OUT_OF_ORDER": "segment out of order",
    "CAN_SHORT_SEGMENT": "short segment before the last",
    "CAN_SEGMENT_SIZE": "no payload length takes that many segments",
    "CAN_PADDING": "padding after the payload is not zero",
    "CAN_TOO_MANY_SEGMENTS": "more than 8 segments",
    "BAD_CONFIG": "a configuration or limits the reference refuses",
    "BAD_FAULT": "a fault code that never latches",
}
"""What each refusal means, in the words of the reference's errors."""


def _c() -> ModuleType:
    if _C is None:
        raise SimConfigError(
            "the C protocol extension is not built (firmware_sim.firmware._protocol): run "
            "'python setup.py build_ext --inplace' with a C compiler, or use the Python reference"
        )
    return _C


def status_name(status: int) -> str:
    """The C name of a status code (``"CRC_MISMATCH"``)."""
    return STATUS_NAMES.get(status, f"status {status}")


def _framing_error(status: int) -> FramingError:
    name = status_name(status)
    return FramingError(f"{STATUS_TEXT.get(name, name)} [{name}]")


def crc16(data: bytes, seed: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data`` from ``seed``, computed by the C firmware."""
    return int(_c().crc16(data, seed))


def cobs_encode(data: bytes) -> bytes:
    """COBS as the firmware encodes it."""
    status, out = _c().cobs_encode(data)
    if status:
        raise _framing_error(status)
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """COBS as the firmware decodes it; raises :class:`FramingError` where the reference does."""
    status, out = _c().cobs_decode(data)
    if status:
        raise _framing_error(status)
    return bytes(out)


def encode_frame(msg_id: int, node_id: int, payload: bytes, seed: int) -> bytes:
    """One frame for the wire, delimiter included, as the firmware builds it."""
    status, out = _c().encode_frame(msg_id, node_id, payload, seed)
    if status:
        raise _framing_error(status)
    return bytes(out)


def decode_frame(wire: bytes, seed: int) -> Frame:
    """Check and unwrap one frame (without its delimiter); raises :class:`FramingError`."""
    status, raw = _c().decode_frame(wire, seed)
    if status or raw is None:
        raise _framing_error(status)
    return Frame(*raw)


class NativeDeframer:
    """:class:`protocol.framing.Deframer` on the firmware's C deframer: ``feed(bytes) -> frames``,
    the same counters, ``last_error`` a :class:`FramingError` naming the C status, and
    ``last_status`` that status's name (``"OK"`` before any bad frame)."""

    def __init__(self, seed: int) -> None:
        self._d = _c().Deframer(seed)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        return [Frame(*raw) for raw in self._d.feed(bytes(data))]

    @property
    def frames(self) -> int:
        return int(self._d.frames)

    @property
    def bad_frames(self) -> int:
        return int(self._d.bad_frames)

    @property
    def dropped_bytes(self) -> int:
        return int(self._d.dropped_bytes)

    @property
    def last_status(self) -> str:
        return status_name(self._d.last_error)

    @property
    def last_error(self) -> FramingError | None:
        status = int(self._d.last_error)
        return None if status == 0 else _framing_error(status)


# --- the codec ---------------------------------------------------------------------------------------

RawMessage = tuple[tuple[int, ...], tuple[tuple[int, ...], ...]]
"""A message as the firmware's codec sees it: its header's raw values, and one column of raw values
per joint field (empty for a message without joints)."""


def _items(cls: type[Message]) -> list[tuple[str, Kind]]:
    return list(cls.HEADER.items) + (list(cls.JOINTS.items) if cls.JOINTS is not None else [])


def _raw(owner: str, name: str, kind: Kind, value: Any) -> int:
    """One value as the wire carries it: a physical one saturated (Fixed.encode), any other an int."""
    if isinstance(kind, Fixed):
        return kind.encode(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise EncodeError(f"{owner}.{name}: {value!r} is not an integer")
    lo, hi = INT_RANGES[wire_kind(kind).code]
    if not lo <= value <= hi:
        raise EncodeError(f"{owner}.{name}: {value!r} is not an integer in [{lo}, {hi}]")
    return int(value)


def raw_fields(message: Message) -> RawMessage:
    """The raw wire counts of ``message``'s fields (physical values saturated, NaN to "no value");
    raises :class:`EncodeError` where the reference does before its layout checks."""
    cls, owner = type(message), type(message).__name__
    header = tuple(_raw(owner, name, kind, getattr(message, name)) for name, kind in cls.HEADER.items)
    if cls.JOINTS is None:
        return header, ()
    columns = [getattr(message, name) for name, _ in cls.JOINTS.items]
    if not all(isinstance(c, Sequence) for c in columns):
        raise EncodeError(f"{owner}: per-joint fields must be sequences")
    if len({len(c) for c in columns}) != 1 or not 1 <= len(columns[0]) <= MAX_JOINTS:
        return header, tuple(() for _ in columns)  # the C refuses the joint count (BAD_JOINTS)
    return header, tuple(
        tuple(_raw(owner, name, kind, v) for v in column)
        for (name, kind), column in zip(cls.JOINTS.items, columns, strict=True)
    )


def _value(kind: Kind, raw: int) -> Any:
    """A raw count as the reference's decoder gives it (codec.py: _decode_expr)."""
    if isinstance(kind, Fixed):
        return math.nan if kind.nullable and raw == kind.sentinel else raw / kind.factor
    if isinstance(kind, type) and issubclass(kind, enum.Enum):
        return kind(raw)
    return raw


def from_raw(msg_id: int, raw: RawMessage) -> Message:
    """The message of raw wire counts, its physical values converted as the reference converts them.
    Raises KeyError for an unknown id."""
    cls = REGISTRY[msg_id]
    header, columns = raw
    values = [_value(kind, r) for (_, kind), r in zip(cls.HEADER.items, header, strict=True)]
    if cls.JOINTS is not None:
        values += [
            tuple(_value(kind, r) for r in column)
            for (_, kind), column in zip(cls.JOINTS.items, columns, strict=True)
        ]
    return cls(*values)


def encode(message: Message) -> bytes:
    """``message.encode()`` by the firmware's encoder; raises :class:`EncodeError` where the
    reference does."""
    status, payload = _c().encode(message.ID, *raw_fields(message))
    if status:
        name = status_name(status)
        raise EncodeError(f"{type(message).__name__}: {STATUS_TEXT.get(name, name)} [{name}]")
    return bytes(payload)


def _sizes(cls: type[Message]) -> str:
    if cls.JOINTS is None:
        return f"{cls.HEADER.size}"
    return f"{cls.HEADER.size} + n×{cls.JOINTS.size}, n = 1..{MAX_JOINTS}"


def _refusal(
    cls: type[Message], status: str, field: int, joint: int, raw: RawMessage, size: int
) -> DecodeError:
    """The reference's DecodeError for what the C refused, in its words (codec.py)."""
    owner = cls.__name__
    if status == "BAD_LENGTH":
        return DecodeError(f"{owner}: payload of {size} bytes, expected {_sizes(cls)}")
    name, kind = _items(cls)[field]
    header, columns = raw
    value = header[field] if field < len(header) else columns[field - len(header)][joint]
    label = f"{owner}.{name}"
    if status == "OUT_OF_RANGE" and isinstance(kind, Fixed):
        lo, hi = kind.raw_range
        return DecodeError(f"{label}: raw value {value} outside [{lo}, {hi}]")
    if status == "NO_VALUE":
        return DecodeError(f"{label}: the reserved no-value code is not allowed here")
    if status == "BAD_ENUM" and isinstance(kind, type):
        return DecodeError(f"{label}: {value} is not a {kind.__name__}")
    if status == "BAD_FLAGS":
        return DecodeError(f"{label}: reserved bits set in {value:#x}")
    return DecodeError(f"{label}: {STATUS_TEXT.get(status, status)} [{status}]")


def decode_raw(msg_id: int, payload: bytes) -> RawMessage:
    """The raw counts of a payload by the firmware's decoder; raises :class:`UnknownMessageError` or
    :class:`DecodeError` with the reference's message where the reference raises."""
    status, field, joint, raw = _c().decode(msg_id, payload)
    if status == 0:
        return cast(RawMessage, raw)
    name = status_name(status)
    if name == "UNKNOWN_ID":
        raise UnknownMessageError(f"unknown message id 0x{msg_id:02x}")
    raise _refusal(REGISTRY[msg_id], name, field, joint, raw, len(payload))


def decode(msg_id: int, payload: bytes) -> Message:
    """:func:`protocol.messages.decode` by the firmware's decoder: the same message, or the same
    error with the same words."""
    return from_raw(msg_id, decode_raw(msg_id, payload))


# --- CAN ---------------------------------------------------------------------------------------------


def to_frames(message: Message, node_id: int, seed: int, tag: int = 0) -> list[tuple[int, bytes]]:
    """:func:`protocol.can_mapping.to_frames` by the firmware: the (arbitration id, data) frames that
    carry ``message``; raises :class:`EncodeError` where the reference does."""
    if not 0 <= node_id <= 0xFF:
        raise EncodeError(f"node id {node_id} outside 0..31")
    status, frames = _c().to_frames(message.ID, *raw_fields(message), node_id, seed, tag & 3)
    if status:
        name = status_name(status)
        raise EncodeError(f"{type(message).__name__}: {STATUS_TEXT.get(name, name)} [{name}]")
    return [(arb, bytes(data)) for arb, data in frames]


class NativeCanReassembler:
    """:class:`protocol.can_mapping.CanReassembler` on the firmware's C reassembler:
    ``feed(arbitration_id, data) -> (node_id, message) | None``, the same counters, ``last_error`` a
    :class:`DecodeError` naming the C status and ``last_status`` that status's name."""

    def __init__(self, seed: int) -> None:
        self._r = _c().CanReassembler(seed)

    def feed(self, arbitration_id: int, data: bytes | bytearray | memoryview) -> tuple[int, Message] | None:
        done = self._r.feed(arbitration_id, bytes(data))
        if done is None:
            return None
        node, msg_id, raw = done
        return node, from_raw(msg_id, raw)

    @property
    def messages(self) -> int:
        return int(self._r.messages)

    @property
    def bad_frames(self) -> int:
        return int(self._r.bad_frames)

    @property
    def bad_setpoints(self) -> int:
        return int(self._r.bad_setpoints)

    @property
    def last_status(self) -> str:
        return status_name(self._r.last_error)

    @property
    def last_error(self) -> DecodeError | None:
        status = int(self._r.last_error)
        if status == 0:
            return None
        name = status_name(status)
        return DecodeError(f"{STATUS_TEXT.get(name, name)} [{name}]")


# --- the session endpoint ----------------------------------------------------------------------------


class _SessionView:
    """The read-only attributes of :class:`protocol.session.DeviceEndpoint`, on a C session
    (``self._s``: a ``Session`` or a ``Device`` of the extension, which have the same getters)."""

    _s: Any

    def latch(self, code: FaultCode, detail: int = 0) -> None:
        """Latch a fault; raises ValueError for a code that never latches."""
        if self._s.latch(int(code), detail & 0xFFFF):
            raise ValueError(f"{code!r} is not a latched fault")

    def peek(self) -> Setpoint | None:
        fifo = self._s.fifo
        return _setpoint(fifo[0]) if fifo else None

    @property
    def fifo(self) -> list[Setpoint]:
        return [_setpoint(raw) for raw in self._s.fifo]

    @property
    def state(self) -> DeviceState:
        return DeviceState(self._s.state)

    @property
    def faults(self) -> FaultFlags:
        return FaultFlags(self._s.faults)

    @property
    def session(self) -> int | None:
        session = self._s.session
        return None if session is None else int(session)

    @property
    def tick(self) -> int:
        return int(self._s.tick)

    @property
    def watchdog_deadline(self) -> int | None:
        deadline = self._s.watchdog_deadline
        return None if deadline is None else int(deadline)

    @property
    def expected_seq(self) -> int:
        return int(self._s.expected_seq)

    @property
    def credit_limit(self) -> int:
        return int(self._s.credit_limit)

    @property
    def applied(self) -> int:
        return int(self._s.applied)

    @property
    def retired(self) -> int:
        return int(self._s.retired)

    @property
    def rejected(self) -> int:
        return int(self._s.rejected)

    @property
    def taken(self) -> int:
        return int(self._s.taken)

    @property
    def streams_ended(self) -> int:
        return int(self._s.streams_ended)

    @property
    def streams_ran_dry(self) -> int:
        return int(self._s.streams_ran_dry)


class NativeDeviceEndpoint(_SessionView):
    """:class:`protocol.session.DeviceEndpoint` on the firmware's C endpoint: the same constructor
    and callbacks, :meth:`service` and :meth:`take_due` each tick, the same attributes (read-only).

    What it receives is handed to the C as raw counts and what the C sends is converted back, as
    the wire does. The differences: ``events`` stays empty (the firmware keeps no text log), the
    counters wrap at 2³² and the ticks are taken mod 2³²; a ``validate`` that answers a code that
    never latches gets the Reject sent and then ValueError (the reference raises it before it
    handles the rest of the tick's messages; the C goes on with them). Raises ValueError for a
    ``joint_info`` of another joint count, or a FIFO deeper than the C's ``PROTO_SESSION_FIFO``.
    """

    def __init__(
        self,
        transport: Transport,
        config: DeviceConfig,
        validate: Validator | None = None,
        on_accept: Callable[[Setpoint], None] | None = None,
        on_clear: Callable[[], None] | None = None,
        *,
        joint_info: JointInfo | None = None,
        on_end: Callable[[Setpoint], None] | None = None,
        reference: Callable[[], Sequence[float]] | None = None,
    ) -> None:
        c = _c()
        self.transport = transport
        self.config = config
        joint_info = announced_joints(config, joint_info)
        if config.fifo_depth > c.SESSION_FIFO:
            raise ValueError(f"fifo_depth {config.fifo_depth} is beyond the C endpoint's {c.SESSION_FIFO}")
        self.joint_info = joint_info
        self.limits = Limits.from_joint_info(joint_info)
        self.validate, self.on_accept, self.on_clear = validate, on_accept, on_clear
        self.on_end, self.reference = on_end, reference
        self.events: deque[str] = deque(maxlen=256)
        cfg = config
        self._s = c.Session(
            (cfg.node_id, cfg.joint_count, cfg.fifo_depth, cfg.control_rate_hz, cfg.watchdog_ticks,
             cfg.host_timeout_ticks, cfg.heartbeat_ticks),
            raw_fields(joint_info),
            self._send,
            on_accept=None if on_accept is None else lambda raw: on_accept(_setpoint(raw)),
            on_clear=on_clear,
            on_end=None if on_end is None else lambda raw: on_end(_setpoint(raw)),
            reference=None if reference is None else lambda: tuple(ANGLE.encode(x) for x in reference()),
            validate=None if validate is None else lambda raw: _code(validate(_setpoint(raw))),
        )  # fmt: skip

    def _send(self, msg_id: int, raw: RawMessage) -> None:
        self.transport.send(from_raw(msg_id, raw))

    def _checked(self) -> None:
        if self._s.last_error == STATUS["BAD_FAULT"]:
            raise ValueError("validate answered a fault code that never latches")

    def service(self, tick: int) -> None:
        """Handle everything received, run the watchdogs, send a heartbeat (and with it an ack)
        when due, and an ack if setpoints arrived or were applied since the last."""
        received = [(m.ID, raw_fields(m)) for m in self.transport.poll()]
        self._s.service(tick & 0xFFFFFFFF, received)
        self._checked()

    def take_due(self, tick: int) -> list[Setpoint]:
        """Pop the setpoints due at ``tick``, in order (see DeviceEndpoint.take_due)."""
        return [_setpoint(raw) for raw in self._s.take_due(tick & 0xFFFFFFFF)]


STATUS: dict[str, int] = {name: value for value, name in STATUS_NAMES.items()}


def _setpoint(raw: RawMessage) -> Setpoint:
    message = from_raw(Setpoint.ID, raw)
    assert isinstance(message, Setpoint)
    return message


def _code(reason: FaultCode | None) -> int:
    return 0 if reason is None else int(reason)


# --- the whole device ----------------------------------------------------------------------------


class NativeDevice(_SessionView):
    """The firmware's C device (``c/device.h``) on the device side of ``transport``: the control ISR
    on the given C ``controller`` and ``reference`` (``_control`` objects, primed and started by the
    caller), the session endpoint, the receive budget, the framing or the CAN mapping, and Telemetry.
    The rig's Python model of the same (its firmware with :class:`protocol.session.DeviceEndpoint`
    and the transport's own framing) gives the same bytes on the wire every tick.

    Per tick: :meth:`isr` (the duties), :meth:`analyzer` for each reading of the tick, then
    :meth:`main_loop` (reads the link once, services the session, sends). It has the read-only
    attributes of a :class:`~protocol.session.DeviceEndpoint`, ``events`` too: the firmware keeps
    its events as codes, read after each main loop and written in the reference's words
    (:func:`~protocol.session.event_text`). Raises SimConfigError where the extension is not built,
    ValueError for a
    configuration the C refuses, TypeError for a transport it cannot frame for (not serial or CAN).
    """

    def __init__(
        self,
        transport: Transport,
        config: DeviceConfig,
        controller: Any,
        reference: Any,
        *,
        joint_info: JointInfo,
        telemetry_ticks: int,
        adc_range_counts: int,
        adc_shift: int,
    ) -> None:
        from protocol.transport.can import CanTransport
        from protocol.transport.serial import SerialTransport

        c = _c()
        if not isinstance(transport, SerialTransport | CanTransport):
            raise TypeError(f"the C device frames for serial and CAN links, not {type(transport).__name__}")
        self.transport = transport
        self.config = config
        self.joint_info = joint_info = announced_joints(config, joint_info)
        self.limits = Limits.from_joint_info(joint_info)
        self.events: deque[str] = deque(maxlen=256)
        budget = transport.budget
        if isinstance(transport, SerialTransport):
            kind, per_tick, capacity = c.LINK_SERIAL, c.RX_CAPACITY, c.RX_CAPACITY
            if budget is not None:
                per_tick, capacity = budget.per_tick, budget.capacity
            self._serial: SerialTransport | None = transport
            self._can: CanTransport | None = None
        else:
            kind, per_tick = c.LINK_CAN, c.RX_CAN if budget is None else budget.per_tick
            capacity = per_tick
            self._serial, self._can = None, transport
        # a bus that counts what its receive buffer dropped (the simulator's SLCAN adapter does)
        bus = None if self._can is None else self._can.bus
        self._counting: Any = bus if hasattr(bus, "rx_dropped") else None
        self.per_tick = per_tick
        cfg = config
        self._s = c.Device(
            controller,
            reference,
            (cfg.node_id, cfg.joint_count, cfg.fifo_depth, cfg.control_rate_hz, cfg.watchdog_ticks,
             cfg.host_timeout_ticks, cfg.heartbeat_ticks),
            raw_fields(joint_info),
            (kind, transport.node_id, transport.seed, per_tick, capacity, telemetry_ticks, adc_range_counts,
             adc_shift),
        )  # fmt: skip
        self.isr = self._s.isr
        """``isr(encoder_counts)`` → the duties (Q15) of the next tick."""

    @property
    def enabled(self) -> bool:
        """The drive's outputs are on (the brakes released)."""
        return bool(self._s.enabled)

    @property
    def rx_dropped(self) -> int:
        """Units the receive path dropped: the serial ring's bytes, or the CAN bus's own count."""
        if self._can is not None:
            return 0 if self._counting is None else int(self._counting.rx_dropped)
        return int(self._s.rx_dropped)

    def analyzer(self, power: int, energy: int, power_range: int, flags: int) -> None:
        """A reading of this tick, in wire counts: sent as AnalyzerReading at :meth:`main_loop`."""
        self._s.analyzer(power, energy, power_range, flags)

    def main_loop(self, adc_counts: Sequence[int] | None) -> None:
        """The tick's main loop: one look at the link, the session, Telemetry (``adc_counts``: the
        current ADC's reading, needed on a Telemetry tick), then what the device sends goes out, a
        write (or a CAN frame) each, as the Python transports send them."""
        serial = self._serial
        if serial is not None:
            data = serial.read_waiting()
            if data:
                self._s.receive(data)
                if serial.listener is not None:
                    serial.log_received(data)
            frames = self._s.main_loop(adc_counts)
            if self._s.pending_events:
                self._take_events()
            if frames:
                serial.write_frames(frames)
            return
        bus = self._can
        assert bus is not None
        s = self._s
        for frame in bus.read_frames(self.per_tick):
            other = frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame
            s.receive_can(frame.arbitration_id, frame.data, other)
        frames = (
            s.main_loop(adc_counts, self._counting.rx_dropped) if self._counting else s.main_loop(adc_counts)
        )
        if s.pending_events:
            self._take_events()
        if frames:
            bus.send_frames(frames)

    def _take_events(self) -> None:
        """The firmware's events in the words of the reference's log (:func:`event_text`)."""
        for tick, kind, a, b in self._s.events():
            self.events.append(event_text(DeviceEvent(kind), tick, a, b))

    def latch(self, code: FaultCode, detail: int = 0) -> None:
        """Latch a fault; raises ValueError for a code that never latches."""
        super().latch(code, detail)
        self._take_events()

    def convert(self, kind: int, value: int) -> int:
        """Telemetry's wire counts of a Q28 angle (``kind`` 0), a Q16 velocity (1) or an ADC count (2)."""
        return int(self._s.convert(kind, value))

    @property
    def tx_dropped(self) -> int:
        """Messages the transmit buffer had no room for (its sizes make it never happen)."""
        return int(self._s.tx_dropped)
