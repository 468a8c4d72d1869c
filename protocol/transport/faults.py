"""A seeded fault injector for either link: drops, duplicates, reorders, delays and corrupts.

The unit of damage is what the sender hands the link in one go — one serial frame (one ``write``)
or one CAN frame. Serial corruption flips bits in the bytes, delimiters included, so a frame may
also split or merge with its neighbour. CAN corruption destroys the frame: on a real bus the
receivers' CRC-15 check rejects it and raises an error frame, so corrupted data is never delivered
(``corrupted`` counts them). ``reorder`` holds a unit back behind the next 1..``max_hold`` units;
``delay`` holds it until :meth:`release` (the test's notion of "later").
"""

from __future__ import annotations

import random
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import can

__all__ = ["FaultPlan", "FaultyBus", "FaultyPort", "Impairer"]

U = TypeVar("U")


@dataclass(frozen=True, slots=True)
class FaultPlan:
    """Probabilities per unit (0..1) of each impairment, and the longest reordering."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay: float = 0.0
    corrupt: float = 0.0
    max_hold: int = 3

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder", "delay", "corrupt"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name}: probability {p!r} outside [0, 1]")
        if self.max_hold < 1:
            raise ValueError("max_hold must be at least 1")


@dataclass
class Impairer(Generic[U]):
    """The fault decisions, shared by both wrappers; ``corrupt(unit, rng)`` returns the damaged unit
    or ``None`` when damage destroys it."""

    plan: FaultPlan
    rng: random.Random
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("units", "dropped", "duplicated", "reordered", "delayed", "corrupted"), 0))  # fmt: skip
    _held: list[list[Any]] = field(default_factory=list)  # [units still to pass, unit]
    _delayed: list[U] = field(default_factory=list)

    def process(self, unit: U, corrupt: Any) -> list[U]:
        """The units to emit now, in order, for one unit handed to the link."""
        plan, rng, counts = self.plan, self.rng, self.counts
        counts["units"] += 1
        out: list[U] = []
        copies = 1
        if rng.random() < plan.drop:
            counts["dropped"] += 1
            copies = 0
        elif rng.random() < plan.duplicate:
            counts["duplicated"] += 1
            copies = 2
        for _ in range(copies):
            item: U = unit
            if rng.random() < plan.corrupt:
                counts["corrupted"] += 1
                damaged = corrupt(unit, rng)
                if damaged is None:
                    continue
                item = damaged
            if rng.random() < plan.delay:
                counts["delayed"] += 1
                self._delayed.append(item)
            elif rng.random() < plan.reorder:
                counts["reordered"] += 1
                self._held.append([rng.randint(1, plan.max_hold), item])
            else:
                out.append(item)
        released = []
        for entry in self._held:
            entry[0] -= 1
            if entry[0] <= 0:
                released.append(entry)
        for entry in released:
            self._held.remove(entry)
            out.append(entry[1])
        return out

    def release(self) -> list[U]:
        """Everything held back, in the order it was handed over."""
        out = self._delayed + [entry[1] for entry in self._held]
        self._delayed, self._held = [], []
        return out


def _flip_bits(data: bytes, rng: random.Random) -> bytes:
    damaged = bytearray(data)
    for _ in range(rng.randint(1, 3)):
        damaged[rng.randrange(len(damaged))] ^= 1 << rng.randrange(8)
    return bytes(damaged)


class FaultyPort:
    """Wraps a pyserial port; each ``write`` is one unit. Reads pass through untouched."""

    def __init__(self, port: Any, plan: FaultPlan, seed: int = 0) -> None:
        self.port = port
        self.impairer: Impairer[bytes] = Impairer(plan, random.Random(seed))

    def write(self, data: bytes) -> int:
        for unit in self.impairer.process(bytes(data), _flip_bits):
            self.port.write(unit)
        return len(data)

    def release(self) -> None:
        for unit in self.impairer.release():
            self.port.write(unit)

    @property
    def in_waiting(self) -> int:
        return int(self.port.in_waiting)

    @property
    def timeout(self) -> float | None:
        return self.port.timeout  # type: ignore[no-any-return]

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self.port.timeout = value

    def read(self, size: int = 1) -> bytes:
        return bytes(self.port.read(size))

    def close(self) -> None:
        self.port.close()


class FaultyBus(can.BusABC):
    """Wraps a python-can bus; every frame sent is one unit. Receiving passes through untouched."""

    def __init__(self, bus: can.BusABC, plan: FaultPlan, seed: int = 0, **kwargs: Any) -> None:
        self.inner = bus
        self.impairer: Impairer[can.Message] = Impairer(plan, random.Random(seed))
        super().__init__(channel=getattr(bus, "channel_info", "faulty"), **kwargs)
        self.channel_info = f"faulty({getattr(bus, 'channel_info', bus)})"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        for unit in self.impairer.process(msg, lambda _m, _r: None):
            self.inner.send(unit, timeout)

    def release(self) -> None:
        for unit in self.impairer.release():
            self.inner.send(unit)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()
