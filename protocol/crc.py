"""CRC-16/MCRF4XX (MAVLink's X.25 checksum): reflected polynomial 0x1021, no final XOR.

The protocol seeds it with the schema fingerprint instead of 0xFFFF (MAVLink's CRC_EXTRA idea):
a frame built from other message definitions fails the check instead of decoding to wrong values.
"""

from __future__ import annotations

__all__ = ["crc16", "crc16_seed"]


def _table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _table()


def crc16(data: bytes | bytearray | memoryview, seed: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX of ``data`` starting from ``seed`` (0xFFFF gives the standard check 0x6F91)."""
    crc = seed
    table = _TABLE
    for byte in data:
        crc = (crc >> 8) ^ table[(crc ^ byte) & 0xFF]
    return crc


def crc16_seed(fingerprint: int) -> int:
    """The CRC seed for a 32-bit schema fingerprint: its two halves XORed."""
    return ((fingerprint >> 16) ^ fingerprint) & 0xFFFF
