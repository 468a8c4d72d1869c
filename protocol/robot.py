"""The robot description: the arm's parameters, read from one TOML file by host and firmware alike.

The packaged default, ``protocol/data/paper_arm.toml``, holds the paper's Table I, the joint and
velocity limits, the default acceleration limit of planned motions and the planner's default grid.
:func:`load_robot` validates every key strictly: a missing key, a value of the wrong type, an unknown
key (usually a typo) or a physically impossible value (a negative mass, NaN) raises
:class:`~protocol.errors.RobotDescriptionError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from protocol.errors import RobotDescriptionError

__all__ = [
    "DEFAULT_ROBOT_FILE",
    "Actuator",
    "GridSpec",
    "JointLimits",
    "Robot",
    "load_robot",
    "parse_robot",
    "robot_text",
]

DEFAULT_ROBOT_FILE = "paper_arm.toml"

Range = tuple[float, float]


@dataclass(frozen=True, slots=True)
class JointLimits:
    """Position limits in degrees (inclusive), the shared joint velocity limit in rad/s and the
    default joint acceleration limit of planned trajectories in rad/s² (the planner's and every
    ``armhost`` subcommand's default; a run may set another)."""

    theta0_deg: Range
    theta1_deg: Range
    theta2_deg: Range
    velocity_rad_s: float
    acceleration_rad_s2: float


@dataclass(frozen=True, slots=True)
class GridSpec:
    """The planner's default grid over (θ1, θ2), degrees."""

    theta1_deg: Range
    theta2_deg: Range
    step_deg: float


@dataclass(frozen=True, slots=True)
class Actuator:
    """A joint actuator: DC motor, gearbox, H-bridge and its sensors.

    Electrical constants at the motor: resistance (Ω), inductance (H), torque constant kt (N·m/A),
    back-EMF constant ke (V·s/rad), rotor inertia (kg·m²). The gearbox multiplies torque by
    ``gear_ratio`` × ``efficiency``; friction (viscous N·m·s/rad, Coulomb N·m) acts at the joint. The
    H-bridge's duty is limited to ``max_duty`` of ``supply_v``; ``quiescent_a`` is what the board
    draws from the supply besides the motor. Sensors: an encoder of ``encoder_counts_per_rev``
    counts per revolution of the motor or the output (``encoder_side``), and a current ADC.
    """

    name: str
    source: str
    supply_v: float
    resistance_ohm: float
    inductance_h: float
    torque_constant_nm_per_a: float
    back_emf_v_s_per_rad: float
    gear_ratio: float
    efficiency: float
    rotor_inertia_kg_m2: float
    viscous_nm_s_per_rad: float
    coulomb_nm: float
    max_duty: float
    current_limit_a: float
    quiescent_a: float
    encoder_counts_per_rev: int
    encoder_side: str
    current_adc_bits: int
    current_adc_range_a: float

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the joint, J·N² (kg·m²)."""
        return self.rotor_inertia_kg_m2 * self.gear_ratio**2

    @property
    def counts_per_joint_rev(self) -> int:
        """Encoder counts per revolution of the joint."""
        if self.encoder_side == "motor":
            return round(self.encoder_counts_per_rev * self.gear_ratio)
        return self.encoder_counts_per_rev


@dataclass(frozen=True, slots=True)
class Robot:
    """The point-mass arm: masses in kg, lengths in m, gravity in m/s²; ``actuator`` drives every
    joint, chosen by name from ``actuators`` (the presets of the file)."""

    name: str
    source: str
    m1: float
    m2: float
    l1: float
    l2: float
    g: float
    limits: JointLimits
    grid: GridSpec
    actuator: Actuator
    actuators: tuple[Actuator, ...]

    def preset(self, name: str) -> Actuator:
        """An actuator preset by name; raises :class:`RobotDescriptionError` listing the known ones."""
        for actuator in self.actuators:
            if actuator.name == name:
                return actuator
        known = ", ".join(a.name for a in self.actuators)
        raise RobotDescriptionError(f"unknown preset {name!r}; the file defines: {known}", "actuator.preset")


def load_robot(path: str | Path | None = None) -> Robot:
    """Read and validate a robot description; ``None`` loads the packaged paper arm.

    Raises :class:`RobotDescriptionError` for an unreadable file, invalid TOML, or a bad key.
    """
    where = DEFAULT_ROBOT_FILE if path is None else str(path)
    text = robot_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotDescriptionError(f"robot file {where!r} is not valid TOML: {exc}") from exc
    try:
        return parse_robot(data)
    except RobotDescriptionError as exc:  # say which file, keep the key
        error = RobotDescriptionError(f"{exc} (in robot file {where!r})")
        error.key = exc.key
        raise error from exc


def robot_text(path: str | Path | None = None) -> str:
    """The text of a robot description file; ``None``: the packaged paper arm's. Raises
    :class:`RobotDescriptionError` for a file that cannot be read or is not UTF-8 text."""
    if path is None:
        return resources.files("protocol.data").joinpath(DEFAULT_ROBOT_FILE).read_text("utf-8")
    where = str(path)
    try:
        return Path(path).read_text("utf-8")
    except OSError as exc:
        raise RobotDescriptionError(f"cannot read robot file {where!r}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise RobotDescriptionError(f"robot file {where!r} is not UTF-8 text") from exc


def parse_robot(data: dict[str, Any]) -> Robot:
    """Build a :class:`Robot` from an already parsed TOML document, validating every key."""
    doc = _Table(data, "")
    robot = doc.table("robot")
    mass, length, env = doc.table("mass"), doc.table("length"), doc.table("environment")
    limits_t, grid_t = doc.table("limits"), doc.table("grid")
    actuator_t, presets_t = doc.table("actuator"), doc.table("actuators")
    presets = tuple(_actuator(presets_t.table(name), name) for name in presets_t.names())
    if not presets:
        raise RobotDescriptionError("defines no actuator preset", "actuators")
    chosen = actuator_t.string("preset")

    limits = JointLimits(
        theta0_deg=limits_t.range("theta0_deg"),
        theta1_deg=limits_t.range("theta1_deg"),
        theta2_deg=limits_t.range("theta2_deg"),
        velocity_rad_s=limits_t.positive("velocity_rad_s"),
        acceleration_rad_s2=limits_t.positive("acceleration_rad_s2"),
    )
    grid = GridSpec(
        theta1_deg=grid_t.range("theta1_deg"),
        theta2_deg=grid_t.range("theta2_deg"),
        step_deg=grid_t.positive("step_deg"),
    )
    for name, (lo, hi), (jlo, jhi) in (
        ("theta1_deg", grid.theta1_deg, limits.theta1_deg),
        ("theta2_deg", grid.theta2_deg, limits.theta2_deg),
    ):
        if lo < jlo or hi > jhi:
            raise RobotDescriptionError(
                f"grid range [{lo:g}, {hi:g}] lies outside the joint limits [{jlo:g}, {jhi:g}]",
                f"grid.{name}",
            )
    result = Robot(
        name=robot.string("name"),
        source=robot.string("source"),
        m1=mass.positive("m1"),
        m2=mass.positive("m2"),
        l1=length.positive("l1"),
        l2=length.positive("l2"),
        g=env.positive("g"),
        limits=limits,
        grid=grid,
        actuator=presets[0],
        actuators=presets,
    )
    result = dataclasses.replace(result, actuator=result.preset(chosen))
    for table in (doc, robot, mass, length, env, limits_t, grid_t, actuator_t, presets_t):
        table.reject_unknown()
    return result


def _actuator(t: _Table, name: str) -> Actuator:
    actuator = Actuator(
        name=name,
        source=t.string("source"),
        supply_v=t.positive("supply_v"),
        resistance_ohm=t.positive("resistance_ohm"),
        inductance_h=t.positive("inductance_h"),
        torque_constant_nm_per_a=t.positive("torque_constant_nm_per_a"),
        back_emf_v_s_per_rad=t.positive("back_emf_v_s_per_rad"),
        gear_ratio=t.positive("gear_ratio"),
        efficiency=t.fraction("efficiency"),
        rotor_inertia_kg_m2=t.non_negative("rotor_inertia_kg_m2"),
        viscous_nm_s_per_rad=t.non_negative("viscous_nm_s_per_rad"),
        coulomb_nm=t.non_negative("coulomb_nm"),
        max_duty=t.fraction("max_duty"),
        current_limit_a=t.positive("current_limit_a"),
        quiescent_a=t.non_negative("quiescent_a"),
        encoder_counts_per_rev=t.integer("encoder_counts_per_rev", 4, 2**24),
        encoder_side=t.choice("encoder_side", ("motor", "output")),
        current_adc_bits=t.integer("current_adc_bits", 8, 24),
        current_adc_range_a=t.positive("current_adc_range_a"),
    )
    t.reject_unknown()
    return actuator


class _Table:
    """One TOML table being validated; remembers which keys were read to reject unknown ones."""

    def __init__(self, data: Any, prefix: str) -> None:
        self._data: dict[str, Any] = data
        self._prefix = prefix
        self._seen: set[str] = set()

    def _key(self, name: str) -> str:
        return f"{self._prefix}.{name}" if self._prefix else name

    def _get(self, name: str) -> Any:
        self._seen.add(name)
        if name not in self._data:
            where = f"table [{self._prefix}]" if self._prefix else "the file"
            raise RobotDescriptionError(f"missing: {where} has no key {name!r}", self._key(name))
        return self._data[name]

    def table(self, name: str) -> _Table:
        value = self._get(name)
        if not isinstance(value, dict):
            raise RobotDescriptionError(f"must be a table, got {type(value).__name__}", self._key(name))
        return _Table(value, self._key(name))

    def string(self, name: str) -> str:
        value = self._get(name)
        if not isinstance(value, str) or not value.strip():
            raise RobotDescriptionError("must be a non-empty string", self._key(name))
        return value

    def number(self, name: str, value: Any = None, *, raw: bool = False) -> float:
        if not raw:
            value = self._get(name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise RobotDescriptionError(f"must be a number, got {value!r}", self._key(name))
        number = float(value)
        if not math.isfinite(number):
            raise RobotDescriptionError(f"must be finite, got {value!r}", self._key(name))
        return number

    def positive(self, name: str) -> float:
        number = self.number(name)
        if number <= 0.0:
            raise RobotDescriptionError(f"must be positive, got {number:g}", self._key(name))
        return number

    def non_negative(self, name: str) -> float:
        number = self.number(name)
        if number < 0.0:
            raise RobotDescriptionError(f"must not be negative, got {number:g}", self._key(name))
        return number

    def fraction(self, name: str) -> float:
        number = self.number(name)
        if not 0.0 < number <= 1.0:
            raise RobotDescriptionError(f"must be in (0, 1], got {number:g}", self._key(name))
        return number

    def integer(self, name: str, lo: int, hi: int) -> int:
        value = self._get(name)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise RobotDescriptionError(f"must be an integer in [{lo}, {hi}], got {value!r}", self._key(name))
        return value

    def choice(self, name: str, options: tuple[str, ...]) -> str:
        value = self._get(name)
        if value not in options:
            raise RobotDescriptionError(
                f"must be one of {', '.join(options)}; got {value!r}", self._key(name)
            )
        return str(value)

    def names(self) -> list[str]:
        self._seen.update(self._data)
        return list(self._data)

    def range(self, name: str) -> Range:
        value = self._get(name)
        if not isinstance(value, list) or len(value) != 2:
            raise RobotDescriptionError(f"must be a [low, high] pair, got {value!r}", self._key(name))
        lo, hi = (self.number(name, v, raw=True) for v in value)
        if not lo < hi:
            raise RobotDescriptionError(f"low {lo:g} must be below high {hi:g}", self._key(name))
        return lo, hi

    def reject_unknown(self) -> None:
        unknown = sorted(set(self._data) - self._seen)
        if unknown:
            raise RobotDescriptionError("unknown key (a typo?)", self._key(unknown[0]))
