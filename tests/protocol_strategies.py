"""Hypothesis strategies for protocol messages, derived from the layouts (nothing typed twice)."""

from __future__ import annotations

import enum
from typing import Any

from hypothesis import strategies as st

from protocol.fixed import INT_RANGES, Fixed, wire_kind
from protocol.messages import MAX_JOINTS, Message, message_classes


def raw_field(kind: Any) -> st.SearchStrategy[int]:
    """Raw wire integers a valid message can carry for a field."""
    if isinstance(kind, Fixed):
        lo, hi = kind.raw_range
        raw = st.integers(lo, hi)
        return st.one_of(raw, st.just(kind.sentinel)) if kind.nullable else raw
    if isinstance(kind, type) and issubclass(kind, enum.IntFlag):
        mask = 0
        for m in kind:
            mask |= int(m)
        return st.integers(0, mask).map(lambda v: v & mask)
    if isinstance(kind, type) and issubclass(kind, enum.IntEnum):
        return st.sampled_from([int(m) for m in kind])
    lo, hi = INT_RANGES[wire_kind(kind).code]
    return st.integers(lo, hi)


@st.composite
def raw_payloads(draw: Any, cls: type[Message]) -> bytes:
    """A valid payload of ``cls``, built from raw field values with struct."""
    import struct

    values = [draw(raw_field(k)) for _, k in cls.HEADER.items]
    fmt = cls.HEADER.format
    if cls.JOINTS is not None:
        n = draw(st.integers(1, MAX_JOINTS))
        for _ in range(n):
            values += [draw(raw_field(k)) for _, k in cls.JOINTS.items]
        fmt += cls.JOINTS.format[1:] * n
    return struct.pack(fmt, *values)


def any_float() -> st.SearchStrategy[float]:
    return st.floats(allow_nan=True, allow_infinity=True, width=64)


def physical(kind: Any) -> st.SearchStrategy[Any]:
    """Values a caller may pass for a field, in range or not (physical fields saturate)."""
    if isinstance(kind, Fixed):
        lo, hi = kind.value_range
        return st.one_of(st.floats(lo, hi), any_float())
    return raw_field(kind)


@st.composite
def messages(draw: Any, cls: type[Message] | None = None) -> Message:
    """A message built from decoded raw values: exactly representable, so it round-trips exactly."""
    cls = cls or draw(st.sampled_from(message_classes()))
    return cls.decode(draw(raw_payloads(cls)))
