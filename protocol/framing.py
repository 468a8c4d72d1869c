"""Serial framing: COBS-encoded (header, payload, CRC-16) between 0x00 delimiters.

A frame on the wire::

    COBS( msg_id:u8  node_id:u8  payload[0..MAX_PAYLOAD]  crc:u16 little-endian )  0x00

The CRC covers header and payload and is seeded with the schema fingerprint (:mod:`protocol.crc`),
except for the handshake messages (Hello, DeviceInfo), which use the standard seed 0xFFFF so that
peers of different schemas can still exchange them and refuse each other clearly.
COBS (Cheshire & Baker 1999) removes every 0x00 from the frame at a cost of one byte plus one per
254, so 0x00 only ever delimits: damage is confined to the frames it touches and the receiver
resynchronises at the next delimiter. :class:`Deframer` does no I/O: bytes in, frames out.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.crc import crc16
from protocol.errors import FramingError
from protocol.messages import HANDSHAKE_IDS

__all__ = [
    "MAX_PAYLOAD", "MAX_WIRE_FRAME", "Deframer", "Frame", "cobs_decode", "cobs_encode", "decode_frame",
    "encode_frame", "frame_seed",
]  # fmt: skip

MAX_PAYLOAD = 64
_MIN_FRAME = 2 + 2  # header and CRC
MAX_WIRE_FRAME = 1 + (2 + MAX_PAYLOAD + 2) + 1 + 1  # COBS overhead (≤ 254 bytes: one code byte) + delimiter


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing: the result holds no 0x00."""
    out = bytearray()
    for block in data.split(b"\x00"):
        while len(block) >= 254:
            out.append(255)
            out += block[:254]
            block = block[254:]
        out.append(len(block) + 1)
        out += block
    # A final block of exactly 254 bytes is followed by an empty one; the trailing 0x01 it leaves is
    # harmless and decodes to nothing.
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises :class:`FramingError` on an impossible encoding."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FramingError("COBS data contains 0x00")
        end = i + code
        if end > n:
            raise FramingError("COBS block runs past the end of the frame")
        block = data[i + 1 : end]
        if 0 in block:
            raise FramingError("COBS data contains 0x00")
        out += block
        i = end
        if code < 255 and i < n:
            out.append(0)
    return bytes(out)


@dataclass(frozen=True, slots=True)
class Frame:
    """A frame that passed every check: its message id, the sender's node id and the payload."""

    msg_id: int
    node_id: int
    payload: bytes


def frame_seed(msg_id: int, seed: int) -> int:
    """The CRC seed of a message id: the schema's, or 0xFFFF for the handshake messages."""
    return 0xFFFF if msg_id in HANDSHAKE_IDS else seed


def encode_frame(msg_id: int, node_id: int, payload: bytes, seed: int) -> bytes:
    """One frame ready for the wire, delimiter included; ``seed`` is the schema's CRC seed."""
    if len(payload) > MAX_PAYLOAD:
        raise FramingError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    body = bytes((msg_id, node_id)) + payload
    crc = crc16(body, frame_seed(msg_id, seed))
    return cobs_encode(body + bytes((crc & 0xFF, crc >> 8))) + b"\x00"


def decode_frame(wire: bytes, seed: int) -> Frame:
    """Check and unwrap one frame (without its delimiter); raises :class:`FramingError`."""
    if len(wire) > MAX_WIRE_FRAME - 1:
        raise FramingError(f"frame of {len(wire)} bytes is longer than any valid frame")
    body = cobs_decode(wire)
    if len(body) < _MIN_FRAME:
        raise FramingError(f"frame of {len(body)} bytes is shorter than header and CRC")
    crc = body[-2] | (body[-1] << 8)
    if crc16(body[:-2], frame_seed(body[0], seed)) != crc:
        raise FramingError("CRC mismatch (damaged frame, or built from another schema)")
    return Frame(body[0], body[1], bytes(body[2:-2]))


class Deframer:
    """Streaming deframer: ``feed(bytes) -> list[Frame]``; never raises on bad input.

    Damaged frames are dropped and counted (``bad_frames``, ``dropped_bytes``); the deframer
    resynchronises at the next 0x00. A run of bytes longer than any valid frame is discarded as it
    arrives, so memory stays bounded whatever the input.
    """

    def __init__(self, seed: int) -> None:
        self._seed = seed
        self._buffer = bytearray()
        self._overflow = False
        self.frames = 0
        self.bad_frames = 0
        self.dropped_bytes = 0
        self.last_error: FramingError | None = None

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        out: list[Frame] = []
        start = 0
        data = bytes(data)
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                self._append(data[start:])
                return out
            self._append(data[start:end])
            chunk, overflow = bytes(self._buffer), self._overflow
            self._buffer.clear()
            self._overflow = False
            start = end + 1
            if overflow:
                continue
            if not chunk:  # back-to-back delimiters: an idle line, not an error
                continue
            try:
                out.append(decode_frame(chunk, self._seed))
                self.frames += 1
            except FramingError as exc:
                self.bad_frames += 1
                self.dropped_bytes += len(chunk) + 1
                self.last_error = exc

    def _append(self, part: bytes) -> None:
        if self._overflow:
            self.dropped_bytes += len(part)
            return
        self._buffer += part
        if len(self._buffer) > MAX_WIRE_FRAME - 1:
            self.bad_frames += 1
            self.dropped_bytes += len(self._buffer)
            self._buffer.clear()
            self._overflow = True
            self.last_error = FramingError("frame longer than any valid frame")
