"""Every message of the protocol, defined once: id, fields, wire layout, units and scales.

Each message is a frozen, slotted dataclass with an ``ID``, a ``HEADER`` layout (scalar fields) and,
for per-joint messages, a ``JOINTS`` layout repeated once per joint (1 to :data:`MAX_JOINTS`); the
``struct`` formats, the DBC file, the tables of docs/PROTOCOL.md and the schema fingerprint are all
derived from these layouts. All multi-byte fields are little-endian.

The registry (:data:`REGISTRY`, filled by :func:`register`) raises on a duplicate id or name.
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass, fields
from typing import Any, ClassVar, TypeVar

from protocol.codec import build_codec, wire_kind
from protocol.errors import UnknownMessageError
from protocol.fixed import _LIMITS, FieldKind, Fixed, Int

__all__ = [
    "HANDSHAKE_IDS",
    "MAX_JOINTS",
    "PROTOCOL_VERSION",
    "REGISTRY",
    "SCHEMA_FINGERPRINT",
    "STATE_TEXT",
    "STREAM_FENCE",
    "Ack",
    "AckFlags",
    "AnalyzerFlags",
    "AnalyzerReading",
    "Command",
    "CommandCode",
    "CommandResult",
    "CommandStatus",
    "DeviceInfo",
    "DeviceState",
    "FaultCode",
    "FaultReport",
    "Heartbeat",
    "Hello",
    "HostHeartbeat",
    "Layout",
    "Message",
    "Reject",
    "Setpoint",
    "Telemetry",
    "decode",
    "register",
    "schema_text",
]  # fmt: skip

PROTOCOL_VERSION = 1
MAX_JOINTS = 4

# --- units and scales, chosen for this arm's ranges --------------------------------------------------
# Angle: 1 µrad (5.7e-5°, far below the 0.01° needed); int32 spans ±2147 rad.
ANGLE = Fixed("i", 1e-6, "rad")
# Joint velocity: 1 mrad/s; int16 spans ±32.767 rad/s (the limit is 2.1 rad/s).
VELOCITY = Fixed("h", 1e-3, "rad/s")
# Joint torque: 10 µN·m; int16 spans ±0.32767 N·m (holding torques peak at 0.0318 N·m: 0.03% steps).
TORQUE = Fixed("h", 1e-5, "N·m")
# Motor current: 0.1 mA; int16 spans ±3.2767 A.
CURRENT = Fixed("h", 1e-4, "A")
# Power: 1 µW; int32 spans ±2147 W. Energy: 1 µJ; int64.
POWER = Fixed("i", 1e-6, "W", nullable=True)
ENERGY = Fixed("q", 1e-6, "J", nullable=True)
POWER_RANGE = Fixed("I", 1e-6, "W")

U8, U16, U32 = Int("B"), Int("H"), Int("I")
TICK = Int("I", "tick")
SEQ = Int("H")


class DeviceState(enum.IntEnum):
    """The device's state machine (docs/PROTOCOL.md, "States")."""

    DISABLED = 0  # outputs off
    HOLDING = 1  # enabled: decelerates to and holds its last position against gravity
    STREAMING = 2  # applying setpoints from the FIFO
    FAULT = 3  # a fault is latched: decelerated and holding, setpoints refused until ClearFault


STATE_TEXT: dict[DeviceState, str] = {
    DeviceState.DISABLED: "outputs off; the arm is not held",
    DeviceState.HOLDING: "enabled: decelerates to and holds its last position, gravity compensated",
    DeviceState.STREAMING: "applying setpoints from the FIFO at their target ticks",
    DeviceState.FAULT: "a fault is latched: decelerated and holding; setpoints refused until CLEAR_FAULT",
}


class CommandCode(enum.IntEnum):
    ENABLE = 1  # DISABLED → HOLDING (refused while a fault is latched)
    DISABLE = 2  # any → DISABLED; drops the FIFO
    CLEAR_FAULT = 3  # FAULT → HOLDING; clears every latched fault
    STOP = 4  # STREAMING → HOLDING: end the stream, drop the FIFO, decelerate and hold (no fault)


