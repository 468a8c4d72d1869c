"""``python -m firmware_sim`` is ``armsim-device``."""

import sys

from firmware_sim.cli import main

sys.exit(main())
