"""``python -m firmware_py`` is the ``ssmp`` command."""

import sys

from firmware_py.runtime.cli import main

sys.exit(main())
