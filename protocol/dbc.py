"""The DBC description of the CAN mapping, generated from the message definitions.

``python -m protocol.dbc [--node N] [--output FILE]`` writes it; the committed
``protocol/data/armsim.dbc`` (node 1) is checked against this generator by the tests, so the file
cannot drift from the code. Identifiers are ``frame type << 5 | node``: the file is for one node,
and ``--node N`` writes it for another. Segmented messages appear as their 8-byte segment frame
(header and a 7-byte chunk; every segment is 8 bytes on the bus, the last padded with zeros), and
the message the segments reassemble to is described field by field in the frame's comment: a DBC
cannot describe a signal spread over several frames.
"""

from __future__ import annotations

import argparse
import enum
import sys
from collections.abc import Iterable
from pathlib import Path

from protocol.can_mapping import JOINT_FRAME_BASE, can_id, frame_kind
from protocol.crc import crc16_seed
from protocol.fixed import INT_RANGES, Fixed, Int, wire_kind
from protocol.messages import MAX_JOINTS, SCHEMA_FINGERPRINT, Layout, Message, Setpoint, message_classes

__all__ = ["DEFAULT_DBC", "dbc_text"]

DEFAULT_DBC = Path(__file__).parent / "data" / "armsim.dbc"


def _fmt(value: float) -> str:
    return f"{value:.12g}"


def _signals(layout: Layout, receiver: str, start_byte: int = 0) -> Iterable[str]:
    offset = start_byte * 8
    for name, kind in layout.items:
        wire = wire_kind(kind)
        bits = wire.bits
        sign = "-" if wire.code.islower() else "+"
        if isinstance(kind, Fixed):
            factor, unit = kind.scale, kind.unit.replace("·", "*")  # DBC files are ASCII
            lo, hi = kind.value_range
        else:
            factor, unit = 1.0, getattr(wire, "unit", "")
            lo, hi = (float(v) for v in INT_RANGES[wire.code])
        span = f"[{_fmt(lo)}|{_fmt(hi)}]"
        yield f' SG_ {name} : {offset}|{bits}@1{sign} ({_fmt(factor)},0) {span} "{unit}" {receiver}'
        offset += bits


def _field_text(layout: Layout, start: int, relative: bool = False) -> list[str]:
    out, offset = [], start
    for name, kind in layout.items:
        wire = wire_kind(kind)
        where = f"+{offset}" if relative else f"{offset}"
        text = f"{name} {'i' if wire.signed else 'u'}{wire.bits} @{where}"
        if isinstance(kind, Fixed):
            text += f" x{_fmt(kind.scale)} {kind.unit.replace('·', '*')}"
            text += f" (no value = {kind.sentinel})" if kind.nullable else ""
        elif isinstance(kind, type) and issubclass(kind, enum.Enum):
            text += f" {kind.__name__}"
        out.append(text)
        offset += wire.bits // 8
    return out


def reassembled_text(cls: type[Message]) -> str:
    """The payload a segmented message reassembles to, field by field (byte offsets, little-endian)."""
    fields = _field_text(cls.HEADER, 0)
    text = ", ".join(fields)
    if cls.JOINTS is not None:
        record = _field_text(cls.JOINTS, 0, relative=True)
        text += (
            f"; then per joint j (1..{MAX_JOINTS} joints, the count given by the length) at "
            f"{cls.HEADER.size} + {cls.JOINTS.size}*j: {', '.join(record)}"
        )
    return text


def _nodes(cls: type[Message]) -> tuple[str, str]:
    return ("HOST", "DEVICE") if cls.DIRECTION == "host→device" else ("DEVICE", "HOST")


