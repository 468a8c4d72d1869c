"""Terminal conventions shared by both programs, ``armhost`` and ``armsim-device`` (it lives in the
package both sides import; nothing of the protocol depends on it).

:class:`Console` runs a command the way Unix tools behave:

- **Ctrl-C**, at any moment from start-up to exit, ends the program with one ``error: interrupted``
  line and exit status 130 — also when a library swallowed the ``KeyboardInterrupt`` on the way
  (the signal is remembered, not only raised), and also when it arrives after the command returned
  (:meth:`Console.exit` leaves without interpreter teardown, in which a signal would otherwise print
  a traceback).
- **A closed stdout** (``… | head``) ends it quietly with status 141, as SIGPIPE ends a Unix tool.
- **A terminal that cannot encode** θ, →, τ… (``PYTHONIOENCODING=cp1252``) gets ASCII stand-ins
  (``th``, ``->``, ``tau``) instead of an encoding error.
- **Log lines** of the packages (``host``, ``protocol``, ``firmware_sim`` loggers) go to stderr as
  ``warning: …`` (the default level), ``note: …`` with ``-v``, ``debug: …`` with ``-vv``; ``-q``
  keeps only errors.
"""

from __future__ import annotations

import codecs
import contextlib
import io
import logging
import os
import signal
import sys
from collections.abc import Callable
from types import FrameType
from typing import Any, ClassVar, NoReturn, TextIO

__all__ = ["INTERRUPTED", "PIPE_CLOSED", "Console"]

INTERRUPTED = 130  # 128 + SIGINT
PIPE_CLOSED = 141  # 128 + SIGPIPE
LOGGERS = ("host", "protocol", "firmware_sim")

# What a character the terminal cannot encode is written as.
_ASCII = {
    "θ": "th", "τ": "tau", "ω": "w", "η": "eta", "Σ": "sum ", "Δ": "d", "∫": "int ", "µ": "u", "π": "pi",
    "→": "->", "←": "<-", "≤": "<=", "≥": ">=", "≈": "~", "±": "+/-", "×": "x", "·": "*", "—": "-",
    "–": "-", "…": "...", "°": " deg", "²": "^2", "³": "^3", "′": "'", "−": "-", "✓": "ok", "✗": "x",
    "█": "#", "░": ".",
}  # fmt: skip
_ERRORS = "armsim-ascii"


def _transliterate(error: UnicodeError) -> tuple[str, int]:
    if not isinstance(error, UnicodeEncodeError):
        raise error
    text = error.object[error.start : error.end]
    return "".join(_ASCII.get(ch, "?") for ch in text), error.end


codecs.register_error(_ERRORS, _transliterate)


class _Formatter(logging.Formatter):
    PREFIX: ClassVar[dict[int, str]] = {
        logging.DEBUG: "debug", logging.INFO: "note", logging.WARNING: "warning"
    }  # fmt: skip

    def format(self, record: logging.LogRecord) -> str:
        prefix = self.PREFIX.get(record.levelno, "error")
        text = record.getMessage()
        if record.exc_info and record.levelno >= logging.ERROR:
            text += "\n" + self.formatException(record.exc_info)
        return f"{prefix}: {text}"


