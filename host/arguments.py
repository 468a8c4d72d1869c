"""Argument types and checks shared by the ``armhost`` subcommands (each subcommand module in
``host/cli/`` stands alone and imports this, never another subcommand)."""

from __future__ import annotations

import argparse
import contextlib
import errno
import json
import math
import os
import re
import tempfile
from collections.abc import Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

from host.errors import CliError, GridError, HostError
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


def write_atomically(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader, or a process killed at any moment, finds the old
    file or the whole new one, never a part: into a hidden temporary beside it (``.NAME.*.partial``,
    with the mode ``open()`` would give), synced (a full disk may only say so there), renamed over
    ``path``, and the directory synced so that the rename survives a crash of the machine too.
    Raises ``OSError``; the temporary is removed whatever stops the write."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            if hasattr(os, "fchmod"):  # POSIX (Windows has no such mode bits, nor fchmod before 3.13)
                umask = os.umask(0)
                os.umask(umask)
                os.fchmod(fh.fileno(), 0o666 & ~umask)  # as open() would create it (mkstemp: 0600)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    try:  # a directory opens for fsync on POSIX only
        directory = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(directory)
    finally:
        os.close(directory)


def write_json_file(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as JSON atomically (:func:`write_atomically`)."""
    write_atomically(path, (json.dumps(obj, indent=1) + "\n").encode("utf-8"))


def writable_path(
    path: str, option: str, error: type[HostError] = CliError, *, directory: bool = False
) -> Path:
    """``path`` as a :class:`~pathlib.Path` if a file can be written there (with ``directory``: if
    the directory exists or can be created and is writable); otherwise raises ``error`` naming
    ``option``. Called before the work, so that a bad output path costs nothing and loses nothing.

    The check is a real write: a small temporary file is created in the directory (for a directory
    that does not exist yet, in its nearest existing ancestor), written, synced and removed, so a
    read-only or full file system, or one that takes no files (``/proc``), is refused here and not
    after the work. An existing target must be a regular file: outputs are written beside it and
    renamed over it."""
    target = Path(path)
    if directory:
        if target.exists() and not target.is_dir():
            raise error(f"{option}: {path} is not a directory")
        where = target
        while not where.exists():  # the nearest existing ancestor is where mkdir starts
            where = where.parent
    else:
        if target.is_dir():
            raise error(f"{option}: {path} is a directory")
        if target.exists() and not target.is_file():
            raise error(f"{option}: {path} is not a regular file")
        where = target.parent
        if not where.exists():
            raise error(f"{option}: the directory {where} does not exist")
    if not where.is_dir():
        raise error(f"{option}: {where} is not a directory")
    if not directory and target.exists() and not os.access(target, os.W_OK):
        raise error(f"{option}: {path} is not writable")
    try:
        fd, probe = tempfile.mkstemp(prefix=".armhost-probe-", dir=where)
    except OSError as exc:
        raise error(f"{option}: cannot create a file in {where}: {exc.strerror or exc}") from None
    try:
        try:
            if os.write(fd, bytes(4096)) < 4096:  # one block; a short write: the last bytes free
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            os.fsync(fd)  # a full file system may accept the write and refuse only here
        finally:
            os.close(fd)
    except OSError as exc:
        raise error(f"{option}: cannot write in {where}: {exc.strerror or exc}") from None
    finally:
        Path(probe).unlink(missing_ok=True)
    return target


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
