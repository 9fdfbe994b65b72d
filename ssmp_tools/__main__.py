"""``python -m ssmp_tools`` is the ``ssmp`` command."""

import sys

from ssmp_tools.entry import main

sys.exit(main())
