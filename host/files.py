"""Files the host writes: atomically (a reader, or a process killed at any moment, finds the old file
or the whole new one), and checked before the work that produces them (a bad output path costs
nothing). Library modules and the command lines both use these."""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from host.errors import CliError, HostError

__all__ = ["writable_path", "write_atomically", "write_json_file"]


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