class CommandStatus(enum.IntEnum):
    OK = 0
    REFUSED = 1  # not allowed in the current state (e.g. Enable while a fault is latched)


class FaultCode(enum.IntEnum):
    """Device faults. Latched faults hold the arm and refuse setpoints until ClearFault."""

    NONE = 0
    WATCHDOG = 1  # setpoints stopped while streaming
    HOST_LOST = 2  # no heartbeat from the host within its timeout
    FIFO_OVERFLOW = 3  # the host sent beyond its credit
    POSITION_LIMIT = 4  # a setpoint beyond the joint limits
    VELOCITY_LIMIT = 5  # a setpoint beyond the velocity limit
    BAD_SETPOINT = 6  # malformed: wrong joint count
    OVERCURRENT = 7
    SUPPLY = 8  # supply voltage out of range
    FOLLOWING_ERROR = 9  # tracking error beyond its window
    NOT_ENABLED = 10  # (reject reason only, never latched) a setpoint while disabled


FAULT_TEXT: dict[FaultCode, str] = {
    FaultCode.NONE: "no fault",
    FaultCode.WATCHDOG: "setpoint stream stopped: watchdog expired, decelerated and holding",
    FaultCode.HOST_LOST: "host heartbeat lost",
    FaultCode.FIFO_OVERFLOW: "setpoint FIFO overflow: host exceeded its credit",
    FaultCode.POSITION_LIMIT: "setpoint beyond a joint position limit",
    FaultCode.VELOCITY_LIMIT: "setpoint beyond the joint velocity limit",
    FaultCode.BAD_SETPOINT: "malformed setpoint",
    FaultCode.OVERCURRENT: "motor current limit exceeded",
    FaultCode.SUPPLY: "supply voltage out of range",
    FaultCode.FOLLOWING_ERROR: "tracking error beyond the following-error window",
    FaultCode.NOT_ENABLED: "setpoint refused: the device is not enabled",
}


class AckFlags(enum.IntFlag):
    NONE = 0
    GAP = 1  # a setpoint arrived ahead of the expected sequence number and was dropped
    DUPLICATE = 2  # a setpoint arrived again and was ignored


class AnalyzerFlags(enum.IntFlag):
    NONE = 0
    OVER_RANGE = 1  # the input exceeded the range during the interval (the WT3000's -OL-)
    AUTO_RANGE = 2  # the analyzer is auto-ranging


@dataclass(frozen=True, slots=True)
class Layout:
    """An ordered list of (field name, kind): one ``struct`` record."""

    items: tuple[tuple[str, FieldKind | type[enum.IntEnum] | type[enum.IntFlag]], ...]

    @classmethod
    def of(cls, *items: tuple[str, Any]) -> Layout:
        return cls(tuple(items))

    @property
    def format(self) -> str:
        return "<" + "".join(wire_kind(k).code for _, k in self.items)

    @property
    def size(self) -> int:
        return struct.calcsize(self.format)

    def raw_max(self, name: str) -> int:
        """The largest raw integer the field ``name`` carries on the wire."""
        return _LIMITS[wire_kind(dict(self.items)[name]).code][1]


M = TypeVar("M", bound="Message")


class Message:
    """Base of every message. Subclasses are frozen slotted dataclasses registered by id."""

    __slots__ = ()
    ID: ClassVar[int]
    HEADER: ClassVar[Layout]
    JOINTS: ClassVar[Layout | None] = None
    DIRECTION: ClassVar[str]  # "host→device", "device→host" or "both"

    def encode(self) -> bytes:
        """The payload bytes (without framing). Physical fields saturate; raises EncodeError."""
        raise NotImplementedError  # replaced per class by register()

    @classmethod
    def decode(cls: type[M], payload: bytes) -> M:
        """Parse a payload; raises :class:`DecodeError` on a wrong length or an invalid value."""
        raise NotImplementedError  # replaced per class by register()


REGISTRY: dict[int, type[Message]] = {}

