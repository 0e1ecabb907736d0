"""Run a ``fwflock`` command with the retired settings that ``--set`` refuses (``sigma_units``,
``leader_setpoint_obs``), as the studies in docs/research/ that measured them did.

The package keeps those fields only so that old runs and policy files load and fly as they were
trained; this script is how the research notebook's commands that set them run again::

    python experiments/legacy.py -- train --embedding semp --preset scaled --episodes 3000 --compile \\
        --set sigma_units=half_range --out runs/semp_rs_3000
"""

from __future__ import annotations

import sys

import fwflock.cli
import fwflock.cli.common


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = argv[1:] if argv[:1] == ["--"] else argv
    fwflock.cli.common.ALLOW_RETIRED = True
    try:
        return fwflock.cli.main(command)
    finally:
        fwflock.cli.common.ALLOW_RETIRED = False


if __name__ == "__main__":
    sys.exit(main())
