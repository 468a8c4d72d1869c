"""Fixed-point wire fields: every physical value has an integer width, a unit and a scale.

``raw = round(value / scale)``, saturated to the field's range. The most negative raw value of a
signed field (the largest of an unsigned one) is reserved: NaN encodes to it, and a decoder meets
it only as "no value" — fields that may carry that (``nullable``) decode it to NaN, the others
reject it with :class:`~protocol.errors.DecodeError`. ±inf saturate like any large value.
"""

from __future__ import annotations

import enum
import math
import struct
from dataclasses import dataclass
from typing import Any

from protocol.errors import DecodeError, EncodeError

__all__ = ["INT_RANGES", "FieldKind", "Fixed", "Int", "Kind", "Layout", "wire_kind"]

_EXACT = 2**50
INT_RANGES: dict[str, tuple[int, int]] = {
    "b": (-(2**7), 2**7 - 1), "B": (0, 2**8 - 1),
    "h": (-(2**15), 2**15 - 1), "H": (0, 2**16 - 1),
    "i": (-(2**31), 2**31 - 1), "I": (0, 2**32 - 1),
    "q": (-(2**63), 2**63 - 1), "Q": (0, 2**64 - 1),
}  # fmt: skip
"""The integer range of every ``struct`` code a field may use: ``code → (lowest, highest)``."""


@dataclass(frozen=True, slots=True)
class Int:
    """A plain integer field (a count, a sequence number, an enum or a bit set); never saturates."""

    code: str
    unit: str = ""

    @property
    def bits(self) -> int:
        return struct.calcsize(self.code) * 8

    @property
    def signed(self) -> bool:
        return self.code.islower()

    def check(self, name: str, value: int) -> int:
        lo, hi = INT_RANGES[self.code]
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise EncodeError(f"{name}: {value!r} is not an integer in [{lo}, {hi}]")
        return value


@dataclass(frozen=True, slots=True)
class Fixed:
    """A physical value as a scaled integer: ``value = raw × scale`` in ``unit``."""

    code: str
    scale: float
    unit: str
    nullable: bool = False

    def __post_init__(self) -> None:
        if self.code not in INT_RANGES or not (self.scale > 0 and math.isfinite(self.scale)):
            raise ValueError(f"bad fixed-point field {self.code!r} × {self.scale!r}")

    @property
    def bits(self) -> int:
        return struct.calcsize(self.code) * 8

    @property
    def signed(self) -> bool:
        return self.code.islower()

    @property
    def factor(self) -> float:
        """Counts per unit, 1 / scale; an exact integer for decimal scales (1e-6 → 1000000.0), so that
        ``raw / factor`` is the double nearest the exact decimal value."""
        inverse = 1.0 / self.scale
        return float(round(inverse)) if abs(inverse - round(inverse)) < 1e-6 else inverse

    @property
    def sentinel(self) -> int:
        """The reserved raw value NaN encodes to."""
        lo, hi = INT_RANGES[self.code]
        return lo if self.signed else hi

    @property
    def raw_range(self) -> tuple[int, int]:
        """The raw values a finite number encodes to. 64-bit fields stop at ±2⁵⁰: ``raw / factor``
        and back is exact only while the rounding error of a double (≈ raw × 2⁻⁵²) stays below half
        a count, so that every raw value decodes and encodes back to itself."""
        lo, hi = INT_RANGES[self.code]
        lo, hi = (lo + 1, hi) if self.signed else (lo, hi - 1)
        return max(lo, -_EXACT), min(hi, _EXACT)

    @property
    def value_range(self) -> tuple[float, float]:
        lo, hi = self.raw_range
        return lo * self.scale, hi * self.scale

    def encode(self, value: float) -> int:
        """Saturating conversion to raw; NaN gives the sentinel."""
        lo, hi = self.raw_range
        try:
            return min(max(round(value * self.factor), lo), hi)
        except (ValueError, OverflowError):  # NaN or ±inf
            if value != value:
                return self.sentinel
            return hi if value > 0 else lo
        except TypeError:
            raise EncodeError(f"{value!r} is not a number") from None

    def decode(self, raw: int, name: str = "value") -> float:
        if raw == self.sentinel:
            if self.nullable:
                return math.nan
            raise DecodeError(f"{name}: the reserved 'no value' code is not allowed here")
        lo, hi = self.raw_range
        if not lo <= raw <= hi:
            raise DecodeError(f"{name}: raw value {raw} outside [{lo}, {hi}]")
        return raw / self.factor


FieldKind = Int | Fixed


Kind = FieldKind | type[enum.IntEnum] | type[enum.IntFlag]
"""What a layout's field may be: a plain or fixed-point integer, an enum or a flag set."""


def wire_kind(kind: Kind) -> FieldKind:
    """The integer wire field behind a kind. An enum is one unsigned byte; a flag set is the narrowest
    unsigned integer that holds all its bits (u8, u16 or u32)."""
    if isinstance(kind, Int | Fixed):
        return kind
    if issubclass(kind, enum.IntFlag):
        mask = 0
        for member in kind:
            mask |= int(member)
        return Int("B" if mask <= 0xFF else "H" if mask <= 0xFFFF else "I")
    return Int("B")


@dataclass(frozen=True, slots=True)
class Layout:
    """An ordered list of (field name, kind): one little-endian ``struct`` record."""

    items: tuple[tuple[str, Kind], ...]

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
        return INT_RANGES[wire_kind(dict(self.items)[name]).code][1]