STREAM_FENCE = 0x400
"""How far STOP, DISABLE and CLEAR_FAULT move the device's expected setpoint sequence number on
(more than any window a host can have in flight), so that setpoints of the ended stream still in
flight fall behind it and are ignored."""


def register(cls: type[M]) -> type[M]:
    """Class decorator: add a message to :data:`REGISTRY`; raises on a duplicate id or name."""
    if not 0 <= cls.ID <= 0x3F:
        raise ValueError(f"{cls.__name__}: id 0x{cls.ID:02x} outside 0x00..0x3f")
    if cls.ID in REGISTRY:
        raise ValueError(
            f"duplicate message id 0x{cls.ID:02x}: {cls.__name__} and {REGISTRY[cls.ID].__name__}"
        )
    if any(other.__name__ == cls.__name__ for other in REGISTRY.values()):
        raise ValueError(f"duplicate message name {cls.__name__}")
    names = [f.name for f in fields(cls)]  # type: ignore[arg-type]
    layout = [n for n, _ in cls.HEADER.items] + ([n for n, _ in cls.JOINTS.items] if cls.JOINTS else [])
    if names != layout:
        raise ValueError(f"{cls.__name__}: dataclass fields {names} differ from the layout {layout}")
    encode, decode = build_codec(cls, cls.HEADER, cls.JOINTS, MAX_JOINTS)
    cls.encode = encode  # type: ignore[method-assign]
    cls.decode = classmethod(decode)  # type: ignore[method-assign, assignment]
    REGISTRY[cls.ID] = cls
    return cls


def decode(msg_id: int, payload: bytes) -> Message:
    """Decode a payload by message id; raises :class:`UnknownMessageError` or :class:`DecodeError`."""
    try:
        cls = REGISTRY[msg_id]
    except KeyError:
        raise UnknownMessageError(f"unknown message id 0x{msg_id:02x}") from None
    return cls.decode(payload)


# --- the messages ------------------------------------------------------------------------------------


@register
@dataclass(frozen=True, slots=True)
class Hello(Message):
    """Host → device, opens a session. The device answers with :class:`DeviceInfo`."""

    ID: ClassVar[int] = 0x01
    DIRECTION: ClassVar[str] = "host→device"
    # <B I H   protocol_version, schema_fingerprint, session (chosen by the host; a repeated Hello of
    #          the current session is answered again without resetting it)
    HEADER: ClassVar[Layout] = Layout.of(
        ("protocol_version", U8), ("schema_fingerprint", U32), ("session", U16)
    )
    protocol_version: int
    schema_fingerprint: int
    session: int


@register
@dataclass(frozen=True, slots=True)
class DeviceInfo(Message):
    """Device → host, the answer to :class:`Hello`: who the device is, the session's parameters and
    its state, including faults latched before this session (bit k = FaultCode k)."""

    ID: ClassVar[int] = 0x02
    DIRECTION: ClassVar[str] = "device→host"
    # <B I H B H H B H H B H   version, fingerprint, session (echoed), node, FIFO depth, control rate,
    #                          joints, watchdog timeout, host timeout, state, fault bits
    HEADER: ClassVar[Layout] = Layout.of(
        ("protocol_version", U8),
        ("schema_fingerprint", U32),
        ("session", U16),
        ("node_id", U8),
        ("fifo_depth", U16),
        ("control_rate_hz", U16),
        ("joint_count", U8),
        ("watchdog_ticks", Int("H", "tick")),
        ("host_timeout_ticks", Int("H", "tick")),
        ("state", DeviceState),
        ("faults", U16),
    )
    protocol_version: int
    schema_fingerprint: int
    session: int
    node_id: int
    fifo_depth: int
    control_rate_hz: int
    joint_count: int
    watchdog_ticks: int
    host_timeout_ticks: int
    state: DeviceState
    faults: int


HANDSHAKE_IDS = frozenset({Hello.ID, DeviceInfo.ID})
"""Hello and DeviceInfo: their layouts never change within a protocol version, and their serial CRC
uses the standard seed, so that peers built from different schemas can still tell each other so."""


