"""Argument types and checks shared by the ``armhost`` subcommands (each subcommand module in
``host/cli/`` stands alone and imports this, never another subcommand)."""

from __future__ import annotations

import argparse
import math
import re
from collections.abc import Sequence
from fractions import Fraction

from host.errors import GridError, HostError
from host.files import writable_path, write_atomically, write_json_file
from host.grid import Grid, pose_index, short_number
from host.trajectory import MAX_RAMP_S
from protocol.robot import Robot, load_robot

__all__ = [
    "OPTIONS",
    "acceleration_limit_of",
    "add_acceleration_limit",
    "degrees_text",
    "duration_text",
    "grid_for",
    "join_negative_values",
    "naming_option",
    "point_deg",
    "pose_index",
    "short_number",
    "step_deg",
    "writable_path",
    "write_atomically",
    "write_json_file",
]

# Options whose value may start with a minus sign ("--start -10,0"): argparse would take the value for
# an option, so the value is joined to its option ("--start=-10,0") before parsing.
_NEGATIVE = re.compile(r"^-[\d.]")


def join_negative_values(argv: Sequence[str], options: Sequence[str]) -> list[str]:
    """``argv`` with every value of ``options`` that starts with "-" and a digit joined to its option
    by "=", so that ``--start -10,0`` parses as the angle it is."""
    out: list[str] = []
    tokens = list(argv)
    k = 0
    while k < len(tokens):
        token = tokens[k]
        if token in options and k + 1 < len(tokens) and _NEGATIVE.match(tokens[k + 1]):
            out.append(f"{token}={tokens[k + 1]}")
            k += 2
            continue
        if token == "--":
            out.extend(tokens[k:])
            break
        out.append(token)
        k += 1
    return out


def point_deg(text: str) -> tuple[str, str]:
    """argparse type for ``θ1,θ2`` in degrees; kept as decimal text so grid checks are exact."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise argparse.ArgumentTypeError(f"expected two angles 'θ1,θ2' in degrees, got {text!r}")
    for part in parts:
        try:
            value = float(part)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{part!r} is not a number (in {text!r})") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{part!r} is not a finite angle")
    return parts[0], parts[1]


def step_deg(text: str) -> str:
    """argparse type for a positive grid step in degrees, kept as decimal text."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number of degrees, got {text!r}")
    return text.strip()


def grid_for(robot: Robot, step: str | None, robot_file: str | None) -> Grid:
    """The robot's grid at ``step`` (``--step``), a :class:`GridError` naming where the step came from."""
    try:
        return Grid.for_robot(robot, step)
    except GridError as exc:
        where = "--step" if step is not None else f"grid in {robot_file or 'the robot file'}"
        raise GridError(f"{where}: {str(exc).removeprefix('step: ')}") from None


def degrees_text(value: float) -> str:
    """An angle for people: the shortest decimal that is the value (89.99999999999999 → 90°)."""
    return f"{float(Fraction(value).limit_denominator(10**6)):g}°"


def duration_text(seconds: float) -> str:
    """A duration for a progress line or an estimate: seconds, minutes or hours, whole or nearly."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def add_acceleration_limit(parser: argparse.ArgumentParser, of: str = "the trajectory") -> None:
    """The ``--acceleration-limit`` option, the same for every subcommand that plans motions; its
    default is the robot file's (:func:`acceleration_limit_of`)."""
    parser.add_argument(
        "--acceleration-limit",
        type=float,
        default=None,
        metavar="RAD_S2",
        help=f"joint acceleration limit of {of}, rad/s² (default: the robot file's limits."
        f"acceleration_rad_s2, {load_robot().limits.acceleration_rad_s2:g} for the packaged arm); at least "
        f"the velocity limit over {MAX_RAMP_S:g} s, the longest ramp up to speed allowed",
    )


def acceleration_limit_of(args: argparse.Namespace, robot: Robot) -> float:
    """``--acceleration-limit``, or where it is not given the robot's default (rad/s²)."""
    given: float | None = args.acceleration_limit
    return robot.limits.acceleration_rad_s2 if given is None else given


# The command-line option of each setting a library error may concern (HostError.setting).
OPTIONS = {
    "deadline": "--deadline",
    "stream rate": "--stream-rate",
    "acceleration limit": "--acceleration-limit",
    "start": "--start",
    "goal": "--goal",
}


def naming_option(exc: HostError) -> HostError:
    """A new error of ``exc``'s class said of the option that sets the setting it concerns (its
    method left out), or of what ``exc`` is said of where it concerns no option's setting."""
    option = OPTIONS.get(exc.setting or "")
    if option is None:
        return type(exc)(exc.detail, setting=exc.setting, method=exc.method)
    return type(exc)(exc.detail, setting=option)
