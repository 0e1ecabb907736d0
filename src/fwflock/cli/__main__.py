"""``python -m fwflock.cli``."""

import sys

from fwflock.cli import main

sys.exit(main())