@register
@dataclass(frozen=True, slots=True)
class Command(Message):
    """Host → device: enable, disable, clear a latched fault or stop. Answered by :class:`CommandResult`.

    ``seq`` numbers commands mod 256 within a session: the device executes a command only if its
    ``seq`` is newer than the last one it executed, and answers a repeat (a retry, or a duplicate
    the link delivered late) with the stored result, so no command ever runs twice.
    """

    ID: ClassVar[int] = 0x03
    DIRECTION: ClassVar[str] = "host→device"
    # <B B   command code, command seq
    HEADER: ClassVar[Layout] = Layout.of(("code", CommandCode), ("seq", U8))
    code: CommandCode
    seq: int


@register
@dataclass(frozen=True, slots=True)
class CommandResult(Message):
    """Device → host: the outcome of a :class:`Command`, the state it left, and the setpoint
    sequence number the device expects next (after STOP, DISABLE and CLEAR_FAULT it has moved on by
    the stream fence of §7, so that setpoints still in flight from the ended stream are recognised
    as stale)."""

    ID: ClassVar[int] = 0x04
    DIRECTION: ClassVar[str] = "device→host"
    # <B B B B H   command code, command seq, status, device state, next setpoint seq
    HEADER: ClassVar[Layout] = Layout.of(
        ("code", CommandCode),
        ("seq", U8),
        ("status", CommandStatus),
        ("state", DeviceState),
        ("next_seq", SEQ),
    )
    code: CommandCode
    seq: int
    status: CommandStatus
    state: DeviceState
    next_seq: int


@register
@dataclass(frozen=True, slots=True)
class Setpoint(Message):
    """Host → device: where every joint must be at ``target_tick``, with feed-forwards.

    Per joint: position (1 µrad), velocity feed-forward (1 mrad/s), torque feed-forward (10 µN·m).
    Over CAN a setpoint travels as one frame per joint plus a latch frame (docs/PROTOCOL.md).
    """

    ID: ClassVar[int] = 0x10
    DIRECTION: ClassVar[str] = "host→device"
    # <H I   seq, target_tick       then per joint: <i h h   position, velocity, torque
    HEADER: ClassVar[Layout] = Layout.of(("seq", SEQ), ("target_tick", TICK))
    JOINTS: ClassVar[Layout | None] = Layout.of(
        ("position", ANGLE), ("velocity", VELOCITY), ("torque", TORQUE)
    )
    seq: int
    target_tick: int
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    torque: tuple[float, ...]


@register
@dataclass(frozen=True, slots=True)
class Ack(Message):
    """Device → host: flow control and delivery state, sent for every setpoint received.

    ``next_seq``: every setpoint before it has been accepted, in order. ``credit_limit``: the host may
    send sequence numbers up to, not including, this one (applied count + FIFO depth, mod 2¹⁶; it
    never decreases, so a stale ack is harmless). ``last_applied``: the last setpoint the control
    loop has taken from the FIFO (meaningful once ``applied`` is non-zero).
    """

    ID: ClassVar[int] = 0x11
    DIRECTION: ClassVar[str] = "device→host"
    # <H H H B B   next_seq, credit_limit, last_applied, free slots, flags
    HEADER: ClassVar[Layout] = Layout.of(
        ("next_seq", SEQ), ("credit_limit", SEQ), ("last_applied", SEQ), ("free", U8), ("flags", AckFlags)
    )
    next_seq: int
    credit_limit: int
    last_applied: int
    free: int
    flags: AckFlags


@register
@dataclass(frozen=True, slots=True)
class Reject(Message):
    """Device → host: a setpoint refused with a reason (it is never applied, and a fault latches)."""

    ID: ClassVar[int] = 0x12
    DIRECTION: ClassVar[str] = "device→host"
    # <H B   seq, reason
    HEADER: ClassVar[Layout] = Layout.of(("seq", SEQ), ("reason", FaultCode))
    seq: int
    reason: FaultCode


