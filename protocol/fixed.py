"""Fixed-point wire fields: every physical value has an integer width, a unit and a scale.

``raw = round(value / scale)``, saturated to the field's range. The most negative raw value of a
signed field (the largest of an unsigned one) is reserved: NaN encodes to it, and a decoder meets
it only as "no value" — fields that may carry that (``nullable``) decode it to NaN, the others
reject it with :class:`~protocol.errors.DecodeError`. ±inf saturate like any large value.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from protocol.errors import DecodeError, EncodeError

__all__ = ["FieldKind", "Fixed", "Int"]

_EXACT = 2**50
_LIMITS = {
    "b": (-(2**7), 2**7 - 1), "B": (0, 2**8 - 1),
    "h": (-(2**15), 2**15 - 1), "H": (0, 2**16 - 1),
    "i": (-(2**31), 2**31 - 1), "I": (0, 2**32 - 1),
    "q": (-(2**63), 2**63 - 1), "Q": (0, 2**64 - 1),
}  # fmt: skip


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
        lo, hi = _LIMITS[self.code]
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
        if self.code not in _LIMITS or not (self.scale > 0 and math.isfinite(self.scale)):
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
        lo, hi = _LIMITS[self.code]
        return lo if self.signed else hi

    @property
    def raw_range(self) -> tuple[int, int]:
        """The raw values a finite number encodes to. 64-bit fields stop at ±2⁵⁰: ``raw / factor``
        and back is exact only while the rounding error of a double (≈ raw × 2⁻⁵²) stays below half
        a count, so that every raw value decodes and encodes back to itself."""
        lo, hi = _LIMITS[self.code]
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
