"""`python -m jaxstrain`: the command line (same as the `jaxstrain` console script)."""

import sys

from ._cli import main

sys.exit(main())
