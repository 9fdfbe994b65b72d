"""The ``ssmp`` console script (and ``python -m ssmp_tools``).

``ssmp ctl`` goes to the mission socket's client before the rest of the command line is
imported: a planner, a joystick bridge or a test calls it many times while the daemon runs on the
same computer, and importing the whole CLI (settings, simulator, DBC tooling) costs ~0.8 s of CPU
against ~0.05 s for the client — on a one-CPU guest that was enough to stall the daemon's loop
past its encoder timeout. Everything else is :func:`ssmp_tools.cli.main`.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``ssmp ARGV`` and return its exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["ctl"]:
        from firmware_py.mission.client import main as ctl_main

        return ctl_main(args[1:])
    from ssmp_tools.cli import main as cli_main

    return cli_main(args)