def dbc_text(node_id: int = 1) -> str:
    """The DBC file for a device at ``node_id``."""
    lines = ['VERSION ""', "", "NS_ :", "", "BS_:", "", "BU_: HOST DEVICE", ""]
    seed = crc16_seed(SCHEMA_FINGERPRINT)
    comments = [
        f'CM_ "armsim protocol, schema fingerprint 0x{SCHEMA_FINGERPRINT:08x}, for the device at node '
        f"{node_id}: every identifier is frame type << 5 | node id (node 0..31), so for node n subtract "
        f"{node_id} and add n, or generate the file with python -m protocol.dbc --node n. Setpoint latch "
        f"CRC seed 0x{seed:04x} = (fingerprint >> 16) XOR (fingerprint AND 0xFFFF). Little-endian "
        'throughout; DEVICE is the controller, HOST the planner.";'
    ]
    values: list[str] = []
    for cls in message_classes():
        sender, receiver = _nodes(cls)
        kind = frame_kind(cls.ID)
        arb = can_id(cls.ID, node_id)
        if kind == "single":
            lines.append(f"BO_ {arb} {cls.__name__}: {cls.HEADER.size} {sender}")
            lines.extend(_signals(cls.HEADER, receiver))
            values.extend(_value_tables(arb, cls.HEADER))
        elif kind == "setpoint":
            assert cls is Setpoint and cls.JOINTS is not None
            for joint in range(MAX_JOINTS):
                jarb = can_id(JOINT_FRAME_BASE + joint, node_id)
                lines.append(f"BO_ {jarb} SetpointJoint{joint}: {cls.JOINTS.size} {sender}")
                lines.extend(_signals(cls.JOINTS, receiver))
                lines.append("")
                comments.append(
                    f'CM_ BO_ {jarb} "Setpoint record of joint {joint}; committed by SetpointLatch.";'
                )
            latch = Layout.of(*cls.HEADER.items, ("crc", Int("H")))
            lines.append(f"BO_ {arb} SetpointLatch: {latch.size} {sender}")
            lines.extend(_signals(latch, receiver))
            comments.append(
                f'CM_ BO_ {arb} "Commits the joint records received since the last latch, as one '
                "Setpoint of as many joints, if crc matches: CRC-16/MCRF4XX (reflected poly 0x1021, no "
                f"final XOR) from seed 0x{seed:04x} over the records in joint order, then seq u16 and "
                'target_tick u32 (little-endian).";'
            )
        else:
            lines.append(f"BO_ {arb} {cls.__name__}Segment: 8 {sender}")
            lines.append(f' SG_ last : 0|3@1+ (1,0) [0|7] "" {receiver}')
            lines.append(f' SG_ index : 3|3@1+ (1,0) [0|7] "" {receiver}')
            lines.append(f' SG_ tag : 6|2@1+ (1,0) [0|3] "" {receiver}')
            lines.append(f' SG_ chunk : 8|56@1+ (1,0) [0|72057594037927935] "" {receiver}')
            comments.append(
                f'CM_ BO_ {arb} "Segment of {cls.__name__} ({cls.HEADER.size} bytes'
                + (f" + {cls.JOINTS.size} per joint" if cls.JOINTS else "")
                + "): byte 0 = tag:2 index:3 last:3, bytes 1..7 = the next 7 payload bytes (chunk, "
                "little-endian), the last segment padded with zeros. Segments 0..last of one tag, in "
                f'order, reassemble the payload: {reassembled_text(cls)}.";'
            )
        lines.append("")
    return "\n".join(lines + comments + [""] + values) + "\n"


def _value_tables(arb: int, layout: Layout) -> Iterable[str]:
    for name, kind in layout.items:
        if isinstance(kind, type) and issubclass(kind, enum.IntEnum) and not issubclass(kind, enum.IntFlag):
            pairs = " ".join(f'{int(m)} "{m.name}"' for m in kind)
            yield f"VAL_ {arb} {name} {pairs} ;"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m protocol.dbc", description=__doc__.splitlines()[0])
    parser.add_argument("--node", type=int, default=1, help="device node id (default 1)")
    parser.add_argument("--output", type=Path, default=None, help="write to FILE instead of stdout")
    args = parser.parse_args(argv)
    text = dbc_text(args.node)
    if args.output is None:
        sys.stdout.write(text)
    else:
        args.output.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
