"""``python -m fullmodel.report``: deprecated, forwards to ``python -m comparison.report``.

The one place where ``fullmodel`` reaches into ``comparison`` (which depends on it): the
import is inside ``main`` so that nothing but this old command line loads it.
"""

import sys

from common.logs import _rank


def main(argv=None) -> int:
    from comparison.report.__main__ import main as report_main  # see the module docstring

    if _rank() == 0:
        print("python -m fullmodel.report is deprecated; use python -m comparison.report "
              "(same arguments)", file=sys.stderr)
    return report_main(argv)


if __name__ == "__main__":
    sys.exit(main())
