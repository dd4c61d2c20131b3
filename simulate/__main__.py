"""``python -m simulate``: the ``ringsim`` command."""

import sys

from .cli import main

sys.exit(main())
