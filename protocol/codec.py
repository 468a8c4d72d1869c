"""Generated encoders and decoders for message layouts.

A message's layout is data (:class:`protocol.messages.Layout`); walking it field by field for every
message costs more than the whole pack. :func:`build_codec` therefore writes, once per message class,
straight-line Python for each joint count with the scales and limits inlined (the way
:mod:`dataclasses` writes ``__init__``). The fast path assumes finite, in-range values and is checked;
anything else falls back to :func:`slow_encode`, the reference semantics (saturation, NaN sentinel,
typed errors) that the generated code must agree with — a property test compares the two.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable
from typing import Any

from protocol.errors import DecodeError, EncodeError
from protocol.fixed import INT_RANGES, Fixed, Int, Kind, wire_kind

__all__ = ["build_codec", "slow_encode"]


def _full_range(kind: Fixed) -> tuple[int, int]:
    lo, hi = INT_RANGES[kind.code]
    return (lo + 1, hi) if kind.signed else (lo, hi - 1)


def _is_enum(kind: Kind) -> bool:
    return isinstance(kind, type) and issubclass(kind, enum.IntEnum)


def _is_flags(kind: Kind) -> bool:
    return isinstance(kind, type) and issubclass(kind, enum.IntFlag)


def _flag_mask(kind: type[enum.IntFlag]) -> int:
    mask = 0
    for member in kind:
        mask |= int(member)
    return mask


def encode_field(owner: str, name: str, kind: Kind, value: Any) -> int:
    """Reference conversion of one value to its raw integer (saturating for physical fields)."""
    label = f"{owner}.{name}"
    if isinstance(kind, Fixed):
        return kind.encode(value)
    if _is_enum(kind) and value not in {int(m) for m in kind}:  # type: ignore[union-attr]
        raise EncodeError(f"{label}: {value!r} is not a {kind.__name__}")  # type: ignore[union-attr]
    if _is_flags(kind) and isinstance(value, int) and value & ~_flag_mask(kind):  # type: ignore[arg-type]
        raise EncodeError(f"{label}: {value!r} sets bits {kind.__name__} does not define")  # type: ignore[union-attr]
    wire = wire_kind(kind)
    assert isinstance(wire, Int)
    return wire.check(label, value.value if isinstance(value, enum.Enum) else value)


def slow_encode(msg: Any, header: Any, joints: Any, max_joints: int) -> bytes:
    """Reference encoder: field by field, every check explicit."""
    owner = type(msg).__name__
    raws = [encode_field(owner, name, kind, getattr(msg, name)) for name, kind in header.items]
    fmt = "<" + "".join(wire_kind(k).code for _, k in header.items)
    if joints is not None:
        columns = [getattr(msg, name) for name, _ in joints.items]
        try:
            count = len(columns[0])
            equal = all(len(c) == count for c in columns)
        except TypeError:
            raise EncodeError(f"{owner}: per-joint fields must be sequences") from None
        if not 1 <= count <= max_joints or not equal:
            raise EncodeError(
                f"{owner}: per-joint fields need 1..{max_joints} values each, all of one length"
            )
        for j in range(count):
            raws.extend(
                encode_field(owner, name, kind, col[j])
                for (name, kind), col in zip(joints.items, columns, strict=True)
            )
        fmt += "".join(wire_kind(k).code for _, k in joints.items) * count
    return struct.pack(fmt, *raws)


def build_codec(
    cls: type, header: Any, joints: Any, max_joints: int
) -> tuple[Callable[..., bytes], Callable[..., Any]]:
    """Generate ``encode(self) -> bytes`` and ``decode(cls, payload) -> message`` for a message class."""
    owner = cls.__name__
    env: dict[str, Any] = {
        "_struct_error": struct.error, "DecodeError": DecodeError, "_nan": math.nan,
        "_slow": lambda msg: slow_encode(msg, header, joints, max_joints),
    }  # fmt: skip
    head_items = list(header.items)
    joint_items = list(joints.items) if joints is not None else []
    counts = range(1, max_joints + 1) if joints is not None else [0]

    def raw_expr(kind: Kind, value: str, checks: list[str], k: str) -> str:
        """Expression turning ``value`` into a raw integer; appends the checks it needs."""
        if isinstance(kind, Fixed):
            lo, hi = kind.raw_range
            checks.append(f"{lo} <= {k} <= {hi}")
            return f"round({value} * {kind.factor!r})"
        lo, hi = INT_RANGES[wire_kind(kind).code]
        if _is_enum(kind):
            env[f"_members_{k}"] = frozenset(int(m) for m in kind)  # type: ignore[union-attr]
            checks.append(f"{k} in _members_{k}")
        elif _is_flags(kind):
            checks.append(f"not {k} & {~_flag_mask(kind)}")  # type: ignore[arg-type]
        checks.append(f"{lo} <= {k} <= {hi}")
        checks.append(f"{k}.__class__ is not bool")
        return value

    # --- encode ---
    lines = ["def encode(self):"]
    lines += [f"    h{i} = self.{name}" for i, (name, _) in enumerate(head_items)]
    lines += [f"    c{i} = self.{name}" for i, (name, _) in enumerate(joint_items)]
    lines.append("    try:")
    if joints is not None:
        lines.append("        n = len(c0)")
    for n in counts:
        indent = "        " + ("    " if joints is not None else "")
        if joints is not None:
            same = "".join(f" and len(c{i}) == {n}" for i in range(1, len(joint_items)))
            lines.append(f"        if n == {n}{same}:")
        checks: list[str] = []
        exprs = []
        for i, (_, kind) in enumerate(head_items):
            var = f"a{i}"
            lines.append(f"{indent}{var} = {raw_expr(kind, f'h{i}', checks, var)}")
            exprs.append(var)
        for j in range(n):
            for i, (_, kind) in enumerate(joint_items):
                var = f"b{j}_{i}"
                lines.append(f"{indent}{var} = {raw_expr(kind, f'c{i}[{j}]', checks, var)}")
                exprs.append(var)
        fmt = "<" + "".join(wire_kind(k).code for _, k in head_items) + "".join(
            wire_kind(k).code for _, k in joint_items) * n  # fmt: skip
        env[f"_pack{n}"] = struct.Struct(fmt).pack
        lines.append(f"{indent}if {' and '.join(checks) if checks else 'True'}:")
        lines.append(f"{indent}    return _pack{n}({', '.join(exprs)})")
    lines.append("    except (TypeError, ValueError, OverflowError, IndexError, _struct_error):")
    lines.append("        pass")
    lines.append("    return _slow(self)")

    # --- decode ---
    dlines = ["def decode(cls, payload):", "    size = len(payload)"]
    for n in counts:
        fmt = "<" + "".join(wire_kind(k).code for _, k in head_items) + "".join(
            wire_kind(k).code for _, k in joint_items) * n  # fmt: skip
        unpacker = struct.Struct(fmt)
        env[f"_unpack{n}"] = unpacker.unpack
        names = [f"r{i}" for i in range(len(head_items))] + [
            f"s{j}_{i}" for j in range(n) for i in range(len(joint_items))
        ]
        dlines.append(f"    if size == {unpacker.size}:")
        dlines.append(f"        {', '.join(names)}{',' if len(names) == 1 else ''} = _unpack{n}(payload)")
        values = []
        for i, (name, kind) in enumerate(head_items):
            values.append(_decode_expr(env, owner, name, kind, f"r{i}", dlines))
        for i, (name, kind) in enumerate(joint_items):
            parts = [_decode_expr(env, owner, name, kind, f"s{j}_{i}", dlines) for j in range(n)]
            values.append("(" + ", ".join(parts) + ("," if n == 1 else "") + ")")
        dlines.append(f"        return cls({', '.join(values)})")
    if joints is not None:
        sizes = f"{struct.calcsize(header.format)} + n×{struct.calcsize(joints.format)}, n = 1..{max_joints}"
    else:
        sizes = f"{struct.calcsize(header.format)}"
    dlines.append(f"    raise DecodeError(f'{owner}: payload of {{size}} bytes, expected {sizes}')")

    source = "\n".join(lines) + "\n\n" + "\n".join(dlines) + "\n"
    exec(compile(source, f"<codec {owner}>", "exec"), env)
    return env["encode"], env["decode"]


def _decode_expr(env: dict[str, Any], owner: str, name: str, kind: Kind, raw: str, out: list[str]) -> str:
    label = f"{owner}.{name}"
    if isinstance(kind, Fixed) and kind.raw_range != _full_range(kind):
        lo, hi = kind.raw_range
        out.append(f"        if not ({lo} <= {raw} <= {hi} or {raw} == {kind.sentinel}):")
        out.append(f"            raise DecodeError(f'{label}: raw value {{{raw}}} outside [{lo}, {hi}]')")
    if isinstance(kind, Fixed):
        if kind.nullable:
            return f"(_nan if {raw} == {kind.sentinel} else {raw} / {kind.factor!r})"
        out.append(f"        if {raw} == {kind.sentinel}:")
        out.append(
            f"            raise DecodeError({label + ': the reserved no-value code is not allowed here'!r})"
        )
        return f"{raw} / {kind.factor!r}"
    if _is_enum(kind):
        key = f"_enum_{owner}_{name}"
        env[key] = {int(m): m for m in kind}  # type: ignore[union-attr]
        out.append(f"        if {raw} not in {key}:")
        out.append(f"            raise DecodeError(f'{label}: {{{raw}}} is not a {kind.__name__}')")  # type: ignore[union-attr]
        return f"{key}[{raw}]"
    if _is_flags(kind):
        key = f"_flags_{owner}_{name}"
        env[key] = kind
        mask = ~_flag_mask(kind)  # type: ignore[arg-type]
        out.append(f"        if {raw} & {mask}:")
        out.append(f"            raise DecodeError(f'{label}: reserved bits set in {{{raw}:#x}}')")
        return f"{key}({raw})"
    return raw
