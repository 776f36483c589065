"""``python -m comanip``: the command line of :mod:`comanip.cli`."""

from __future__ import annotations

import sys

from comanip.cli import main

if __name__ == "__main__":
    sys.exit(main())
