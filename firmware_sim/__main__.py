"""``python -m firmware_sim`` is ``armsim-device``; :func:`entry` is also its console script."""

from __future__ import annotations

TYPE_CHECKING = False  # not typing's: this module must stay light (it starts the console script)
if TYPE_CHECKING:
    from collections.abc import Callable


def entry() -> None:  # pragma: no cover - the console script; tests call firmware_sim.cli.main()
    """:func:`firmware_sim.cli.main` under :func:`protocol.cli.launch.launch`, which handles Ctrl-C from
    before the first import of it."""
    from protocol.cli.launch import launch

    def program() -> Callable[[], int]:
        from firmware_sim.cli import main

        return main

    launch(program)


if __name__ == "__main__":
    entry()
