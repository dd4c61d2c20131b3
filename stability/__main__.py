"""``python -m stability``: the ``stabmap`` command."""

import sys

from .cli import main

sys.exit(main())
