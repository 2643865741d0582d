"""`python -m microvib` is the `microvib` command."""

import sys

from microvib.cli import main

sys.exit(main())
