"""The firmware's C protocol against the Python reference, bit for bit (differential tests).

The C sources (``firmware_sim/firmware/c/protocol.c``) are driven through their CPython binding
and its wrapper (:mod:`firmware_sim.firmware.native_protocol`); the reference is :mod:`protocol`.
Every output is compared: bytes, frames, verdicts and counters. The C is also built on its own —
freestanding for the Cortex-M4, and under UndefinedBehaviorSanitizer without the ``-fwrapv``
Python compiles extensions with — so that the edges guarded in it are held without the rig's flags.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import os
import re
import shutil
import struct
import subprocess
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from protocol_strategies import messages, physical, raw_payloads
from sanitized import rerun_sanitized

from firmware_sim.firmware import native_protocol as native
from firmware_sim.fuzz import NativeCheck, fuzz
from firmware_sim.fuzz import main as fuzz_main
from protocol import can_mapping, framing
from protocol.can_mapping import frame_kind
from protocol.crc import crc16, crc16_seed
from protocol.errors import DecodeError, EncodeError, FramingError
from protocol.fixed import INT_RANGES, Fixed, Kind, wire_kind
from protocol.messages import (
    MAX_JOINTS,
    PROTOCOL_VERSION,
    REGISTRY,
    SCHEMA_FINGERPRINT,
    SETPOINT_HORIZON,
    STREAM_FENCE,
    AnalyzerFlags,
    AnalyzerReading,
    Command,
    CommandCode,
    DeviceState,
    FaultCode,
    FaultFlags,
    Hello,
    HostHeartbeat,
    JointAxis,
    JointInfo,
    Message,
    Reject,
    Setpoint,
    Telemetry,
    decode,
    message_classes,
)
from protocol.session import DeviceConfig, DeviceEndpoint
from protocol.transport.base import Transport

pytestmark = pytest.mark.skipif(not native.AVAILABLE, reason="the C protocol extension is not built")

C_DIR = Path(__file__).resolve().parent.parent / "firmware_sim" / "firmware" / "c"
SEED = crc16_seed(SCHEMA_FINGERPRINT)
STATUS = {name: value for value, name in native.STATUS_NAMES.items()}
SANITIZED_SCALE = 6 if os.environ.get("ARMSIM_SANITIZED_RUN") == "1" else 1


def examples(n: int) -> int:
    """``n`` hypothesis examples, a sixth of them in the sanitizer re-run (it checks the C, not the
    inputs' breadth, which the plain run covers)."""
    return max(10, n // SANITIZED_SCALE)


FAST = settings(max_examples=examples(150), deadline=None, suppress_health_check=[HealthCheck.too_slow])


def c_module() -> ModuleType:
    """The binding itself (its optional arguments reach the C's guards)."""
    import firmware_sim.firmware._protocol as module

    return module


# --- verdicts: what the reference's error says, as the C status that says the same -----------------

VERDICTS = [
    ("COBS data contains 0x00", "COBS_ZERO"),
    ("COBS block runs past the end", "COBS_OVERRUN"),
    ("bytes is longer than any valid frame", "FRAME_TOO_LONG"),
    ("frame longer than any valid frame", "FRAME_OVERFLOW"),
    ("shorter than header and CRC", "FRAME_TOO_SHORT"),
    ("CRC mismatch", "CRC_MISMATCH"),
    ("exceeds 64", "PAYLOAD_TOO_LONG"),
]


def verdict(error: Exception | None) -> str:
    """The C status name that a reference error's message states."""
    if error is None:
        return "OK"
    for text, name in VERDICTS:
        if text in str(error):
            return name
    raise AssertionError(f"no C status for the reference's {type(error).__name__}: {error}")


def outcome(call: object, *args: object) -> tuple[str, object]:
    """(verdict, result) of a call that may raise FramingError."""
    try:
        return "OK", call(*args)  # type: ignore[operator]
    except FramingError as exc:
        return verdict(exc), None


# --- CRC ---------------------------------------------------------------------------------------------


def test_crc_check_value_and_schema_seed() -> None:
    assert native.crc16(b"123456789") == 0x6F91 == crc16(b"123456789")
    assert c_module().crc16_seed(SCHEMA_FINGERPRINT) == SEED == 0x6BDA


@FAST
@given(st.binary(max_size=300), st.integers(0, 0xFFFF), st.integers(0, 2**32 - 1))
def test_crc_is_the_reference(data: bytes, seed: int, fingerprint: int) -> None:
    assert native.crc16(data, seed) == crc16(data, seed)
    assert c_module().crc16_seed(fingerprint) == crc16_seed(fingerprint)


@pytest.mark.parametrize("bad", [-1, 0x10000, 2**64])
def test_binding_refuses_a_seed_that_does_not_fit(bad: int) -> None:
    with pytest.raises((ValueError, OverflowError)):
        native.crc16(b"x", bad)
    with pytest.raises(ValueError, match=r"is not an integer in \[0, 65535\]"):
        native.NativeDeframer(bad)


# --- COBS --------------------------------------------------------------------------------------------

# Blocks of 254 and more take the 0xFF code (never in a frame, whose body is at most 68 bytes).
no_zeros = st.binary(min_size=250, max_size=520).map(lambda b: b.replace(b"\0", b"\1"))
long_runs = st.lists(st.one_of(st.binary(max_size=8), no_zeros)).map(lambda parts: b"\0".join(parts))


@FAST
@given(st.one_of(st.binary(max_size=600), long_runs))
def test_cobs_encode_is_the_reference(data: bytes) -> None:
    assert native.cobs_encode(data) == framing.cobs_encode(data)


def test_cobs_encode_of_a_block_of_exactly_254() -> None:
    data = bytes(range(1, 255))
    assert native.cobs_encode(data) == framing.cobs_encode(data) == b"\xff" + data + b"\x01"
    assert native.cobs_encode(b"") == b"\x01" and native.cobs_encode(b"\0") == b"\x01\x01"


cobs_like = st.lists(st.one_of(st.integers(1, 12), st.integers(0, 255)), max_size=80).map(bytes)


@FAST
@given(st.one_of(st.binary(max_size=300), cobs_like, long_runs.map(framing.cobs_encode)))
def test_cobs_decode_gives_the_reference_verdicts(data: bytes) -> None:
    assert outcome(native.cobs_decode, data) == outcome(framing.cobs_decode, data)


@pytest.mark.parametrize(
    "data",
    [b"", b"\x03\x11\x22\x02\x33", bytes(range(1, 255)), b"\x01" * 70, b"\x11" * 40],
    ids=["empty", "wikipedia", "254", "zeros", "overrun"],
)
def test_cobs_guards_a_short_output_buffer(data: bytes) -> None:
    """The C writes at most its capacity: one byte short of what it needs is refused, never overrun."""
    c = c_module()
    encoded = framing.cobs_encode(data)
    assert c.cobs_encode(data, len(encoded)) == (0, encoded)
    assert c.cobs_encode(data, len(encoded) - 1) == (STATUS["NO_ROOM"], b"")
    try:
        decoded = framing.cobs_decode(data)
    except FramingError:
        return
    assert c.cobs_decode(data, len(decoded)) == (0, decoded)
    if decoded:
        assert c.cobs_decode(data, len(decoded) - 1) == (STATUS["NO_ROOM"], b"")


# --- frames ------------------------------------------------------------------------------------------

frame_ids = st.integers(0, 0xFF)
payloads = st.binary(max_size=framing.MAX_PAYLOAD)


@FAST
@given(frame_ids, frame_ids, st.binary(max_size=framing.MAX_PAYLOAD + 4), st.integers(0, 0xFFFF))
def test_encode_frame_is_the_reference(msg_id: int, node_id: int, payload: bytes, seed: int) -> None:
    assert outcome(native.encode_frame, msg_id, node_id, payload, seed) == outcome(
        framing.encode_frame, msg_id, node_id, payload, seed
    )


def test_encode_frame_guards_a_short_output_buffer() -> None:
    c = c_module()
    wire = framing.encode_frame(0x10, 1, bytes(range(1, 65)), SEED)
    assert c.encode_frame(0x10, 1, bytes(range(1, 65)), SEED, len(wire)) == (0, wire)
    for short in (len(wire) - 1, len(wire) - 2, 0):  # no room for the delimiter, for the COBS
        assert c.encode_frame(0x10, 1, bytes(range(1, 65)), SEED, short)[0] == STATUS["NO_ROOM"]


def mutate(data: bytes, draw: st.DrawFn) -> bytes:
    """A frame damaged as a line damages it: flips, cuts, insertions, deletions, doubling, splices."""
    b = bytearray(data)
    kind = draw(st.integers(0, 5))
    if kind == 0 and b:
        for _ in range(draw(st.integers(1, 4))):
            b[draw(st.integers(0, len(b) - 1))] ^= 1 << draw(st.integers(0, 7))
    elif kind == 1 and b:
        del b[draw(st.integers(0, len(b) - 1)) :]
    elif kind == 2:
        pos = draw(st.integers(0, len(b)))
        b[pos:pos] = draw(st.binary(min_size=1, max_size=8))
    elif kind == 3 and b:
        del b[draw(st.integers(0, len(b) - 1))]
    elif kind == 4:
        b = b + b
    else:
        cut = draw(st.integers(0, len(b)))
        b = b[:cut] + bytearray(draw(st.binary(max_size=20))) + b[cut:]
    return bytes(b)


@st.composite
def wire_chunks(draw: st.DrawFn) -> bytes:
    """What a deframer may meet between two delimiters: a frame (valid, damaged, foreign-seeded,
    overlong), garbage, or nothing."""
    kind = draw(st.integers(0, 5))
    msg_id, node_id = draw(frame_ids), draw(frame_ids)
    seed = SEED if kind != 3 else draw(st.integers(0, 0xFFFF))
    wire = framing.encode_frame(msg_id, node_id, draw(payloads), seed)
    if kind == 0 or kind == 3:
        return wire
    if kind == 1:
        return mutate(wire, draw)
    if kind == 2:
        return draw(st.binary(max_size=90))
    if kind == 4:  # a valid COBS body up to the longest chunk, frame or not
        return framing.cobs_encode(draw(st.binary(min_size=60, max_size=69))) + b"\0"
    return b"\0" * draw(st.integers(1, 3))


@FAST
@given(st.one_of(st.binary(max_size=90), wire_chunks().map(lambda w: w.rstrip(b"\0"))))
def test_decode_frame_gives_the_reference_verdicts(wire: bytes) -> None:
    assert outcome(native.decode_frame, wire, SEED) == outcome(framing.decode_frame, wire, SEED)


def test_a_payload_of_65_decodes_in_both() -> None:
    """COBS of the longest chunk (70 bytes) decodes to 69: a payload one longer than any sender's,
    accepted by the reference's decode_frame, and so by the C's."""
    body = bytes([0x20, 1]) + bytes(range(1, 66))
    crc = crc16(body, SEED)
    wire = framing.cobs_encode(body + bytes((crc & 0xFF, crc >> 8)))
    assert len(wire) == 70
    assert native.decode_frame(wire, SEED) == framing.decode_frame(wire, SEED)
    assert len(native.decode_frame(wire, SEED).payload) == 65


# --- the deframer ------------------------------------------------------------------------------------


def same_deframers(a: framing.Deframer, b: native.NativeDeframer) -> None:
    assert (a.frames, a.bad_frames, a.dropped_bytes) == (b.frames, b.bad_frames, b.dropped_bytes)
    assert verdict(a.last_error) == b.last_status


@settings(max_examples=examples(200), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(wire_chunks(), max_size=25), st.lists(st.integers(1, 100), min_size=1, max_size=8))
def test_deframer_is_the_reference_in_any_chunking(chunks: list[bytes], sizes: list[int]) -> None:
    data = b"".join(chunks)
    reference, c = framing.Deframer(SEED), native.NativeDeframer(SEED)
    i = k = 0
    while i < len(data):
        part = data[i : i + sizes[k % len(sizes)]]
        i, k = i + len(part), k + 1
        assert c.feed(part) == reference.feed(part)
        same_deframers(reference, c)


@pytest.mark.parametrize(
    "data",
    [
        b"\x11" * 70 + b"\0",  # the longest chunk: decoded (and refused by its CRC), not an overflow
        b"\x11" * 71 + b"\0",  # one more: an overflow, counted once, the delimiter not dropped
        b"\x11" * 71 + b"\x22" * 500 + b"\0" + framing.encode_frame(3, 1, b"\1\1", SEED),
        b"\0\0\0" + framing.encode_frame(3, 1, b"\1\1", SEED) * 3,  # idle line, then frames
        b"\x02\x01\x01\0",  # short
    ],
    ids=["longest-chunk", "overflow", "overflow-then-frame", "idle-then-frames", "short"],
)
def test_deframer_edges(data: bytes) -> None:
    reference, c = framing.Deframer(SEED), native.NativeDeframer(SEED)
    assert c.feed(data) == reference.feed(data)
    same_deframers(reference, c)
    byte_by_byte = native.NativeDeframer(SEED)
    assert [f for b in data for f in byte_by_byte.feed(bytes([b]))] == framing.Deframer(SEED).feed(data)
    same_deframers(reference, byte_by_byte)


# --- the codec: the C tables are the layouts -------------------------------------------------------


def c_field(kind: Kind) -> tuple[int, int, int]:
    """(wire, check, allowed) of a reference field kind, as the C tables state it."""
    c = c_module()
    wire = {"B": c.W_U8, "H": c.W_U16, "I": c.W_U32, "h": c.W_I16, "i": c.W_I32, "q": c.W_I64}
    code = wire[wire_kind(kind).code]
    if isinstance(kind, Fixed):
        return code, c.C_NULLABLE if kind.nullable else c.C_FIXED, 0
    if isinstance(kind, type) and issubclass(kind, enum.IntFlag):
        return code, c.C_FLAGS, sum(int(m) for m in kind)
    if isinstance(kind, type) and issubclass(kind, enum.IntEnum):
        return code, c.C_ENUM, sum(1 << int(m) for m in kind)
    return code, c.C_INT, 0


def test_the_c_tables_are_the_reference_layouts() -> None:
    c = c_module()
    kinds = {"single": c.SINGLE, "setpoint": c.SETPOINT_PAIR, "segmented": c.SEGMENTED}
    slots = []
    for msg_id in range(256):
        layout = c.layout(msg_id)
        if msg_id not in REGISTRY:
            assert layout is None, f"0x{msg_id:02x} is no message of the reference"
            continue
        cls = REGISTRY[msg_id]
        assert layout is not None, f"{cls.__name__} has no C layout"
        kind, header_size, joint_size, slot, header, joint = layout
        assert kind == kinds[frame_kind(msg_id)]
        assert header_size == cls.HEADER.size and header == tuple(c_field(k) for _, k in cls.HEADER.items)
        if cls.JOINTS is None:
            assert joint_size == 0 and joint == ()
        else:
            assert joint_size == cls.JOINTS.size and joint == tuple(c_field(k) for _, k in cls.JOINTS.items)
        if kind == c.SEGMENTED:
            slots.append(slot)
    assert sorted(slots) == list(range(len(slots)))  # each segmented message its own transfer slot
    assert (c.VERSION, c.SCHEMA_FINGERPRINT, c.MAX_JOINTS) == (
        PROTOCOL_VERSION,
        SCHEMA_FINGERPRINT,
        MAX_JOINTS,
    )
    assert (c.STREAM_FENCE, c.SETPOINT_HORIZON) == (STREAM_FENCE, SETPOINT_HORIZON)
    assert sum(int(f) for f in FaultFlags) == c.FAULT_FLAGS_MASK and c.MAX_PAYLOAD == framing.MAX_PAYLOAD


# --- the codec: encode and decode are the reference's -----------------------------------------------


@settings(max_examples=examples(400), deadline=None)
@given(messages())
def test_every_message_encodes_and_decodes_as_the_reference(message: Message) -> None:
    payload = message.encode()
    assert native.encode(message) == payload
    assert native.decode(message.ID, payload) == message
    assert native.raw_fields(native.decode(message.ID, payload)) == native.decode_raw(message.ID, payload)


def encode_outcome(encoder: Callable[[Message], bytes], message: Message) -> tuple[str, object]:
    try:
        return "OK", encoder(message)
    except EncodeError:
        return "EncodeError", None


JUNK = st.one_of(st.booleans(), st.none(), st.text(max_size=2), st.integers(-(2**70), 2**70))


@st.composite
def raw_messages(draw: st.DrawFn) -> Message:
    """A message built field by field from values a caller might pass: physical ones in and out of
    range, NaN, ±inf; for one field in three messages junk (an out-of-range or undefined integer,
    a bool, the wrong type); for one in ten a joint count of 0, 5 or columns of unequal length."""
    cls = draw(st.sampled_from(message_classes()))
    values: list[Any] = [draw(physical(k)) for _, k in cls.HEADER.items]
    if cls.JOINTS is not None:
        n = draw(st.integers(1, MAX_JOINTS))
        columns = [[draw(physical(k)) for _ in range(n)] for _, k in cls.JOINTS.items]
        if draw(st.integers(0, 9)) == 0:
            column = draw(st.sampled_from(columns))
            if draw(st.booleans()):
                column.append(column[0])
            else:
                del column[draw(st.integers(0, len(column) - 1)) :]
        values += [tuple(c) for c in columns]
    if draw(st.integers(0, 2)) == 0:
        at = draw(st.integers(0, len(values) - 1))
        junk = draw(JUNK)
        values[at] = tuple(junk for _ in values[at]) if isinstance(values[at], tuple) else junk
    return cls(*values)


@settings(max_examples=examples(400), deadline=None)
@given(raw_messages())
def test_encoding_any_values_gives_the_reference_bytes_or_its_refusal(message: Message) -> None:
    assert encode_outcome(native.encode, message) == encode_outcome(lambda m: m.encode(), message)


def decode_outcome(
    decoder: Callable[[int, bytes], Message], msg_id: int, payload: bytes
) -> tuple[str, object]:
    try:
        return "OK", decoder(msg_id, payload)
    except DecodeError as exc:
        return type(exc).__name__, str(exc)


def field_offsets(cls: type[Message], size: int) -> list[tuple[Kind, int]]:
    """(kind, byte offset) of every field of a payload of ``size`` bytes of ``cls``."""
    out, offset = [], 0
    for _, kind in cls.HEADER.items:
        out.append((kind, offset))
        offset += struct.calcsize(wire_kind(kind).code)
    while cls.JOINTS is not None and offset < size:
        for _, kind in cls.JOINTS.items:
            out.append((kind, offset))
            offset += struct.calcsize(wire_kind(kind).code)
    return out


@st.composite
def damaged_payloads(draw: st.DrawFn) -> tuple[int, bytes]:
    """A payload a host or a line might deliver: valid, a field set to the no-value code or to an
    undefined value, cut, grown, or random bytes of a valid length; under any message id."""
    if draw(st.integers(0, 9)) == 0:
        return draw(st.integers(0, 255)), draw(st.binary(max_size=60))
    cls = draw(st.sampled_from(message_classes()))
    payload = bytearray(draw(raw_payloads(cls)))
    how = draw(st.integers(0, 6))
    if how in (0, 4):  # one field set to its no-value code, an undefined or an extreme value
        kind, offset = draw(st.sampled_from(field_offsets(cls, len(payload))))
        code = wire_kind(kind).code
        lo, hi = INT_RANGES[code]
        extremes = [lo, hi, lo, hi, lo + 1, hi - 1, 0, 255, -(2**50) - 1, 2**50 + 1]
        value = draw(st.one_of(st.sampled_from([v for v in extremes if lo <= v <= hi]), st.integers(lo, hi)))
        struct.pack_into("<" + code, payload, offset, value)
    elif how == 5:  # the no-value code in a fixed-point field, nullable or not
        fixed = [(k, o) for k, o in field_offsets(cls, len(payload)) if isinstance(k, Fixed)]
        if fixed:
            kind, offset = draw(st.sampled_from(fixed))
            assert isinstance(kind, Fixed)
            struct.pack_into("<" + kind.code, payload, offset, kind.sentinel)
    elif how == 1:
        del payload[draw(st.integers(0, len(payload))) :]
    elif how == 2:
        payload += draw(st.binary(min_size=1, max_size=10))
    elif how == 3:
        payload = bytearray(draw(st.binary(min_size=len(payload), max_size=len(payload))))
    return cls.ID, bytes(payload)


@settings(max_examples=examples(600), deadline=None)
@given(damaged_payloads())
def test_decode_refuses_what_the_reference_refuses_in_its_words(case: tuple[int, bytes]) -> None:
    msg_id, payload = case
    assert decode_outcome(native.decode, msg_id, payload) == decode_outcome(decode, msg_id, payload)


SP = Setpoint(1, 2, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
JI = JointInfo(1, 2.0, 0.0, 1.0, 1.0, 1, tuple(JointAxis(j) for j in range(3)), (0.0,) * 3, (1.0,) * 3)
TM = Telemetry(1, 0.0, 0, 0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
AR = AnalyzerReading(1, 0.0, 0.0, 1.0, AnalyzerFlags.NONE)
NAN3 = (math.nan,) * 3


@pytest.mark.parametrize(
    "damaged",
    [
        dataclasses.replace(SP, position=NAN3),
        dataclasses.replace(SP, velocity=NAN3),
        dataclasses.replace(SP, torque=NAN3),
        dataclasses.replace(JI, position_max=NAN3),
        dataclasses.replace(JI, velocity_limit=math.nan),
        dataclasses.replace(TM, current=NAN3),
        dataclasses.replace(TM, supply_power=math.nan),
        dataclasses.replace(AR, power_range=math.nan),
        dataclasses.replace(AR, energy=math.nan),
    ],
    ids=lambda m: type(m).__name__,
)
def test_the_no_value_code_is_refused_where_the_reference_refuses_it(damaged: Message) -> None:
    """NaN encodes to the no-value code in every field; only the nullable ones decode it back."""
    payload = damaged.encode()
    assert native.encode(damaged) == payload
    assert decode_outcome(native.decode, damaged.ID, payload) == decode_outcome(decode, damaged.ID, payload)


def test_the_encoder_saturates_a_64_bit_count_and_guards_its_buffer() -> None:
    """Raw counts straight into the C: energy beyond ±2⁵⁰ saturates (the reference's Fixed.encode
    saturates there), its no-value code passes; the joint count and the capacity are guarded."""
    c = c_module()
    head = (1, 0, 0, 5, 0)
    for energy, wire in [(2**60, 2**50), (-(2**60), -(2**50)), (-(2**63), -(2**63)), (2**50, 2**50)]:
        status, payload = c.encode(AnalyzerReading.ID, (*head[:2], energy, *head[3:]), ())
        assert status == 0 and struct.unpack_from("<q", payload, 8)[0] == wire
    sp = Setpoint(1, 2, (0.1,) * 3, (0.2,) * 3, (0.003,) * 3)
    header, columns = native.raw_fields(sp)
    assert c.encode(Setpoint.ID, header, columns, len(sp.encode())) == (0, sp.encode())
    assert c.encode(Setpoint.ID, header, columns, len(sp.encode()) - 1) == (STATUS["NO_ROOM"], b"")
    for n in (0, MAX_JOINTS + 1):
        assert c.encode(Setpoint.ID, header, tuple((0,) * n for _ in columns))[0] == STATUS["BAD_JOINTS"]
    assert c.encode(0x3F, (), ())[0] == STATUS["UNKNOWN_ID"]
    with pytest.raises(ValueError, match=r"^field 0: 70000 is not an integer"):  # never reaches the C
        c.encode(Setpoint.ID, (70000, 2), columns)


# --- CAN: the frames and the reassembler are the reference's ----------------------------------------


@settings(max_examples=examples(300), deadline=None)
@given(messages(), st.integers(0, 40), st.integers(0, 7))
def test_to_frames_is_the_reference(message: Message, node: int, tag: int) -> None:
    def frames(f: Callable[[Message, int, int, int], list[tuple[int, bytes]]]) -> object:
        try:
            return f(message, node, SEED, tag)
        except EncodeError:
            return "EncodeError"

    assert frames(native.to_frames) == frames(can_mapping.to_frames)


CAN_VERDICTS = [
    ("joint setpoint frame of", "CAN_JOINT_LENGTH"),
    ("unknown CAN frame type", "CAN_UNKNOWN_TYPE"),
    ("setpoint latch of", "CAN_LATCH_LENGTH"),
    ("latch does not match", "CAN_LATCH_MISMATCH"),
    ("transfer abandoned", "CAN_ABANDONED"),
    ("out of order", "CAN_OUT_OF_ORDER"),
    ("short segment", "CAN_SHORT_SEGMENT"),
    ("segments", "CAN_SEGMENT_SIZE"),
    ("padding after", "CAN_PADDING"),
    ("segment of", "CAN_SEGMENT_LENGTH"),
    ("payload of", "BAD_LENGTH"),
    ("no-value", "NO_VALUE"),  # before "is not a": "... is not allowed here"
    ("is not a", "BAD_ENUM"),
    ("reserved bits", "BAD_FLAGS"),
    ("raw value", "OUT_OF_RANGE"),
]


def can_verdict(error: Exception | None) -> str:
    if error is None:
        return "OK"
    for text, name in CAN_VERDICTS:
        if text in str(error):
            return name
    raise AssertionError(f"no C status for the reference's {type(error).__name__}: {error}")


@st.composite
def can_traffic(draw: st.DrawFn) -> list[tuple[int, bytes]]:
    """Frames of messages from a few nodes (a host's setpoints, commands, a device's segmented
    telemetry), then lost, duplicated, swapped, damaged, cut, grown, and mixed with foreign frames."""
    frames: list[tuple[int, bytes]] = []
    for _ in range(draw(st.integers(1, 8))):
        message = draw(st.one_of(messages(Setpoint), messages()))
        frames += can_mapping.to_frames(
            message, draw(st.sampled_from([1, 1, 1, 2, 31])), SEED, draw(st.integers(0, 3))
        )
    out: list[tuple[int, bytes]] = []
    for arb, data in frames:
        what = draw(st.integers(0, 19))
        if what == 0:  # lost
            continue
        if what == 1:  # duplicated
            out += [(arb, data), (arb, data)]
        elif what == 2 and out:  # overtaken by the frame after it
            out.insert(len(out) - 1, (arb, data))
        elif what == 3:  # a data byte damaged (on a real bus the CRC-15 would catch it; not here)
            b = bytearray(data)
            if b:
                b[draw(st.integers(0, len(b) - 1))] ^= 1 << draw(st.integers(0, 7))
            out.append((arb, bytes(b)))
        elif what == 4:  # cut or grown
            out.append((arb, data[: draw(st.integers(0, len(data)))] + draw(st.binary(max_size=3))))
        elif what == 5:  # a foreign frame first: any identifier, any length up to 10
            out += [(draw(st.integers(0, 0x7FF)), draw(st.binary(max_size=10))), (arb, data)]
        else:
            out.append((arb, data))
    return out


def same_reassemblers(a: can_mapping.CanReassembler, b: native.NativeCanReassembler) -> None:
    assert (a.messages, a.bad_frames, a.bad_setpoints) == (b.messages, b.bad_frames, b.bad_setpoints)
    assert can_verdict(a.last_error) == b.last_status


@settings(max_examples=examples(300), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(can_traffic())
def test_reassembly_under_loss_reorder_and_damage_is_the_reference(traffic: list[tuple[int, bytes]]) -> None:
    reference, c = can_mapping.CanReassembler(SEED), native.NativeCanReassembler(SEED)
    for arb, data in traffic:
        assert c.feed(arb, data) == reference.feed(arb, data)
        same_reassemblers(reference, c)


def longest_joint_info() -> JointInfo:
    axes = tuple(JointAxis(j) for j in range(4))
    return JointInfo(7, 2.1, 0.004, math.nan, 1.0, 1, axes, (-3.0,) * 4, (3.0,) * 4)


@pytest.mark.parametrize(
    "frames",
    [
        [(0x2021, b"\x01" * 7)],  # type 0x101: 11 bits carry no such type, never Hello (0x01) by truncation
        [(0xFFFFFFFF, b"")],
        [(0x301, b"\0" * 9), (0x301, b"\0" * 7)],  # joint records of other than 8 bytes
        [(0x301, b"\1" * 8), (0x341, b"\1" * 8), (0x201, b"\0" * 8)],  # joint 1's record missing
        [(0x201, b"\0" * 8)],  # a latch with no record
        [(0x201, b"\0" * 9)],  # a latch of 9 bytes: the records held stay
        [(0x2A1, b"\x00")],  # a segment of 1 byte
        [(0x2A1, b"\x00" + b"\0" * 8)],  # of 9
        [(0x2A1, b"\x00\1\2\3")],  # one segment: no Telemetry is that short
        [(0x2A1, b"\x02" + b"\1" * 7), (0x2A1, b"\x02" + b"\1" * 7)],  # a new transfer abandons the first
        [(0x2A1, b"\x0a" + b"\1" * 7)],  # segment 1 with none begun
        [(0x2A1, b"\x02" + b"\1" * 3)],  # a short segment before the last
        *[
            [(0xA1 | n, d) for _, d in can_mapping.to_frames(longest_joint_info(), 1, SEED, 2)]
            for n in (0, 1)
        ],
        [(0x221, b"\1\0\2\0\3\0\4")],  # a single frame: Ack with reserved flag bits
        [(0x061, b"\x09\x01")],  # Command code 9
        can_mapping.to_frames(dataclasses.replace(SP, position=(0.0, math.nan, 0.0)), 1, SEED),  # latch good
    ],
)
def test_reassembly_edges(frames: list[tuple[int, bytes]]) -> None:
    reference, c = can_mapping.CanReassembler(SEED), native.NativeCanReassembler(SEED)
    for arb, data in frames:
        assert c.feed(arb, data) == reference.feed(arb, data)
        same_reassemblers(reference, c)


def test_the_longest_message_takes_all_eight_segments() -> None:
    frames = native.to_frames(longest_joint_info(), 1, SEED, 2)
    assert frames == can_mapping.to_frames(longest_joint_info(), 1, SEED, 2)
    assert len(frames) == 8 and frames[-1][1][0] & 7 == 7


# --- the session endpoint: the C's and the reference's, tick by tick ---------------------------------


class MemoryTransport(Transport):
    """A link in memory: what the test queues is received at the next poll; what is sent is kept."""

    def __init__(self) -> None:
        super().__init__(1)
        self.incoming: list[Message] = []
        self.outbox: list[Message] = []

    def _send_raw(self, message: Message) -> None:
        self.outbox.append(message)

    def _recv_raw(self, timeout: float) -> list[Message]:
        out, self.incoming = self.incoming, []
        return out


def wire(message: Message) -> tuple[int, bytes]:
    return message.ID, message.encode()  # NaN fields compare as the wire carries them


class Device:
    """One endpoint (the reference's or the C's) on its own memory link, recording its callbacks."""

    def __init__(self, cls: type[Any], config: DeviceConfig, joint_info: JointInfo | None, ref: bool) -> None:
        self.link = MemoryTransport()
        self.calls: list[object] = []
        self.ref_tick = 0
        self.last: tuple[float, ...] | None = None  # the last setpoint accepted since the FIFO was dropped
        self.endpoint = cls(
            self.link,
            config,
            on_accept=self.accepted,
            on_clear=self.cleared,
            joint_info=joint_info,
            on_end=lambda sp: self.calls.append(("end", wire(sp))),
            reference=self.reference if ref else None,
        )

    def accepted(self, sp: Setpoint) -> None:
        self.calls.append(("accept", wire(sp)))
        self.last = sp.position

    def cleared(self) -> None:
        self.calls.append("clear")
        self.last = None

    def around(self) -> tuple[float, ...]:
        """Where a host's next setpoint starts from: the stream's last, or the reference."""
        return self.last if self.last is not None else self.reference()

    def reference(self) -> tuple[float, ...]:
        """Where a firmware's reference might be: drifting with the tick."""
        n = self.endpoint.config.joint_count
        return tuple(0.2 + 1e-4 * ((self.ref_tick * (j + 3)) % 2000) for j in range(n))

    def tick(self, tick: int, received: list[Message]) -> object:
        self.link.incoming = list(received)
        self.ref_tick = tick
        ep = self.endpoint
        ep.service(tick)
        due = [wire(sp) for sp in ep.take_due(tick)] if ep.state is DeviceState.STREAMING else []
        out = [wire(m) for m in self.link.outbox]
        self.link.outbox.clear()
        calls, self.calls = self.calls, []
        peek = ep.peek()
        return (
            out, calls, due, ep.state, ep.faults, ep.expected_seq, ep.credit_limit, ep.applied, ep.retired,
            ep.rejected, ep.taken, ep.streams_ended, ep.streams_ran_dry, ep.session, ep.watchdog_deadline,
            [wire(sp) for sp in ep.fifo], None if peek is None else wire(peek),
        )  # fmt: skip


LIMITED = JointInfo(
    9, 2.1, 0.004, 50.265, 1.0, 1, tuple(JointAxis(j) for j in range(4)),
    (-3.141593, 0.0, -3.141593, -1.0), (3.141593, 3.141593, 3.141593, 1.0),
)  # fmt: skip


def limits_of(joints: int) -> JointInfo:
    return dataclasses.replace(
        LIMITED,
        axis=LIMITED.axis[:joints],
        position_min=LIMITED.position_min[:joints],
        position_max=LIMITED.position_max[:joints],
    )


@st.composite
def host_traffic(
    draw: st.DrawFn, expected: int, around: tuple[float, ...], tick: int, sessions: list[int]
) -> list[Message]:
    """What a host (or two, or a damaged link) sends in one tick."""
    out: list[Message] = []
    for _ in range(draw(st.sampled_from([0, 0, 1, 1, 1, 2, 3]))):
        kind = draw(st.integers(0, 19))
        if kind == 0:
            version = draw(st.sampled_from([PROTOCOL_VERSION] * 6 + [2]))
            fingerprint = draw(st.sampled_from([SCHEMA_FINGERPRINT] * 6 + [0x12345678]))
            out.append(Hello(version, fingerprint, draw(st.sampled_from(sessions))))
        elif kind <= 3:
            code = draw(st.sampled_from(list(CommandCode)))
            out.append(Command(code, draw(st.integers(0, 255))))
        elif kind == 4:
            out.append(HostHeartbeat(draw(st.integers(0, 2**32 - 1))))
        elif kind == 5:  # a device's message echoed, or another device's
            out.append(draw(messages()))
        else:
            seq = draw(st.sampled_from([expected] * 8 + [expected - 1, expected + 1, expected + 0x400]))
            n = draw(st.sampled_from([len(around)] * 12 + [1, MAX_JOINTS]))
            lead = draw(st.sampled_from([5, 10, 20, 50, 0, 0, -3, 65535, 65536, -(2**31), 2**31 - 1]))
            steps = [0.0, 0.001, -0.003, 0.00399, 0.004, 0.0041, -0.0045, 0.02, 0.3, 1.0, -4.0, 7.0]
            start = around + (0.1,) * MAX_JOINTS
            out.append(
                Setpoint(
                    seq & 0xFFFF,
                    (tick + lead) & 0xFFFFFFFF,
                    tuple(start[j] + draw(st.sampled_from(steps)) for j in range(n)),
                    tuple(draw(st.sampled_from([0.0, 0.5, -2.1, 2.1, 2.2])) for _ in range(n)),
                    tuple(draw(st.sampled_from([0.0, 0.001, -0.3])) for _ in range(n)),
                )
            )
    return out


@settings(
    max_examples=examples(120),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(st.data())
def test_the_c_endpoint_is_the_reference_tick_by_tick(data: st.DataObject) -> None:
    joints = data.draw(st.integers(1, MAX_JOINTS), label="joints")
    config = DeviceConfig(
        node_id=data.draw(st.integers(0, 31)),
        joint_count=joints,
        fifo_depth=data.draw(st.sampled_from([1, 2, 4, 32])),
        control_rate_hz=data.draw(st.sampled_from([1000, 250])),
        watchdog_ticks=data.draw(st.sampled_from([40, 400])),
        host_timeout_ticks=data.draw(st.sampled_from([60, 1000])),
        heartbeat_ticks=data.draw(st.sampled_from([7, 100])),
    )
    limited = data.draw(st.booleans())
    joint_info = limits_of(joints) if limited else None
    ref = data.draw(st.booleans())
    reference, c = (
        Device(DeviceEndpoint, config, joint_info, ref),
        Device(native.NativeDeviceEndpoint, config, joint_info, ref),
    )
    sessions = [data.draw(st.integers(0, 0xFFFF)) for _ in range(2)]
    tick = data.draw(st.sampled_from([0, 1000, 2**31 + 5]))
    hello = [Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, sessions[0]), Command(CommandCode.ENABLE, 1)]
    for step in range(data.draw(st.integers(5, 60))):
        traffic = host_traffic(reference.endpoint.expected_seq, reference.around(), tick, sessions)
        received = hello if step == 0 else data.draw(traffic)
        assert c.tick(tick, received) == reference.tick(tick, received), f"tick {tick}"
        tick += data.draw(st.sampled_from([1, 1, 1, 3, 10, 45, 70, 500, 1200]))


def test_a_validator_that_answers_a_code_that_never_latches_raises_in_both() -> None:
    for cls in (DeviceEndpoint, native.NativeDeviceEndpoint):
        link = MemoryTransport()
        ep = cls(link, DeviceConfig(), validate=lambda sp: FaultCode.NOT_ENABLED)
        link.incoming = [Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 1), Command(CommandCode.ENABLE, 1)]
        ep.service(0)
        link.incoming = [Setpoint(0, 10, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)]
        with pytest.raises(ValueError, match=r"never latches|not a latched fault"):
            ep.service(1)
        assert any(isinstance(m, Reject) for m in link.outbox) and ep.rejected == 1


def test_the_c_endpoint_refuses_what_it_cannot_hold() -> None:
    with pytest.raises(ValueError, match="beyond the C endpoint"):
        native.NativeDeviceEndpoint(MemoryTransport(), DeviceConfig(fifo_depth=c_module().SESSION_FIFO + 1))
    with pytest.raises(ValueError, match="describes 2 joints"):
        native.NativeDeviceEndpoint(MemoryTransport(), DeviceConfig(joint_count=3), joint_info=limits_of(2))
    ep = native.NativeDeviceEndpoint(MemoryTransport(), DeviceConfig())
    with pytest.raises(ValueError, match="is not a latched fault"):
        ep.latch(FaultCode.NONE)


def sp(seq: int, target: int, position: tuple[float, ...], velocity: float = 0.0) -> Setpoint:
    return Setpoint(seq, target, position, (velocity,) * len(position), (0.0,) * len(position))


Script = list[tuple[int, list[Message]]]
OPEN: list[Message] = [Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 7), Command(CommandCode.ENABLE, 1)]
P = (0.2003, 0.2004, 0.2005)  # where the test's reference is at tick 1


def quiet(*ticks: int) -> Script:
    return [(t, []) for t in ticks]


SCENARIOS: dict[str, Script] = {
    # no session, no commands: refused, the drive as it is; then a Hello lets the same command run
    "commands-before-any-hello": [
        (0, [Command(CommandCode.ENABLE, 1), Command(CommandCode.CLEAR_FAULT, 2)]),
        (1, [Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 7), Command(CommandCode.ENABLE, 3)]),
        (2, []),
    ],
    # the busy refusal: another session's Hellos are answered but are no sign of the open one's host
    "busy-hellos-are-no-sign-of-life": [(0, OPEN)]
    + [(t, [Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 8)]) for t in range(20, 1300, 20)],
    # a setpoint targeted before its predecessor: Δticks < 0 leaves only the tolerance
    "target-before-the-previous": [
        (0, OPEN),
        (1, [sp(0, 1000, P)]),
        (2, [sp(1, 995, (0.2033, 0.2004, 0.2005))]),  # 3 mrad back in time: within the tolerance
        (3, [sp(2, 990, (0.2083, 0.2004, 0.2005))]),  # 5 mrad: beyond it
    ],
    "horizon-edge": [(0, OPEN), (10, [sp(0, 10 + 65535, P)]), (11, [sp(1, 11 + 65536, P)])],
    "runs-dry-then-a-late-host-restarts": [
        (0, OPEN),
        (1, [sp(0, 5, P), sp(1, 9, P, 0.5)]),
        *quiet(*range(2, 12)),
        (40, [sp(2, 30, (0.2043, 0.2004, 0.2005))]),  # judged from the last one: a step, no refusal
        (41, []),
    ],
    "command-repeats": [
        (0, OPEN),
        (
            1,
            [
                Command(CommandCode.ENABLE, 1),
                Command(CommandCode.STOP, 1),
                Command(CommandCode.STOP, 0),
                Command(CommandCode.DISABLE, 129),
                Command(CommandCode.DISABLE, 2),
                Command(CommandCode.DISABLE, 2),
            ],
        ),
    ],
    "clear-fault-with-nothing-latched-keeps-the-stream": [
        (0, OPEN),
        (1, [sp(0, 50, P)]),
        (2, [Command(CommandCode.CLEAR_FAULT, 2)]),
        (3, [sp(1, 60, P)]),
    ],
    "refusals-while-disabled-and-in-fault": [
        (0, [Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 7)]),
        (1, [sp(0, 9, P)]),
        (2, [Command(CommandCode.ENABLE, 1)]),
        (3, [sp(0, 9, (9.0, 0.2004, 0.2005))]),
        (4, [sp(1, 9, P)]),
        (5, [Hello(PROTOCOL_VERSION, SCHEMA_FINGERPRINT, 7)]),
        (6, [Command(CommandCode.ENABLE, 2), Command(CommandCode.CLEAR_FAULT, 3)]),
    ],
    "fifo-overflow": [(0, OPEN), (1, [sp(k, 500, P) for k in range(34)])],
    "watchdog-mid-stream-and-no-host-lost-after": [(0, OPEN), (1, [sp(0, 5000, P)]), *quiet(401, 402, 1500)],
    "another-schema": [
        (0, [Hello(PROTOCOL_VERSION, 0xDEADBEEF, 3), Hello(2, SCHEMA_FINGERPRINT, 3)]),
        (1, OPEN),
    ],
}


