"""``armhost``: the host's command line. One module per subcommand, each with ``add_parser()``.

Errors of the host's and the protocol's error trees (``host.errors``, ``protocol.errors``: bad input,
a failed link or stream, a bad file), ``OSError`` and ``ValueError`` (a value the in-process simulator
cannot represent) become ``error: <message>`` on stderr and exit status 1 (argparse's own usage
errors, one ``error:`` line too, exit with 2); ``--debug`` shows the traceback instead. Anything
else keeps its traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from host.cli import plan, replay, reproduce, run
from host.errors import HostError
from protocol.errors import ProtocolError

__all__ = ["build_parser", "main"]

SUBCOMMANDS = (plan, run, replay, reproduce)


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one ``error: …`` line naming the command (and exit 2)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="armhost",
        description=(
            "Host side of the arm simulator: plans minimum gravity-holding-energy joint paths "
            "on the power map W = τ1² + τ2² of a two-link arm."
        ),
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=Parser)
    for module in SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (HostError, ProtocolError, ValueError, OSError) as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
