"""Integer arithmetic of a 32-bit MCU, on Python ints.

Conventions: ``Qn`` means value = raw / 2ⁿ. Products of two int32 are exact in 64 bits (as
``(int64_t)a * b`` in C), shifts are arithmetic (``>>`` floors, like ARM ASR), and results are
saturated to int32 (like ``__SSAT``) unless a function says it wraps. Integer division truncates
toward zero, as C's ``/`` does (Python's ``//`` floors; :func:`div` corrects it).

Sine and cosine come from a 1024-entry Q30 table with linear interpolation, indexed by a Q32
fraction of a turn (a "binary angle": wraps for free in 32 bits). Error bound, proven by test:
h²/8 with h = 2π/1024 (4.71e-6) plus 2⁻²⁹ of rounding, i.e. |error| ≤ 4.8e-6.
"""

from __future__ import annotations

from firmware_sim.firmware.sine_table import SIN_TABLE_Q30

__all__ = [
    "INT32_MAX", "INT32_MIN", "SIN_ERROR_BOUND_Q30", "SIN_TABLE", "angle_to_turn", "cos_q30", "div", "mul",
    "sat16", "sat32", "sin_q30", "wrap32", "wrap64",
]  # fmt: skip

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
INT16_MIN, INT16_MAX = -(2**15), 2**15 - 1
TABLE_BITS = 10
SIN_ERROR_BOUND_Q30 = 5154  # 4.8e-6 in Q30: the table sine's proven error bound

SIN_TABLE = SIN_TABLE_Q30  # round(sin(2πk/1024)·2³⁰), k = 0..1024 (the last entry closes the turn)


def wrap32(x: int) -> int:
    """Two's-complement wrap to int32 (what a C cast does)."""
    return ((x + 0x80000000) & 0xFFFFFFFF) - 0x80000000


def wrap64(x: int) -> int:
    return ((x + 0x8000000000000000) & 0xFFFFFFFFFFFFFFFF) - 0x8000000000000000


def sat32(x: int) -> int:
    return INT32_MIN if x < INT32_MIN else INT32_MAX if x > INT32_MAX else x


def sat16(x: int) -> int:
    return INT16_MIN if x < INT16_MIN else INT16_MAX if x > INT16_MAX else x


def mul(a: int, b: int, shift: int) -> int:
    """``sat32((int64)a * b >> shift)`` for int32 operands."""
    p = (a * b) >> shift
    return INT32_MIN if p < INT32_MIN else INT32_MAX if p > INT32_MAX else p


def div(a: int, b: int) -> int:
    """C integer division: truncates toward zero. Raises ZeroDivisionError for b == 0."""
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b > 0) else -q


def angle_to_turn(angle_q28: int, inv_2pi_q30: int) -> int:
    """A Q28 angle in radians → a Q32 fraction of a turn (wrapped to [0, 2³²))."""
    return ((angle_q28 * inv_2pi_q30) >> 26) & 0xFFFFFFFF


def sin_q30(turn: int) -> int:
    """sin of a Q32 turn, Q30."""
    index = turn >> 22
    frac = turn & 0x3FFFFF
    a = SIN_TABLE[index]
    return a + (((SIN_TABLE[index + 1] - a) * frac) >> 22)


def cos_q30(turn: int) -> int:
    """cos of a Q32 turn, Q30."""
    return sin_q30((turn + 0x40000000) & 0xFFFFFFFF)
