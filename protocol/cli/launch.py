"""How both programs start: Ctrl-C handled from the first instruction of ours.

The console scripts (``armhost``, ``armsim-device``) and ``python -m host|firmware_sim`` call
:func:`launch` before anything else is imported. Until the program's :class:`~protocol.cli.console.Console`
takes over, an interrupt ends the process at once with one ``error: interrupted`` line and status 130
(nothing has been opened yet, so there is nothing to clean up); the imports that would otherwise
print a traceback run after this. This module imports nothing but ``os`` and ``_signal``, which
Python has loaded before any program runs (``signal``, the wrapper, is not: it builds its enums
from ``enum``, ``functools`` and ``collections``, ~10 ms of imports during which an interrupt was
Python's traceback), so that the window before it is Python's own start-up and the few
milliseconds of importing the package that calls it.
"""

from __future__ import annotations

import _signal  # type: ignore[import-not-found]  # no stub: the C module under `signal`
import os

TYPE_CHECKING = False  # not typing's: importing typing here would widen the window this closes
if TYPE_CHECKING:
    from collections.abc import Callable
    from types import FrameType
    from typing import NoReturn

__all__ = ["launch"]


def _interrupted_while_starting(signum: int, frame: FrameType | None) -> None:
    os.write(2, b"error: interrupted\n")
    os._exit(130)


def launch(main: Callable[[], Callable[[], int]]) -> NoReturn:
    """Install the start-up interrupt handler, then import and run the program: ``main()`` returns
    the program's entry function (imported inside it, after the handler is in place), whose exit
    status ends the process by :meth:`~protocol.cli.console.Console.exit`."""
    _signal.signal(_signal.SIGINT, _interrupted_while_starting)
    program = main()
    from protocol.cli.console import Console

    Console.exit(program())
