"""The moves of an atlas: sampled over the joint limits, a grid of goals from one start, or read from
a file. A move is a start and a goal in degrees, kept as decimal text (as typed, or exact for the
sampled ones) so that "is it on the grid" is decided exactly (:mod:`host.grid`).

Moves files are CSV with a header naming ``start_theta1``, ``start_theta2``, ``goal_theta1`` and
``goal_theta2`` (degrees; other columns are ignored), or JSON: a list of ``{"start": [θ1, θ2],
"goal": [θ1, θ2]}`` objects. Blank CSV lines and lines starting with ``#`` are skipped.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from decimal import Decimal
from fractions import Fraction
from pathlib import Path

import numpy as np

from host.errors import AtlasError, GridError
from host.grid import Grid, exact_decimal
from protocol.robot import Robot

__all__ = [
    "CSV_COLUMNS",
    "MAX_MOVES",
    "Move",
    "goal_grid",
    "index_moves",
    "read_moves_file",
    "sample_moves",
]

CSV_COLUMNS = ("start_theta1", "start_theta2", "goal_theta1", "goal_theta2")
MAX_MOVES = 10_000_000  # an atlas's move list lives in its manifest: beyond this, split it

Point = tuple[str, str]


@dataclass(frozen=True, slots=True)
class Move:
    """Move ``id`` (its position in the atlas's move list) from ``start`` to ``goal`` (degrees as
    decimal text)."""

    id: int
    start: Point
    goal: Point

    def to_json(self) -> list[str]:
        return [*self.start, *self.goal]

    @classmethod
    def from_json(cls, k: int, item: list[str]) -> Move:
        return cls(k, (item[0], item[1]), (item[2], item[3]))

    @property
    def start_deg(self) -> tuple[float, float]:
        return float(self.start[0]), float(self.start[1])

    @property
    def goal_deg(self) -> tuple[float, float]:
        return float(self.goal[0]), float(self.goal[1])

    @property
    def length_deg(self) -> float:
        """The move's length in joint space, √(Δθ1² + Δθ2²), degrees."""
        (a, b), (c, d) = self.start_deg, self.goal_deg
        return math.hypot(c - a, d - b)

    @property
    def span_deg(self) -> float:
        """The farthest any joint travels, max(|Δθ1|, |Δθ2|), degrees: what the straight line's
        duration, and so the move's deadline and the time to simulate it, grow with."""
        (a, b), (c, d) = self.start_deg, self.goal_deg
        return max(abs(c - a), abs(d - b))


def _text(value: Fraction) -> str:
    """The shortest decimal text of an exact grid value (the grid's values are finite decimals)."""
    if value.denominator == 1:
        return str(value.numerator)
    text = format(Decimal(value.numerator) / Decimal(value.denominator), "f")
    return text.rstrip("0").rstrip(".") if "." in text else text


def _node(grid: Grid, i: int, j: int) -> Point:
    return _text(grid.theta1_lo + i * grid.step), _text(grid.theta2_lo + j * grid.step)


def sample_moves(grid: Grid, count: int, seed: int) -> list[Move]:
    """``count`` moves with start and goal drawn uniformly from the grid's nodes (the grid lies inside
    the joint limits), start ≠ goal; the same ``seed`` gives the same moves."""
    if not 1 <= count <= MAX_MOVES:
        raise AtlasError(f"--moves: must be 1..{MAX_MOVES:,}, got {count}")
    rows, cols = grid.shape
    rng = np.random.default_rng(seed)
    moves: list[Move] = []
    while len(moves) < count:
        i, j, k, m = (int(x) for x in rng.integers(0, (rows, cols, rows, cols)))
        if (i, j) != (k, m):
            moves.append(Move(len(moves), _node(grid, i, j), _node(grid, k, m)))
    return moves


def goal_grid(grid: Grid, start: Point, goal_step: str) -> list[Move]:
    """Moves from ``start`` to every node of the ``goal_step`` grid over the planning grid's range
    (``goal_step`` a multiple of the planning step), the start itself left out; in θ1-major order."""
    step = exact_decimal(goal_step, "--goal-step")
    if step <= 0:
        raise AtlasError(f"--goal-step: must be a positive number of degrees, got {goal_step}")
    if (step / grid.step).denominator != 1:
        raise AtlasError(
            f"--goal-step: {goal_step}° is not a multiple of the planning grid's step {_text(grid.step)}°"
        )
    stride = int(step / grid.step)
    rows, cols = grid.shape
    try:
        origin = grid.index_of(start, "--goals-from")
    except GridError as exc:
        raise AtlasError(str(exc)) from None
    moves: list[Move] = []
    for i in range(0, rows, stride):
        for j in range(0, cols, stride):
            if (i, j) != origin:
                moves.append(Move(len(moves), start, _node(grid, i, j)))
    return moves


