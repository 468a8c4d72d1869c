"""``armhost``: the host's command line. One module per subcommand, each with ``add_parser()``; they
parse, call the library (``host.experiment``, ``host.report``, …) and print, and import no other
subcommand (shared argument helpers live in :mod:`host.arguments`).

Errors of the host's and the protocol's error trees (``host.errors``, ``protocol.errors``: bad input,
a failed link or stream, a bad file), ``OSError`` and ``ValueError`` become ``error: <message>`` on
stderr and exit status 1 (argparse's own usage errors, one ``error:`` line too, exit with 2; a
comparison whose motions were not followed exits with 3); ``--debug`` shows the traceback instead.
Ctrl-C, at any moment from start-up to exit, is one ``error: interrupted`` line and exit status 130.
A closed stdout (``armhost plan … | head``) ends the program quietly, as it ends Unix tools.

This module imports nothing heavy at import time, so that an interrupt while the program starts is
handled like any other.
"""

from __future__ import annotations

import sys

TYPE_CHECKING = False  # not typing's: importing typing would lengthen the start-up (see entry())
if TYPE_CHECKING:
    from collections.abc import Sequence

    from protocol.cli.console import Console

__all__ = ["entry", "main"]

SUBCOMMANDS = ("plan", "run", "replay", "reproduce", "atlas")
VALUE_MAY_BE_NEGATIVE = ("--start", "--goal", "--goals-from")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``armhost`` with ``argv`` (default: the command line); returns the exit status."""
    from protocol.cli.console import Console

    console = Console()
    return console.run(lambda: _dispatch(sys.argv[1:] if argv is None else list(argv), console))


def _dispatch(argv: list[str], console: Console) -> int:
    import argparse
    import importlib
    from typing import NoReturn

    from host.arguments import join_negative_values
    from host.errors import HostError
    from protocol.errors import ProtocolError

    class Parser(argparse.ArgumentParser):
        """argparse, but a usage error is one ``error: …`` line naming the command (and exit 2)."""

        def error(self, message: str) -> NoReturn:
            self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")

    parser = Parser(
        prog="armhost",
        description=(
            "Host side of the arm simulator: plans energy-optimal motions of a two-link arm (by default "
            "the motion the energy model says spends least supply energy; the paper's gravity-map "
            "paths on W = τ1² + τ2² are selectable), streams them to a controller and measures them."
        ),
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors, and the SDK's logs")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log lines (repeatable)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only errors on stderr")
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=Parser)
    for name in SUBCOMMANDS:
        importlib.import_module(f"host.cli.{name}").add_parser(sub)
    args = parser.parse_args(join_negative_values(argv, VALUE_MAY_BE_NEGATIVE))
    console.configure(debug=args.debug, verbose=args.verbose, quiet=args.quiet)
    try:
        return int(args.func(args))
    except (HostError, ProtocolError, ValueError, OSError) as exc:
        if args.debug or isinstance(exc, BrokenPipeError):
            raise
        console.error(str(exc))
        return 1


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("armsim")
    except PackageNotFoundError:  # run from a source tree that is not installed
        return "(not installed)"


def entry() -> None:  # pragma: no cover - the console script; tests call main()
    """The ``armhost`` console script and ``python -m host``: :func:`main` under
    :func:`protocol.cli.launch.launch` (Ctrl-C handled from the first instruction, an exit no late signal
    turns into a traceback)."""
    from protocol.cli.launch import launch

    launch(lambda: main)
