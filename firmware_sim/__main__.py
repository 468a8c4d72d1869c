"""``python -m firmware_sim`` is ``armsim-device``."""

from firmware_sim import entry

entry()