@pytest.mark.parametrize("script", SCENARIOS.values(), ids=SCENARIOS.keys())
def test_the_c_endpoint_is_the_reference_in_the_refusal_table(
    script: list[tuple[int, list[Message]]],
) -> None:
    config = DeviceConfig()
    reference = Device(DeviceEndpoint, config, limits_of(3), True)
    c = Device(native.NativeDeviceEndpoint, config, limits_of(3), True)
    for tick, received in script:
        assert c.tick(tick, received) == reference.tick(tick, received), f"tick {tick}"


# --- the fuzz target drives the C too ---------------------------------------------------------------


def test_the_fuzz_target_drives_the_c_deframer_and_decoder() -> None:
    report = fuzz(5_000, seed=4, native=True)
    assert report.violations == [] and report.inputs == 5_000
    assert report.native_frames is not None and report.native_frames > 1_000
    assert "C deframer and decoder beside the Python model" in report.line()


def test_the_fuzz_comparison_sees_a_difference() -> None:
    """Not vacuous: a model that disagrees (another CRC seed) is reported, frame by frame."""
    check = NativeCheck(SEED, 1)
    wire = framing.encode_frame(0x17, 1, b"\1\0\0\0", SEED)
    assert check.check(wire, "same") == []
    check.model = framing.Deframer(SEED ^ 1)
    assert check.check(wire, "other seed")[0].startswith("other seed: the C deframer gave")


