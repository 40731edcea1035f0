"""`python -m vmlab ARGS` is `vmlab ARGS`."""

import sys

from .cli import main

sys.exit(main())
