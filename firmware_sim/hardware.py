"""The hardware between two control interrupts: motors and arm for a number of plant steps.

:func:`tick_python` is the reference, built from :mod:`firmware_sim.plant` and
:mod:`firmware_sim.motor`; :class:`Hardware` runs the same model compiled (``_hardware.c``),
about 20× faster, and the tests hold the two to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_sim import _hardware
from firmware_sim.motor import Motors
from firmware_sim.plant import ArmPlant

__all__ = ["Hardware", "TickResult", "tick_python"]

State = tuple[float, float, float, float, float, float]
Energies = tuple[float, float, float, float, float]  # supply, copper, shaft, joint, friction (J)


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
    """The compiled tick for one plant and its motors."""

    def __init__(self, plant: ArmPlant, motors: Motors) -> None:
        p, a = plant.p, motors.actuator
        self._params = (
            p.m1, p.m2, p.l1, p.l2, p.g, *p.rotor_inertia, *p.viscous, *p.coulomb, p.coulomb_speed,
            motors.torque_per_amp, a.efficiency, motors.smoothing_speed, a.supply_v, a.resistance_ohm,
            motors.emf_per_rad_s, a.quiescent_a,
        )  # fmt: skip

    def tick(self, state: State, duty: tuple[float, float, float], substeps: int, dt: float) -> TickResult:
        s, e, currents = _hardware.run(state, self._params, duty, substeps, dt)
        return TickResult(s, e, currents)