def _number(text: object, where: str) -> str:
    if isinstance(text, bool) or not isinstance(text, (str, int, float)):
        raise AtlasError(f"{where}: expected an angle in degrees, got {text!r}")
    value = str(text).strip()
    try:
        if not math.isfinite(float(value)):
            raise ValueError
    except ValueError:
        raise AtlasError(f"{where}: {value!r} is not a finite angle in degrees") from None
    return value


def read_moves_file(path: str) -> list[Move]:
    """The moves of a CSV or JSON moves file (see the module doc); :class:`AtlasError` naming the
    file and the line or item of what is wrong."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise AtlasError(f"--moves-file: cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise AtlasError(f"--moves-file: {path} is not UTF-8 text") from None
    points: list[tuple[Point, Point]] = []
    if text.lstrip().startswith(("[", "{")):
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise AtlasError(f"--moves-file: {path}: not valid JSON: {exc}") from None
        if not isinstance(doc, list):
            raise AtlasError(f"--moves-file: {path}: expected a JSON list of moves")
        for k, item in enumerate(doc):
            where = f"--moves-file: {path}: move {k}"
            if not isinstance(item, dict) or not {"start", "goal"} <= item.keys():
                raise AtlasError(f'{where}: expected {{"start": [θ1, θ2], "goal": [θ1, θ2]}}, got {item!r}')
            pair = []
            for key in ("start", "goal"):
                value = item[key]
                if not isinstance(value, list) or len(value) != 2:
                    raise AtlasError(f"{where}: {key}: expected [θ1, θ2], got {value!r}")
                pair.append((_number(value[0], f"{where} {key}"), _number(value[1], f"{where} {key}")))
            points.append((pair[0], pair[1]))
    else:
        lines = [(n, line) for n, line in enumerate(text.splitlines(), 1) if line.strip()]
        lines = [(n, line) for n, line in lines if not line.lstrip().startswith("#")]
        if not lines:
            raise AtlasError(f"--moves-file: {path} holds no moves")
        header_line, header = lines[0][0], next(csv.reader(io.StringIO(lines[0][1])))
        names = [h.strip() for h in header]
        missing = [c for c in CSV_COLUMNS if c not in names]
        if missing:
            raise AtlasError(
                f"--moves-file: {path}:{header_line}: the header must name {', '.join(CSV_COLUMNS)} "
                f"(missing {', '.join(missing)})"
            )
        at = [names.index(c) for c in CSV_COLUMNS]
        for n, line in lines[1:]:
            cells = next(csv.reader(io.StringIO(line)))
            if len(cells) != len(names):
                raise AtlasError(
                    f"--moves-file: {path}:{n}: {len(cells)} fields, the header has {len(names)}"
                )
            v = [_number(cells[k], f"--moves-file: {path}:{n}: {CSV_COLUMNS[c]}") for c, k in enumerate(at)]
            points.append(((v[0], v[1]), (v[2], v[3])))
    if not points:
        raise AtlasError(f"--moves-file: {path} holds no moves")
    if len(points) > MAX_MOVES:
        raise AtlasError(f"--moves-file: {path} holds {len(points):,} moves, more than {MAX_MOVES:,}")
    return [Move(k, s, g) for k, (s, g) in enumerate(points)]


def index_moves(
    robot: Robot, grid: Grid, moves: list[Move], what: str
) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """The grid indices (start, goal) of every move; :class:`AtlasError` naming ``what`` and the move
    if a pose is outside the joint limits or off the grid, or a move goes nowhere."""
    from host.grid import pose_index  # the CLI's pose check too, one source of its messages

    out = []
    for m in moves:
        try:
            start = pose_index(robot, grid, m.start, f"{what}: move {m.id} start")
            goal = pose_index(robot, grid, m.goal, f"{what}: move {m.id} goal")
        except GridError as exc:
            raise AtlasError(str(exc)) from None
        if start == goal:
            raise AtlasError(f"{what}: move {m.id}: the start and the goal are the same pose")
        out.append((start, goal))
    return out