def test_the_fuzz_cli_takes_native(capsys: pytest.CaptureFixture[str]) -> None:
    assert fuzz_main(["200", "--seed", "5", "--native"]) == 0
    assert "0 violations; C deframer and decoder" in capsys.readouterr().out


# --- the C on its own: freestanding for the board, and under the sanitizers ------------------------

ALLOWED_INCLUDES = {
    '"protocol.h"', '"control.h"', '"device.h"', '"fw_fixed.h"', '"fw_sine_q30.h"',
    "<stdint.h>", "<stddef.h>", "<stdbool.h>", "<limits.h>",
}  # fmt: skip
FLOAT_INSTRUCTION = re.compile(
    r"\tv(add|sub|mul|div|mla|mls|nmul|neg|abs|sqrt|fma|fms|cvt|cmp|mov|ldr|str|push|pop)"
)


@pytest.mark.parametrize("source", ["protocol", "device"])
@pytest.mark.parametrize("level", ["-O2", "-Os"])
def test_built_freestanding_for_the_cortex_m4(tmp_path: Path, level: str, source: str) -> None:
    """protocol.c and device.c include only freestanding headers, build for the Cortex-M4F as the
    image does (the Makefile's flags: -mgeneral-regs-only keeps 64-bit moves out of the FPU) with
    every warning an error, and hold no floating-point instruction; protocol.c calls nothing (no
    libc, no compiler runtime: the image links -nostdlib), device.c only the firmware's own."""
    name = source
    for source in (f"{name}.c", f"{name}.h"):
        includes = set(re.findall(r"^#include\s+(\S+)", (C_DIR / source).read_text(), re.M))
        assert includes <= ALLOWED_INCLUDES, f"{source} includes {includes - ALLOWED_INCLUDES}"
        assert not re.search(r"\b(float|double)\b", (C_DIR / source).read_text())
    gcc = shutil.which("arm-none-eabi-gcc")
    if gcc is None:
        pytest.skip("arm-none-eabi-gcc is not installed (Debian package gcc-arm-none-eabi)")

    def build(unit: str) -> Path:
        obj = tmp_path / f"{unit}.o"
        subprocess.run(
            [gcc, "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Wconversion", "-Wshadow", "-Werror",
             "-ffreestanding", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16",
             "-mgeneral-regs-only", level, f"-I{C_DIR}",
             "-c", str(C_DIR / f"{unit}.c"), "-o", str(obj)],
            check=True, capture_output=True, text=True,
        )  # fmt: skip
        return obj

    def symbols(obj: Path, which: str) -> set[str]:
        out = subprocess.run(
            ["arm-none-eabi-nm", which, str(obj)], check=True, capture_output=True, text=True
        )
        return {line.split()[-1] for line in out.stdout.splitlines() if line.strip()}

    obj = build(name)
    firmware: set[str] = set()
    if name == "device":  # the firmware's own units, and nothing else
        for unit in ("protocol", "control"):
            firmware |= symbols(build(unit), "--defined-only")
    foreign = sorted(symbols(obj, "-u") - firmware)
    assert foreign == [], f"{name}.c calls what a freestanding build does not have: {foreign}"
    disassembly = subprocess.run(
        ["arm-none-eabi-objdump", "-d", str(obj)], check=True, capture_output=True, text=True
    ).stdout
    assert not FLOAT_INSTRUCTION.search(disassembly)


def test_built_with_sanitizers_every_test_here_passes(tmp_path: Path) -> None:
    """This file's tests again, on a build under UndefinedBehaviorSanitizer and AddressSanitizer that
    aborts on the first finding, without Python's ``-fwrapv`` (signed overflow is undefined again):
    no undefined behaviour, no access out of bounds, on every input the tests draw."""
    rerun_sanitized(tmp_path, __file__, "-k", "not test_built_")
