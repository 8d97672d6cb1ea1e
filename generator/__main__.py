"""`python -m generator COMMAND ...`: the generator's command line (generator/cli.py)."""

import sys

from generator.cli import main

sys.exit(main())
