"""`python -m jaxstrain`: the command line (same as the `jaxstrain` console script)."""

import sys

from ._cli._main import main

sys.exit(main())
