"""The hardware between two control interrupts: motors and arm for a number of plant steps.

:func:`tick_python` is the reference, built from :mod:`firmware_sim.plant` and
:mod:`firmware_sim.motor`; :class:`Hardware` runs the same model compiled (``_hardware.c``),
about 60× faster (a whole rig tick, firmware included, about 6×), and the tests hold the two to
rounding. Where the package was installed without its extensions, :class:`Hardware` runs
:func:`tick_python` itself. :data:`KERNEL` says which is in use (``"compiled"`` or ``"python"``);
the environment variable ``ARMSIM_NO_EXTENSIONS=1`` selects the Python model even where the
compiled one is installed (at install time it skips building it).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

from firmware_sim.errors import SimConfigError
from firmware_sim.motor import Motors
from firmware_sim.plant import ArmPlant

__all__ = ["KERNEL", "Hardware", "Kernel", "TickResult", "tick_python"]

log = logging.getLogger(__name__)

State = tuple[float, float, float, float, float, float]
Energies = tuple[float, float, float, float, float]  # supply, copper, shaft, joint, friction (J)
Kernel = Literal["compiled", "python"]
CompiledRun = Callable[
    [Sequence[float], Sequence[float], Sequence[float], int, float], tuple[State, Energies, tuple[float, ...]]
]


def _compiled() -> CompiledRun | None:
    try:
        import firmware_sim._hardware as _hardware
    except ImportError:
        return None
    return _hardware.run


_SWITCHED_OFF = os.environ.get("ARMSIM_NO_EXTENSIONS", "") not in ("", "0")
_COMPILED = None if _SWITCHED_OFF else _compiled()
KERNEL: Kernel = "python" if _COMPILED is None else "compiled"
_warned = False


@dataclass(frozen=True, slots=True)
class TickResult:
    state: State
    energies: Energies
    supply_currents: tuple[float, ...]  # after each plant step, A


def tick_python(plant: ArmPlant, motors: Motors, state: State, duty: tuple[float, float, float],
                substeps: int, dt: float) -> TickResult:  # fmt: skip
    """Reference: ``substeps`` RK4 steps under latched ``duty``, the joint torques from the motors'
    law (:meth:`Motors.joint_torques`) at every stage, energies by the trapezoid rule."""

    def drive(qd: tuple[float, ...]) -> tuple[float, float, float]:
        return motors.joint_torques(duty, qd)

    def powers(s: State) -> tuple[float, float, float, float, float, float]:
        m = motors.sample(duty, s[3:])
        f = plant.friction(s[3:])
        friction = sum(f[j] * s[3 + j] for j in range(3))
        return m.supply_w, m.copper_w, m.shaft_w, m.joint_w, friction, m.supply_current

    before = powers(state)
    energies = [0.0] * 5
    currents = []
    for _ in range(substeps):
        state = plant.step(state, (0.0, 0.0, 0.0), dt, drive=drive)
        after = powers(state)
        for k in range(5):
            energies[k] += 0.5 * (before[k] + after[k]) * dt
        currents.append(after[5])
        before = after
    return TickResult(
        state, (energies[0], energies[1], energies[2], energies[3], energies[4]), tuple(currents)
    )


class Hardware:
    """The tick for one plant and its motors, on ``kernel`` (default :data:`KERNEL`).

    Raises :class:`SimConfigError` for an unknown kernel, or ``"compiled"`` where it is not
    installed."""

    def __init__(self, plant: ArmPlant, motors: Motors, *, kernel: Kernel | None = None) -> None:
        global _warned
        chosen = KERNEL if kernel is None else kernel
        if chosen not in ("compiled", "python"):
            raise SimConfigError(f"unknown hardware kernel {kernel!r}; choose 'compiled' or 'python'")
        if chosen == "compiled" and _COMPILED is None:
            raise SimConfigError("the compiled hardware kernel is not installed (see hardware.KERNEL)")
        if chosen == "python" and kernel is None and not _warned:
            _warned = True
            why = "ARMSIM_NO_EXTENSIONS is set" if _SWITCHED_OFF else "no compiled hardware is installed"
            log.warning(f"{why}: the simulated hardware runs in pure Python, the rig about 6 times slower")
        self.kernel: Kernel = chosen
        self._plant, self._motors = plant, motors
        self._run = _COMPILED if chosen == "compiled" else None
        p, a = plant.p, motors.actuator
        self._params = (
            p.m1, p.m2, p.l1, p.l2, p.g, *p.rotor_inertia, *p.viscous, *p.coulomb, p.coulomb_speed,
            motors.torque_per_amp, a.efficiency, motors.smoothing_speed, a.supply_v, a.resistance_ohm,
            motors.emf_per_rad_s, a.quiescent_a,
        )  # fmt: skip

    def tick(self, state: State, duty: tuple[float, float, float], substeps: int, dt: float) -> TickResult:
        """``substeps`` plant steps of ``dt`` seconds under ``duty``, from ``state``."""
        if self._run is None:
            return tick_python(self._plant, self._motors, state, duty, substeps, dt)
        s, e, currents = self._run(state, self._params, duty, substeps, dt)
        return TickResult(s, e, currents)
