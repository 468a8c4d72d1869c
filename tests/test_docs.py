"""docs/PROTOCOL.md against the code: the generated sections are current, and every worked example
frame, read back from the document's hex, decodes with our deframer and CAN reassembler to the
message shown."""

from __future__ import annotations

import re

from protocol.can_mapping import CanReassembler
from protocol.crc import crc16_seed
from protocol.docgen import DOCUMENT, EXAMPLES, SECTIONS, render
from protocol.framing import Deframer
from protocol.messages import SCHEMA_FINGERPRINT, decode

SEED = crc16_seed(SCHEMA_FINGERPRINT)


def test_generated_sections_are_current() -> None:
    text = DOCUMENT.read_text(encoding="utf-8")
    assert render(text) == text, "stale: run python -m protocol.docgen"
    for name in SECTIONS:
        assert f"<!-- BEGIN GENERATED: {name} -->" in text


def test_worked_examples_decode_from_the_document() -> None:
    text = DOCUMENT.read_text(encoding="utf-8")
    section = text.split("<!-- BEGIN GENERATED: examples -->")[1]
    blocks = re.findall(r"^\*\*(.+?)\*\* — `.+?`\n\n```\n(.*?)```", section, re.S | re.M)
    assert len(blocks) == len(EXAMPLES)
    for (title, block), (expected_title, message) in zip(blocks, EXAMPLES, strict=True):
        assert title == expected_title
        lines = dict(re.findall(r"^(payload|serial frame)\s+(.+)$", block, re.M))
        assert bytes.fromhex(lines["payload"]) == message.encode()
        (frame,) = Deframer(SEED).feed(bytes.fromhex(lines["serial frame"]))
        assert decode(frame.msg_id, frame.payload) == message
        reassembler = CanReassembler(SEED)
        results = [
            reassembler.feed(int(arb, 16), bytes.fromhex(data))
            for arb, data in re.findall(r"^CAN\s+(0x[0-9a-f]+)\s+(.+)$", block, re.M)
        ]
        assert results[-1] is not None and results[-1][1] == message
