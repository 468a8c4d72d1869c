"""How messages travel on classic CAN: 11-bit identifiers, 8-byte frames, no I/O.

Identifier: ``type << 5 | node_id`` — 6 bits of frame type (lower wins arbitration), 5 bits of the
device's node id (0..31), whichever side sends. Three kinds of frame:

- **single** — a message whose payload fits 8 bytes goes as it is, type = its message id.
- **setpoint pair** — a :class:`~protocol.messages.Setpoint` goes as one frame per joint (type
  ``0x18 + joint``: the joint record, position, velocity and torque, 8 bytes) followed by a latch
  frame (type ``0x10``: seq u16, target_tick u32, crc u16). The device keeps the joint records it has
  seen since the last latch and commits them only if the latch's CRC — CRC-16/MCRF4XX seeded with
  the schema fingerprint, over the joint records in joint order and then seq and target_tick —
  matches; a lost, stale, reordered or damaged record therefore never reaches the FIFO.
- **segmented** — a longer message goes in up to 8 frames of the message's own type, each of 8
  bytes. Byte 0 is the segment header ``tag:2 | index:3 | last:3`` (tag counts transfers mod 4,
  index counts segments from 0, last is the index of the final segment); bytes 1..7 carry 7 payload
  bytes each, the final frame what is left padded with zeros. A transfer is complete when segment
  ``last`` arrives after 0..last-1 of the same tag in order; anything else discards it. The payload's
  length is the only valid length of the message that needs ``last + 1`` segments (unique, since
  every per-joint record is at least 7 bytes); a final frame cut short of 8 bytes is accepted too.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from protocol.crc import crc16
from protocol.errors import DecodeError, EncodeError
from protocol.messages import MAX_JOINTS, REGISTRY, Message, Setpoint, decode

__all__ = [
    "JOINT_FRAME_BASE", "LATCH_FORMAT", "MAX_NODE_ID", "MAX_SEGMENTS", "SEGMENT_DATA", "CanReassembler",
    "can_id", "frame_kind", "payload_sizes", "split_id", "to_frames",
]  # fmt: skip

MAX_NODE_ID = 31
JOINT_FRAME_BASE = 0x18  # joint k's setpoint record travels as type 0x18 + k
LATCH_FORMAT = struct.Struct("<HIH")  # seq, target_tick, crc
SEGMENT_DATA = 7
MAX_SEGMENTS = 8


def can_id(frame_type: int, node_id: int) -> int:
    """The 11-bit identifier of a frame type for a node."""
    if not 0 <= frame_type <= 0x3F:
        raise EncodeError(f"frame type 0x{frame_type:x} does not fit 6 bits")
    if not 0 <= node_id <= MAX_NODE_ID:
        raise EncodeError(f"node id {node_id} outside 0..{MAX_NODE_ID}")
    return (frame_type << 5) | node_id


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(frame type, node id) of an 11-bit identifier."""
    return arbitration_id >> 5, arbitration_id & 0x1F


def frame_kind(msg_type: int) -> str:
    """ "single", "setpoint" or "segmented" for a registered message id."""
    cls = REGISTRY[msg_type]
    if cls is Setpoint:
        return "setpoint"
    largest = cls.HEADER.size + (cls.JOINTS.size * MAX_JOINTS if cls.JOINTS is not None else 0)
    return "single" if largest <= 8 else "segmented"


def payload_sizes(msg_type: int) -> tuple[int, ...]:
    """Every valid payload length of a registered message id (one per joint count)."""
    cls = REGISTRY[msg_type]
    if cls.JOINTS is None:
        return (cls.HEADER.size,)
    return tuple(cls.HEADER.size + n * cls.JOINTS.size for n in range(1, MAX_JOINTS + 1))


