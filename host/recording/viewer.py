"""Showing recordings in Rerun's viewer: opening one (:func:`open_viewer`), serving them to a web
viewer (:func:`serve`), and checking a viewer or a port before anything is sent
(:func:`check_viewer`, :func:`check_ports`)."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import tempfile
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING

from host.errors import RecordingError

if TYPE_CHECKING:
    pass
from host.recording.verify import rerun_executable


def check_viewer(url: str, *, timeout_s: float = 5.0) -> None:
    """Raise :class:`RecordingError` unless ``url`` is a Rerun gRPC URL
    (``rerun+http://HOST:PORT/proxy``, also ``rerun://`` and ``rerun+https://``) at which something
    accepts connections: called before the work, so that ``record(…, connect=url)`` after it does not
    fail for a mistyped URL or a viewer that was never started."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme not in ("rerun", "rerun+http", "rerun+https") or parts.path != "/proxy":
        raise RecordingError(f"{url!r} is not a Rerun gRPC URL such as rerun+http://127.0.0.1:9876/proxy")
    try:
        port = parts.port or (443 if parts.scheme == "rerun+https" else 9876)
    except ValueError as exc:
        raise RecordingError(f"{url!r}: {exc}") from None
    try:
        with socket.create_connection((parts.hostname or "127.0.0.1", port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RecordingError(
            f"no Rerun viewer at {url} ({exc.strerror or exc}); start one with 'rerun' or 'rerun --serve-web'"
        ) from None


def open_viewer(path: str | Path, *, quiet: bool = True) -> subprocess.Popen[bytes]:
    """Start Rerun's native viewer on ``path`` in the background (its server bound to 127.0.0.1,
    never every interface); ``quiet`` keeps its log lines off the terminal. Raises
    :class:`RecordingError` if it cannot be started."""
    command = [rerun_executable(), "--bind", "127.0.0.1", "--port", "auto", str(path)]
    try:
        return subprocess.Popen(
            command,
            stdout=subprocess.DEVNULL if quiet else None,
            stderr=subprocess.DEVNULL if quiet else None,
            start_new_session=True,  # it outlives this command and ignores its Ctrl-C
        )
    except OSError as exc:
        raise RecordingError(f"cannot start the Rerun viewer: {exc.strerror or exc}") from exc


@dataclass
class Viewer:
    """Rerun's web viewer serving a recording: ``url`` opens it in a browser; :meth:`wait` until it
    stops, :meth:`stop` stops it."""

    process: subprocess.Popen[bytes]
    url: str
    log_file: IO[bytes] | None

    def wait(self) -> int:
        """Wait until the server stops; its exit status. Raises :class:`RecordingError` if it failed."""
        code = self.process.wait()
        if code not in (0, -2, 130):  # ended by Ctrl-C: what the user asked for
            raise RecordingError(f"the Rerun web viewer stopped (exit {code}): {self._complaint()}")
        return code

    def stop(self, timeout_s: float = 10.0) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self.log_file is not None:
            self.log_file.close()

    def _complaint(self) -> str:
        if self.log_file is None:
            return "see its output above"
        self.log_file.seek(0)
        text = self.log_file.read().decode(errors="replace")
        lines = [_ANSI.sub("", line).strip() for line in text.splitlines() if line.strip()]
        for line in reversed(lines):
            match = re.match(r"^\S+\s+(ERROR|WARN)\s+\S+?:\s+(.*)$", line)
            if match:
                return match.group(2)
        return lines[-1] if lines else "no reason given"


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def serve(
    path: str | Path,
    *,
    web_port: int = 9090,
    grpc_port: int = 9876,
    quiet: bool = True,
    timeout_s: float = 60.0,
) -> Viewer:
    """Serve ``path`` with Rerun's web viewer on http://127.0.0.1:``web_port`` (its gRPC server on
    ``grpc_port``), both bound to 127.0.0.1 only; returns once it accepts connections. ``quiet`` keeps
    its log lines off the terminal (they are kept for the error if it fails). Raises
    :class:`RecordingError` if it cannot be started or stops before it listens."""
    command = [
        rerun_executable(),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--web-viewer-port",
        str(web_port),
        "--port",
        str(grpc_port),
        str(path),
    ]
    log_file: IO[bytes] | None = tempfile.TemporaryFile() if quiet else None  # noqa: SIM115 - Viewer owns it
    env = {**os.environ, "RUST_LOG": "warn", "NO_COLOR": "1"} if quiet else None
    try:
        process = subprocess.Popen(command, stdout=log_file, stderr=log_file, env=env)
    except OSError as exc:
        if log_file is not None:
            log_file.close()
        raise RecordingError(f"cannot start the Rerun web viewer: {exc.strerror or exc}") from exc
    grpc = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
    viewer = Viewer(process, f"http://127.0.0.1:{web_port}/?url={grpc}", log_file)
    try:
        deadline = time.monotonic() + timeout_s
        while not _listening(web_port):
            if process.poll() is not None:
                raise RecordingError(f"the Rerun web viewer did not start: {viewer._complaint()}")
            if time.monotonic() > deadline:
                raise RecordingError(
                    f"the Rerun web viewer did not listen on port {web_port} in {timeout_s:g} s"
                )
            time.sleep(0.05)
    except BaseException:
        viewer.stop()
        raise
    return viewer


def check_ports(*ports: int) -> None:
    """Raise :class:`RecordingError` if one of ``ports`` on 127.0.0.1 is taken: called before the
    work, so that :func:`serve` after it does not fail for a port in use."""
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the servers bind
            try:
                sock.bind(("127.0.0.1", port))
            except OSError as exc:
                raise RecordingError(f"port {port} on 127.0.0.1 is in use ({exc.strerror or exc})") from None


def _listening(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.2)
        return sock.connect_ex(("127.0.0.1", port)) == 0
