"""`python -m emrec`: the `emrec` command (emrec.cli)."""

import sys

from .cli import main

sys.exit(main())
