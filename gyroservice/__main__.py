"""``python -m gyroservice``: the ``gyroservice`` command line."""

import sys

from .cli import main

sys.exit(main())
