import sys

from fullmodel.cli import main

sys.exit(main())
