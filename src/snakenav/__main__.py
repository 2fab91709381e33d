"""``python -m snakenav``: the same command line as ``snakenav``."""

import sys

from .cli import main

sys.exit(main())
