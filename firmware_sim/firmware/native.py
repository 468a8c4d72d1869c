"""Which firmware the rig runs: the C firmware (``c/control.c``, compiled as the extension
``_control``) or the Python model (:mod:`.controller`), which is its specification.

Both give the same integers on every input (``tests/test_firmware_c.py`` compares them every tick);
the C one is the default where it is built, the Python one the fallback where the package was
installed without its extensions, or where ``ARMSIM_NO_EXTENSIONS=1`` is set (read at import, as
:mod:`firmware_sim.hardware` does). :data:`DEFAULT_FIRMWARE` says which that is; :func:`firmware`
gives either by name.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from firmware_sim.errors import SimConfigError
from firmware_sim.firmware import controller as model
from firmware_sim.firmware.constants import FirmwareConstants
from firmware_sim.firmware.controller import FixedSetpoint

__all__ = [
    "BUILT",
    "DEFAULT_FIRMWARE",
    "FIRMWARES",
    "Firmware",
    "FirmwareController",
    "FirmwareName",
    "FirmwareReference",
    "firmware",
]

FirmwareName = Literal["c", "python"]
FIRMWARES: tuple[FirmwareName, ...] = ("c", "python")


class FirmwareReference(Protocol):
    """What the rig uses of a reference generator (:class:`.controller.Reference`)."""

    @property
    def holding(self) -> bool: ...
    @property
    def queued(self) -> int: ...
    @property
    def position(self) -> list[int]: ...
    def start_at(self, position_q28: list[int], /) -> None: ...
    def push(self, setpoint: FixedSetpoint, /) -> None: ...
    def hold(self) -> None: ...
    def update(self, tick: int, /) -> None: ...
    def due(self, tick: int, /) -> int: ...


class FirmwareController(Protocol):
    """What the rig uses of a control ISR (:class:`.controller.Controller`); ``isr`` takes the
    reference of the same firmware."""

    @property
    def k(self) -> FirmwareConstants: ...
    @property
    def position(self) -> list[int]: ...
    @property
    def velocity(self) -> list[int]: ...
    @property
    def torque(self) -> list[int]: ...
    @property
    def duty(self) -> list[int]: ...
    @property
    def saturated(self) -> int: ...
    def prime(self, counts: list[int], /) -> None: ...
    def isr(self, counts: list[int], ref: Any, tick: int, /) -> list[int]: ...


FromWire = Callable[[int, tuple[int, ...], tuple[int, ...], tuple[int, ...]], FixedSetpoint]


@dataclass(frozen=True, slots=True)
class Firmware:
    """One implementation of the control ISR and its reference: ``controller(k)`` and
    ``reference(k)`` make them from a :class:`FirmwareConstants`, ``from_wire`` converts a setpoint's
    wire counts (:func:`.controller.from_wire`)."""

    name: FirmwareName
    controller: Callable[[FirmwareConstants], FirmwareController]
    reference: Callable[[FirmwareConstants], FirmwareReference]
    from_wire: FromWire


def _compiled() -> Firmware | None:
    try:
        from firmware_sim.firmware import _control
    except ImportError:
        return None
    return Firmware("c", _control.Controller, _control.Reference, _control.from_wire)


_SWITCHED_OFF = os.environ.get("ARMSIM_NO_EXTENSIONS", "") not in ("", "0")
_C = None if _SWITCHED_OFF else _compiled()
BUILT = _C is not None
"""Whether the C firmware is there to run (built, and not switched off)."""
DEFAULT_FIRMWARE: FirmwareName = "c" if BUILT else "python"

_PYTHON = Firmware("python", model.Controller, model.Reference, model.from_wire)


def firmware(name: FirmwareName | None = None) -> Firmware:
    """The firmware called ``name`` (default :data:`DEFAULT_FIRMWARE`). Raises
    :class:`SimConfigError` for an unknown name, or ``"c"`` where the C firmware is not built."""
    chosen = DEFAULT_FIRMWARE if name is None else name
    if chosen == "python":
        return _PYTHON
    if chosen != "c":
        raise SimConfigError(f"unknown firmware {name!r}; choose 'c' or 'python'")
    if _C is None:
        why = "ARMSIM_NO_EXTENSIONS is set" if _SWITCHED_OFF else "its extension is not built"
        raise SimConfigError(f"the C firmware cannot run: {why} (choose the firmware 'python')")
    return _C
