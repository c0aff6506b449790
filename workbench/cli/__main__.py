"""``python -m workbench.cli`` (torchrun needs a module to run)."""

import sys

from . import main

# Guarded: spawned DataLoader workers import this module again, as __mp_main__.
if __name__ == "__main__":
    sys.exit(main())
