"""``python -m weldsense.cli`` — the same as the ``weldsense`` console script."""

import sys

from . import main

sys.exit(main())
