"""`python -m cosim ...` is the `cosim` command."""

import sys

from cosim.app.cli import main

sys.exit(main())
