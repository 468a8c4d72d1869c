"""The virtual controller: fixed-point firmware and the simulated hardware it drives.

``python -m firmware_sim serve`` runs it as a process behind a serial port or a CAN adapter.
"""

from __future__ import annotations

TYPE_CHECKING = False  # not typing's: this module must stay light (it starts the console script)
if TYPE_CHECKING:
    from collections.abc import Callable


def entry() -> None:  # pragma: no cover - the console script; tests call firmware_sim.cli.main()
    """The ``armsim-device`` console script and ``python -m firmware_sim``: :func:`firmware_sim.cli.main`
    under :func:`protocol.launch.launch`, which handles Ctrl-C from before the first import of it."""
    from protocol.launch import launch

    def program() -> Callable[[], int]:
        from firmware_sim.cli import main

        return main

    launch(program)
