"""CRC-16/MCRF4XX against its published check value and a bitwise reference written here."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from protocol.crc import crc16, crc16_seed


def bitwise_crc16_mcrf4xx(data: bytes, seed: int) -> int:
    """The textbook bit-at-a-time form: reflected input and output, polynomial 0x1021."""
    crc = seed
    for byte in data:
        for bit in range(8):
            mix = (crc ^ (byte >> bit)) & 1
            crc >>= 1
            if mix:
                crc ^= 0x8408  # 0x1021 reflected
    return crc


def test_check_value() -> None:
    assert crc16(b"123456789") == 0x6F91  # the catalogue's check value for CRC-16/MCRF4XX


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_table_equals_bitwise(data: bytes, seed: int) -> None:
    assert crc16(data, seed) == bitwise_crc16_mcrf4xx(data, seed)


def test_seed_folds_the_fingerprint() -> None:
    assert crc16_seed(0x12345678) == 0x1234 ^ 0x5678
    assert crc16(b"abc", crc16_seed(1)) != crc16(b"abc", crc16_seed(2))
