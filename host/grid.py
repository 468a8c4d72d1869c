"""The planning grid over (θ1, θ2): exact decimal geometry and index ↔ angle conversion.

Steps and bounds are kept as :class:`fractions.Fraction` built from their shortest decimal form, so
that "0.1° divides 180°" and "57.3° is a grid point" are decided exactly, not up to rounding.
Row index ``i`` is θ1, column index ``j`` is θ2; node ``(i, j)`` is at
``(theta1_lo + i·step, theta2_lo + j·step)`` degrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from host.errors import GridError
from protocol.robot import Robot

__all__ = ["MAX_NODES", "Grid", "exact_decimal", "pose_index", "short_number"]

# The most nodes a grid may have. Planning peaks at about 17 bytes per node (the float64 map, the
# search's float64 costs so far and a state byte: 431 MiB measured for `armhost plan` at 0.05° on
# the default 180° × 360° grid, 3601 × 7201 = 26 M nodes), so this keeps a plan under 1 GB of memory
# while still allowing 0.05° on the default grid; a finer step is refused before anything is allocated.
MAX_NODES = 50_000_000


def exact_decimal(value: float | int | str | Fraction, what: str) -> Fraction:
    """Exact value of a decimal number (``0.1`` → 1/10); raises :class:`GridError` if not finite."""
    if isinstance(value, Fraction):
        return value
    text = value.strip() if isinstance(value, str) else repr(float(value))
    try:
        return Fraction(text)
    except (ValueError, ZeroDivisionError):
        raise GridError(f"{text!r} is not a finite number", setting=what) from None


def _count(n: int, separators: bool = True) -> str:
    """A count for a message (with thousands separators if asked), or ~1e302 when it is huge."""
    if n >= 10**15:
        return f"~1e{len(str(n)) - 1}"
    return f"{n:,}" if separators else str(n)


@dataclass(frozen=True, slots=True)
class Grid:
    """A regular grid over θ1 × θ2 in degrees, with both ranges divisible by the step."""

    theta1_lo: Fraction
    theta1_hi: Fraction
    theta2_lo: Fraction
    theta2_hi: Fraction
    step: Fraction

    @classmethod
    def create(
        cls,
        theta1_deg: tuple[float | Fraction, float | Fraction],
        theta2_deg: tuple[float | Fraction, float | Fraction],
        step_deg: float | str | Fraction,
    ) -> Grid:
        """Build a grid; raises :class:`GridError` if the step is not positive, does not divide,
        or makes more than :data:`MAX_NODES` nodes."""
        step = exact_decimal(step_deg, "step")
        if step <= 0:
            raise GridError(f"step: must be positive, got {float(step):g}°")
        bounds = [exact_decimal(v, "grid bound") for v in (*theta1_deg, *theta2_deg)]
        for name, lo, hi in (("θ1", bounds[0], bounds[1]), ("θ2", bounds[2], bounds[3])):
            if not lo < hi:
                raise GridError(f"grid: {name} range [{float(lo):g}, {float(hi):g}] is empty")
            if (hi - lo) % step:
                raise GridError(
                    f"step: {float(step):g}° does not divide the {name} range "
                    f"[{float(lo):g}°, {float(hi):g}°]"
                )
        grid = cls(bounds[0], bounds[1], bounds[2], bounds[3], step)
        rows, cols = grid.shape
        if rows * cols > MAX_NODES:
            raise GridError(
                f"step: {float(step):g}° makes a {_count(rows, False)} × {_count(cols, False)} grid of "
                f"{_count(rows * cols)} nodes, more than the {MAX_NODES:,} a plan may use (memory); "
                "use a coarser step"
            )
        return grid

    @classmethod
    def for_robot(cls, robot: Robot, step_deg: float | str | Fraction | None = None) -> Grid:
        """The robot's default grid, optionally at another step."""
        spec = robot.grid
        return cls.create(spec.theta1_deg, spec.theta2_deg, spec.step_deg if step_deg is None else step_deg)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, columns) = (number of θ1 values, number of θ2 values)."""
        return (
            int((self.theta1_hi - self.theta1_lo) / self.step) + 1,
            int((self.theta2_hi - self.theta2_lo) / self.step) + 1,
        )

    @property
    def step_deg(self) -> float:
        return float(self.step)

    @property
    def step_rad(self) -> float:
        return math.radians(float(self.step))

    def theta1_deg(self) -> np.ndarray:
        """θ1 of every row, degrees (each the double nearest the exact grid value)."""
        return self._axis(self.theta1_lo, self.shape[0])

    def theta2_deg(self) -> np.ndarray:
        """θ2 of every column, degrees."""
        return self._axis(self.theta2_lo, self.shape[1])

    def _axis(self, lo: Fraction, n: int) -> np.ndarray:
        # lo + k·step in exact integer arithmetic on a common denominator, divided once.
        den = math.lcm(lo.denominator, self.step.denominator)
        lo_n, step_n = int(lo * den), int(self.step * den)
        return (lo_n + step_n * np.arange(n, dtype=np.int64)) / den

    def index_of(
        self, point_deg: tuple[float | str | Fraction, float | str | Fraction], what: str = "point"
    ) -> tuple[int, int]:
        """Grid index of a point given in degrees; raises :class:`GridError` naming ``what`` (its
        :attr:`~host.errors.HostError.setting`)."""
        t1, t2 = (exact_decimal(v, what) for v in point_deg)
        out = []
        for name, value, lo, hi in (
            ("θ1", t1, self.theta1_lo, self.theta1_hi),
            ("θ2", t2, self.theta2_lo, self.theta2_hi),
        ):
            if not lo <= value <= hi:
                raise GridError(
                    f"{name} = {float(value):g}° is outside the grid [{float(lo):g}°, {float(hi):g}°]",
                    setting=what,
                )
            k = (value - lo) / self.step
            if k.denominator != 1:
                raise GridError(
                    f"{name} = {float(value):g}° is not on the {float(self.step):g}° grid "
                    f"(nearest: {float(lo + round(k) * self.step):g}°)",
                    setting=what,
                )
            out.append(int(k))
        return out[0], out[1]

    def degrees_of(self, index: np.ndarray) -> np.ndarray:
        """Angles in degrees, shape (n, 2), of grid indices of shape (n, 2)."""
        index = np.asarray(index, dtype=np.int64)
        return np.stack([self.theta1_deg()[index[:, 0]], self.theta2_deg()[index[:, 1]]], axis=1)


def short_number(text: str) -> str:
    """A number as typed, shortened for a message (``1e-300`` stays short; a 1,534-digit decimal
    expansion does not appear)."""
    return text if len(text) <= 24 else f"{float(text):.6g}"


Point = tuple[float | str | Fraction, float | str | Fraction]


def pose_index(robot: Robot, grid: Grid, point: Point, what: str = "pose") -> tuple[int, int]:
    """The grid index of ``point`` (degrees: numbers, or decimal text as typed, for exact checks);
    :class:`GridError` naming ``what`` (its :attr:`~host.errors.HostError.setting`) if it is outside
    the joint limits or off the grid."""
    for name, value, (lo, hi) in (
        ("θ1", point[0], robot.limits.theta1_deg),
        ("θ2", point[1], robot.limits.theta2_deg),
    ):
        if not exact_decimal(lo, what) <= exact_decimal(value, what) <= exact_decimal(hi, what):
            shown = short_number(value) if isinstance(value, str) else f"{float(value):g}"
            raise GridError(f"{name} = {shown}° is outside the joint limits [{lo:g}°, {hi:g}°]", setting=what)
    return grid.index_of(point, what)