class Console:
    """Signals, encodings, a closed stdout and log lines for one command (see the module doc)."""

    interrupted: ClassVar[bool] = False  # a SIGINT arrived (remembered until the process exits)
    reported: ClassVar[bool] = False  # its error line was written

    def __init__(self, stderr: TextIO | None = None) -> None:
        self._stderr = stderr
        self._handler: logging.Handler | None = None
        self._previous: Any = None
        self._unraisable = sys.unraisablehook

    @property
    def stderr(self) -> TextIO:
        return self._stderr if self._stderr is not None else sys.stderr

    # --- running a command -----------------------------------------------------------------------

    def run(self, command: Callable[[], int]) -> int:
        """Run ``command`` and return its exit status, or 130 if a SIGINT arrived meanwhile, or 141
        if stdout was closed."""
        Console.interrupted = Console.reported = False
        try:
            self._install()  # inside: its handler is the first thing it installs
            code = command()
        except KeyboardInterrupt:
            code = INTERRUPTED
            Console.interrupted = True
        except BrokenPipeError:
            code = self._pipe_closed()
        except BaseException:
            # A library may turn the KeyboardInterrupt into another error on its way up (numpy's
            # import does: an ImportError): what ended the command was the interrupt.
            if not Console.interrupted:
                raise
            code = INTERRUPTED
        finally:
            self._uninstall()
        if Console.interrupted:
            self.interrupt_line()
            code = INTERRUPTED
        return code

    def error(self, message: str) -> None:
        """Write ``error: message`` to stderr."""
        self._write(f"error: {message}\n")

    def interrupt_line(self) -> None:
        """The one ``error: interrupted`` line (written once, however often it is asked for)."""
        if not Console.reported:
            Console.reported = True
            self._write("error: interrupted\n")

    def configure(self, *, debug: bool = False, verbose: int = 0, quiet: bool = False) -> None:
        """Log levels for the packages' loggers; with ``debug``, the Rerun SDK's own log lines too."""
        level = logging.ERROR if quiet else logging.DEBUG if verbose >= 2 else (
            logging.INFO if verbose == 1 or debug else logging.WARNING
        )  # fmt: skip
        for name in LOGGERS:
            logging.getLogger(name).setLevel(level)
        if not debug:  # the Rerun SDK's Rust side logs to the terminal; keep it quiet unless asked
            os.environ.setdefault("RUST_LOG", "off")

    @staticmethod
    def exit(code: int) -> NoReturn:
        """Leave the process with ``code`` (130 if a SIGINT arrived since), skipping interpreter
        teardown: files and links are closed by the commands themselves; what teardown would add
        here is a traceback for a signal that arrives while modules are unloaded."""
        signal.signal(signal.SIGINT, _remember)
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        if Console.interrupted:
            if not Console.reported:
                os.write(2, b"error: interrupted\n")
            code = INTERRUPTED
        os._exit(code)

    # --- set-up -----------------------------------------------------------------------------------

    def _install(self) -> None:
        self._previous = signal.getsignal(signal.SIGINT)
        signal.signal(signal.SIGINT, _interrupt)
        self._unraisable = sys.unraisablehook
        sys.unraisablehook = _unraisable
        for stream in (sys.stdout, sys.stderr):
            _tolerant(stream)
        handler = logging.StreamHandler(self.stderr)
        handler.setFormatter(_Formatter())
        for name in LOGGERS:
            logger = logging.getLogger(name)
            logger.addHandler(handler)
            logger.propagate = False
            if logger.level == logging.NOTSET:
                logger.setLevel(logging.WARNING)
        self._handler = handler

    def _uninstall(self) -> None:
        # from here on a SIGINT is remembered, not raised: the command's own clean-up is over
        signal.signal(signal.SIGINT, _remember if self._previous is None else self._previous)
        sys.unraisablehook = self._unraisable
        if self._handler is not None:
            for name in LOGGERS:
                logging.getLogger(name).removeHandler(self._handler)
            self._handler = None

    def _pipe_closed(self) -> int:
        # Unix tools end silently when the reader goes away; flushing what is buffered would raise
        # again at exit, so stdout is pointed at /dev/null first.
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
        except (OSError, ValueError, io.UnsupportedOperation):
            pass
        return PIPE_CLOSED

    def _write(self, text: str) -> None:
        try:
            self.stderr.write(text)
            self.stderr.flush()
        except (OSError, ValueError):
            pass


def _interrupt(signum: int, frame: FrameType | None) -> None:
    Console.interrupted = True
    raise KeyboardInterrupt


def _remember(signum: int, frame: FrameType | None) -> None:
    Console.interrupted = True


def _unraisable(info: Any) -> None:
    """An interrupt that landed in a ``__del__`` or a callback Python cannot raise from (python-can's
    ``BusABC.__del__``, say) is remembered, not printed; anything else goes to Python's own hook."""
    if isinstance(info.exc_value, KeyboardInterrupt):
        Console.interrupted = True
        return
    sys.__unraisablehook__(info)


def _tolerant(stream: TextIO) -> None:
    """Make ``stream`` write what its encoding cannot as ASCII stand-ins instead of failing."""
    reconfigure = getattr(stream, "reconfigure", None)
    encoding = getattr(stream, "encoding", None)
    if reconfigure is None or not encoding:
        return
    try:
        "θ→τ²°".encode(encoding)
    except (UnicodeEncodeError, LookupError):
        with contextlib.suppress(ValueError, io.UnsupportedOperation):
            reconfigure(errors=_ERRORS)
