"""``python -m workbench.cli`` (torchrun needs a module to run)."""

import sys

from . import main

sys.exit(main())
