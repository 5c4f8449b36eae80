"""``python -m granular_fluidity.cli``: the ``granular-fluidity`` command line."""

import sys

from .main import main

sys.exit(main())