@register
@dataclass(frozen=True, slots=True)
class Heartbeat(Message):
    """Device → host every heartbeat period: tick, state and latched faults (bit k = FaultCode k)."""

    ID: ClassVar[int] = 0x13
    DIRECTION: ClassVar[str] = "device→host"
    # <I B H   tick, state, fault bits
    HEADER: ClassVar[Layout] = Layout.of(("tick", TICK), ("state", DeviceState), ("faults", U16))
    tick: int
    state: DeviceState
    faults: int


@register
@dataclass(frozen=True, slots=True)
class HostHeartbeat(Message):
    """Host → device every heartbeat period; its absence for ``host_timeout_ticks`` is HOST_LOST.

    A message of its own, not the device's Heartbeat with a role field: on CAN two nodes must never
    send the same identifier.
    """

    ID: ClassVar[int] = 0x17
    DIRECTION: ClassVar[str] = "host→device"
    # <I   count of heartbeats the host has sent
    HEADER: ClassVar[Layout] = Layout.of(("count", U32))
    count: int


@register
@dataclass(frozen=True, slots=True)
class FaultReport(Message):
    """Device → host: a fault was latched (or, with ``active`` false, cleared)."""

    ID: ClassVar[int] = 0x14
    DIRECTION: ClassVar[str] = "device→host"
    # <I B B H   tick, code, active, detail (e.g. the offending sequence number)
    HEADER: ClassVar[Layout] = Layout.of(("tick", TICK), ("code", FaultCode), ("active", U8), ("detail", U16))
    tick: int
    code: FaultCode
    active: int
    detail: int


@register
@dataclass(frozen=True, slots=True)
class Telemetry(Message):
    """Device → host at the telemetry rate: measured state and supply power.

    Per joint: position (1 µrad), velocity (1 mrad/s), motor current (0.1 mA).
    """

    ID: ClassVar[int] = 0x15
    DIRECTION: ClassVar[str] = "device→host"
    # <I i   tick, supply_power        then per joint: <i h h   position, velocity, current
    HEADER: ClassVar[Layout] = Layout.of(("tick", TICK), ("supply_power", POWER))
    JOINTS: ClassVar[Layout | None] = Layout.of(
        ("position", ANGLE), ("velocity", VELOCITY), ("current", CURRENT)
    )
    tick: int
    supply_power: float
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    current: tuple[float, ...]


@register
@dataclass(frozen=True, slots=True)
class AnalyzerReading(Message):
    """Device → host, once per analyzer update interval: the power analyzer's reading.

    ``power``: mean supply power over the interval; ``energy``: integrated WP since reset; ``range``:
    the power range in use (voltage range × current range).
    """

    ID: ClassVar[int] = 0x16
    DIRECTION: ClassVar[str] = "device→host"
    # <I i q I B   tick, power, energy, power range, flags
    HEADER: ClassVar[Layout] = Layout.of(
        ("tick", TICK),
        ("power", POWER),
        ("energy", ENERGY),
        ("power_range", POWER_RANGE),
        ("flags", AnalyzerFlags),
    )
    tick: int
    power: float
    energy: float
    power_range: float
    flags: AnalyzerFlags


def schema_text() -> str:
    """The canonical description of every message, the input of :data:`SCHEMA_FINGERPRINT`."""
    lines = [f"armsim protocol {PROTOCOL_VERSION} max_joints={MAX_JOINTS}"]
    for msg_id in sorted(REGISTRY):
        cls = REGISTRY[msg_id]
        for part, layout in (("header", cls.HEADER), ("joint", cls.JOINTS)):
            if layout is None:
                continue
            for name, kind in layout.items:
                wire = wire_kind(kind)
                scale = (
                    f"{kind.scale!r} {kind.unit}"
                    if isinstance(kind, Fixed)
                    else getattr(kind, "__name__", "int")
                )
                lines.append(f"{msg_id:02x} {cls.__name__} {part} {name} {wire.code} {scale}")
    return "\n".join(lines) + "\n"


SCHEMA_FINGERPRINT: int = zlib.crc32(schema_text().encode("utf-8"))
"""CRC-32 of :func:`schema_text`: host and device built from different definitions differ here."""


def message_classes() -> list[type[Message]]:
    """Every registered message, by id."""
    return [REGISTRY[k] for k in sorted(REGISTRY)]
