"""The robot description: the arm's parameters, read from one TOML file by host and firmware alike.

The packaged default, ``protocol/data/paper_arm.toml``, holds the paper's Table I, the joint and
velocity limits and the planner's default grid. :func:`load_robot` validates every key strictly: a
missing key, a value of the wrong type, an unknown key (usually a typo) or a physically impossible
value (a negative mass, NaN) raises :class:`~protocol.errors.RobotDescriptionError` naming the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from protocol.errors import RobotDescriptionError

__all__ = ["DEFAULT_ROBOT_FILE", "GridSpec", "JointLimits", "Robot", "load_robot", "parse_robot"]

DEFAULT_ROBOT_FILE = "paper_arm.toml"

Range = tuple[float, float]


@dataclass(frozen=True, slots=True)
class JointLimits:
    """Position limits in degrees (inclusive) and the shared joint velocity limit in rad/s."""

    theta0_deg: Range
    theta1_deg: Range
    theta2_deg: Range
    velocity_rad_s: float


@dataclass(frozen=True, slots=True)
class GridSpec:
    """The planner's default grid over (θ1, θ2), degrees."""

    theta1_deg: Range
    theta2_deg: Range
    step_deg: float


@dataclass(frozen=True, slots=True)
class Robot:
    """The point-mass arm: masses in kg, lengths in m, gravity in m/s²."""

    name: str
    source: str
    m1: float
    m2: float
    l1: float
    l2: float
    g: float
    limits: JointLimits
    grid: GridSpec


def load_robot(path: str | Path | None = None) -> Robot:
    """Read and validate a robot description; ``None`` loads the packaged paper arm.

    Raises :class:`RobotDescriptionError` for an unreadable file, invalid TOML, or a bad key.
    """
    if path is None:
        text = resources.files("protocol.data").joinpath(DEFAULT_ROBOT_FILE).read_text("utf-8")
        where = DEFAULT_ROBOT_FILE
    else:
        where = str(path)
        try:
            text = Path(path).read_text("utf-8")
        except OSError as exc:
            raise RobotDescriptionError(f"cannot read robot file {where!r}: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise RobotDescriptionError(f"robot file {where!r} is not UTF-8 text") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RobotDescriptionError(f"robot file {where!r} is not valid TOML: {exc}") from exc
    return parse_robot(data)


def parse_robot(data: dict[str, Any]) -> Robot:
    """Build a :class:`Robot` from an already parsed TOML document, validating every key."""
    doc = _Table(data, "")
    robot = doc.table("robot")
    mass, length, env = doc.table("mass"), doc.table("length"), doc.table("environment")
    limits_t, grid_t = doc.table("limits"), doc.table("grid")

    limits = JointLimits(
        theta0_deg=limits_t.range("theta0_deg"),
        theta1_deg=limits_t.range("theta1_deg"),
        theta2_deg=limits_t.range("theta2_deg"),
        velocity_rad_s=limits_t.positive("velocity_rad_s"),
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
    )
    for table in (doc, robot, mass, length, env, limits_t, grid_t):
        table.reject_unknown()
    return result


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
            raise RobotDescriptionError("missing", self._key(name))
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
