"""``python -m host`` is ``armhost``."""

from host.cli import entry

entry()