def _segments(size: int) -> int:
    return max(1, -(-size // SEGMENT_DATA))


def _check_registry() -> dict[int, str]:
    kinds = {}
    for msg_id, cls in REGISTRY.items():
        if JOINT_FRAME_BASE <= msg_id < JOINT_FRAME_BASE + MAX_JOINTS:
            raise ValueError(f"{cls.__name__}: id 0x{msg_id:02x} is a CAN setpoint joint frame type")
        kinds[msg_id] = frame_kind(msg_id)
        counts = [_segments(n) for n in payload_sizes(msg_id)]
        if kinds[msg_id] == "segmented" and (len(set(counts)) != len(counts) or max(counts) > MAX_SEGMENTS):
            raise ValueError(
                f"{cls.__name__}: its lengths {payload_sizes(msg_id)} do not map to distinct segment counts"
            )
    return kinds


_KINDS = _check_registry()
_SIZE_BY_SEGMENTS = {
    msg_id: {_segments(n): n for n in payload_sizes(msg_id)}
    for msg_id, kind in _KINDS.items()
    if kind == "segmented"
}
_JOINT = struct.Struct(Setpoint.JOINTS.format if Setpoint.JOINTS else "<ihh")
_HEAD = struct.Struct(Setpoint.HEADER.format)


def latch_crc(records: bytes, seq: int, target_tick: int, seed: int) -> int:
    return crc16(records + _HEAD.pack(seq, target_tick), seed)


def to_frames(message: Message, node_id: int, seed: int, tag: int = 0) -> list[tuple[int, bytes]]:
    """The (arbitration id, data) frames that carry ``message``; ``tag`` numbers segmented transfers."""
    msg_id = message.ID
    payload = message.encode()
    kind = _KINDS[msg_id]
    if kind == "single":
        return [(can_id(msg_id, node_id), payload)]
    if kind == "setpoint":
        head, records = payload[: _HEAD.size], payload[_HEAD.size :]
        seq, tick = _HEAD.unpack(head)
        size = _JOINT.size
        frames = [
            (can_id(JOINT_FRAME_BASE + j, node_id), records[j * size : (j + 1) * size])
            for j in range(len(records) // size)
        ]
        frames.append(
            (can_id(msg_id, node_id), LATCH_FORMAT.pack(seq, tick, latch_crc(records, seq, tick, seed)))
        )
        return frames
    chunks = [payload[i : i + SEGMENT_DATA] for i in range(0, len(payload), SEGMENT_DATA)]
    last = len(chunks) - 1
    if last >= MAX_SEGMENTS:
        raise EncodeError(
            f"{type(message).__name__}: {len(payload)} bytes need more than {MAX_SEGMENTS} segments"
        )
    arb = can_id(msg_id, node_id)
    chunks[-1] = chunks[-1].ljust(SEGMENT_DATA, b"\x00")
    return [(arb, bytes((((tag & 3) << 6) | (i << 3) | last,)) + chunk) for i, chunk in enumerate(chunks)]


@dataclass
class _Transfer:
    tag: int
    next_index: int
    last: int
    parts: list[bytes] = field(default_factory=list)


class CanReassembler:
    """Turns received frames back into messages; never raises on bad input.

    ``feed(arbitration_id, data)`` returns ``(node_id, message)`` once a message is complete, else
    ``None``. Frames that cannot be used are counted in ``bad_frames`` (with the reason of the last in
    ``last_error``); a setpoint whose latch does not match its joint records counts in
    ``bad_setpoints``.
    """

    def __init__(self, seed: int) -> None:
        self._seed = seed
        self._records: dict[int, dict[int, bytes]] = {}  # node → joint → record since the last latch
        self._transfers: dict[int, _Transfer] = {}  # arbitration id → transfer in progress
        self.messages = 0
        self.bad_frames = 0
        self.bad_setpoints = 0
        self.last_error: DecodeError | None = None

    def _bad(self, error: DecodeError) -> None:
        self.bad_frames += 1
        self.last_error = error

    def feed(self, arbitration_id: int, data: bytes) -> tuple[int, Message] | None:
        frame_type, node = split_id(arbitration_id)
        try:
            message = self._feed(arbitration_id, frame_type, node, bytes(data))
        except DecodeError as exc:
            self._bad(exc)
            return None
        if message is None:
            return None
        self.messages += 1
        return node, message

    def _feed(self, arb: int, frame_type: int, node: int, data: bytes) -> Message | None:
        if JOINT_FRAME_BASE <= frame_type < JOINT_FRAME_BASE + MAX_JOINTS:
            if len(data) != _JOINT.size:
                raise DecodeError(f"joint setpoint frame of {len(data)} bytes, expected {_JOINT.size}")
            self._records.setdefault(node, {})[frame_type - JOINT_FRAME_BASE] = data
            return None
        kind = _KINDS.get(frame_type)
        if kind is None:
            raise DecodeError(f"unknown CAN frame type 0x{frame_type:02x}")
        if kind == "single":
            return decode(frame_type, data)
        if kind == "setpoint":
            return self._latch(node, data)
        return self._segment(arb, frame_type, data)

    def _latch(self, node: int, data: bytes) -> Message | None:
        if len(data) != LATCH_FORMAT.size:
            raise DecodeError(f"setpoint latch of {len(data)} bytes, expected {LATCH_FORMAT.size}")
        seq, tick, crc = LATCH_FORMAT.unpack(data)
        held = self._records.pop(node, {})
        count = 0
        while count in held:
            count += 1
        records = b"".join(held[j] for j in range(count))
        if count == 0 or count != len(held) or latch_crc(records, seq, tick, self._seed) != crc:
            self.bad_setpoints += 1
            raise DecodeError(f"setpoint {seq}: latch does not match the joint records received")
        return Setpoint.decode(_HEAD.pack(seq, tick) + records)

    def _segment(self, arb: int, frame_type: int, data: bytes) -> Message | None:
        if not 2 <= len(data) <= 8:
            raise DecodeError(f"segment of {len(data)} bytes")
        header = data[0]
        tag, index, last = header >> 6, (header >> 3) & 7, header & 7
        transfer = self._transfers.get(arb)
        if index == 0:
            if transfer is not None:
                self._bad(DecodeError(f"type 0x{frame_type:02x}: transfer abandoned by a new one"))
            transfer = self._transfers[arb] = _Transfer(tag, 0, last)
        elif transfer is None or transfer.tag != tag or transfer.next_index != index or transfer.last != last:
            self._transfers.pop(arb, None)
            raise DecodeError(f"type 0x{frame_type:02x}: segment {index} out of order")
        if index < last and len(data) != 8:
            self._transfers.pop(arb, None)
            raise DecodeError(f"type 0x{frame_type:02x}: short segment {index} before the last")
        transfer.parts.append(data[1:])
        transfer.next_index += 1
        if index < last:
            return None
        del self._transfers[arb]
        payload = b"".join(transfer.parts)
        size = _SIZE_BY_SEGMENTS[frame_type].get(last + 1)
        if size is None or len(payload) < size:
            raise DecodeError(f"type 0x{frame_type:02x}: {len(payload)} bytes in {last + 1} segments")
        if any(payload[size:]):
            raise DecodeError(f"type 0x{frame_type:02x}: padding after the payload is not zero")
        return decode(frame_type, payload[:size])
