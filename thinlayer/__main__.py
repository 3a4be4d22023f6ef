"""``python -m thinlayer``: see ``thinlayer.cli``."""

import sys

from .cli import main

sys.exit(main())
