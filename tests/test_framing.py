"""COBS framing and the streaming deframer under noise, truncation, bit flips, insertions and
deletions: it never raises, never yields a damaged frame, and resynchronises within one frame."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol.crc import crc16_seed
from protocol.errors import FramingError
from protocol.framing import (
    MAX_PAYLOAD,
    Deframer,
    Frame,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
)
from protocol.messages import SCHEMA_FINGERPRINT, Hello

SEED = crc16_seed(SCHEMA_FINGERPRINT)


@given(st.binary(max_size=1000))
def test_cobs_round_trip_and_no_zeros(data: bytes) -> None:
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data
    assert len(encoded) <= len(data) + 1 + len(data) // 254 + 1


def test_cobs_reference_vectors() -> None:  # from the COBS paper / Wikipedia's table
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    assert cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255)) + b"\x01"


@pytest.mark.parametrize("bad", [b"\x05\x01\x02", b"\x02\x00", b"\x00"])
def test_cobs_decode_rejects(bad: bytes) -> None:
    with pytest.raises(FramingError):
        cobs_decode(bad)


frames = st.builds(
    Frame, st.integers(3, 0x3F), st.integers(0, 31), st.binary(max_size=MAX_PAYLOAD)
)  # ids 3.. use the schema seed


def wire(frame: Frame) -> bytes:
    return encode_frame(frame.msg_id, frame.node_id, frame.payload, SEED)


@given(st.lists(frames, max_size=20), st.integers(1, 64))
def test_clean_stream_in_any_chunking(sent: list[Frame], chunk: int) -> None:
    data = b"".join(wire(f) for f in sent)
    deframer = Deframer(SEED)
    got = []
    for i in range(0, len(data), chunk):
        got += deframer.feed(data[i : i + chunk])
    assert got == sent
    assert deframer.bad_frames == 0 and deframer.dropped_bytes == 0


@given(st.binary(max_size=4000))
def test_random_bytes_never_raise(noise: bytes) -> None:
    deframer = Deframer(SEED)
    for frame in deframer.feed(noise):  # whatever comes out passed COBS, length and CRC checks
        assert decode_frame(wire(frame)[:-1], SEED) == frame


damage = st.sampled_from(["flip", "truncate", "insert", "delete", "garbage"])


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(st.lists(frames, min_size=3, max_size=12), st.data())
def test_damage_is_confined_and_resynchronised(sent: list[Frame], data: st.DataObject) -> None:
    encoded = [bytearray(wire(f)) for f in sent]
    hit = data.draw(st.integers(0, len(sent) - 1), label="damaged frame")
    how = data.draw(damage, label="damage")
    target = encoded[hit]
    pos = data.draw(st.integers(0, len(target) - 1), label="position")
    if how == "flip":
        target[pos] ^= 1 << data.draw(st.integers(0, 7))
    elif how == "truncate":
        del target[pos:-1]  # the frame loses its tail, the delimiter survives
    elif how == "insert":
        target[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
    elif how == "delete":
        del target[pos]
    else:
        target[pos:pos] = data.draw(st.binary(min_size=1, max_size=200))
    deframer = Deframer(SEED)
    got = deframer.feed(b"".join(bytes(e) for e in encoded))
    assert all(g in sent for g in got), "nothing that was not sent comes out"
    intact_before = sent[:hit]
    assert got[: len(intact_before)] == intact_before
    # the frame after the damaged one may be lost with it (if the damage ate a delimiter);
    # every later frame arrives
    tail = sent[hit + 2 :]
    if tail:
        assert got[-len(tail) :] == tail


def test_oversized_garbage_is_bounded() -> None:
    deframer = Deframer(SEED)
    assert deframer.feed(b"\x01" * 100_000) == []
    assert len(deframer._buffer) < 100
    good = Frame(0x10, 1, b"\x01\x02")
    assert deframer.feed(b"\x00" + wire(good)) == [good]
    assert deframer.bad_frames >= 1 and deframer.dropped_bytes >= 100_000


def test_schema_mismatch_fails_crc_but_handshake_passes() -> None:
    other = crc16_seed(SCHEMA_FINGERPRINT ^ 0xDEADBEEF)
    ours = Deframer(SEED)
    assert ours.feed(encode_frame(0x10, 1, b"\x00" * 6, other)) == []
    assert isinstance(ours.last_error, FramingError) and "CRC" in str(ours.last_error)
    hello = Hello(1, 0xDEADBEEF, 7)
    assert ours.feed(encode_frame(hello.ID, 1, hello.encode(), other)) == [Frame(hello.ID, 1, hello.encode())]


def test_payload_limit() -> None:
    with pytest.raises(FramingError):
        encode_frame(0x10, 1, b"\x01" * (MAX_PAYLOAD + 1), SEED)
