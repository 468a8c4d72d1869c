"""``python -m host`` is ``armhost``."""

import sys

from host.cli import main

sys.exit(main())
