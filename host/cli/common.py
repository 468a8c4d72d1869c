"""Argument types and output helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from host.errors import CliError, HostError

__all__ = ["point_deg", "step_deg", "writable_path", "write_json_file"]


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


def write_json_file(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as JSON atomically: a reader never sees a half-written file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent or Path("."))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)  # as open() would create it (mkstemp makes it 0600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(obj, fh, indent=1)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def writable_path(
    path: str, option: str, error: type[HostError] = CliError, *, directory: bool = False
) -> Path:
    """``path`` as a :class:`~pathlib.Path` if a file can be written there (with ``directory``: if
    the directory exists or can be created and is writable); otherwise raises ``error`` naming
    ``option``. Called before the work, so that a bad output path costs nothing and loses nothing."""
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
        where = target.parent
        if not where.exists():
            raise error(f"{option}: the directory {where} does not exist")
    if not where.is_dir():
        raise error(f"{option}: {where} is not a directory")
    if not os.access(where, os.W_OK | os.X_OK):
        raise error(f"{option}: cannot write in {where}")
    if not directory and target.exists() and not os.access(target, os.W_OK):
        raise error(f"{option}: {path} is not writable")
    return target
