"""``python -m ssmp_tools`` is the ``ssmp`` command."""

import sys

from ssmp_tools.cli import main

sys.exit(main())
