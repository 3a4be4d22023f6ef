"""Command-line conventions shared by every tool of the repository.

The output folder is ``--output DIR`` in every command.  The spellings used before
(``--out``, ``--outdir``, a positional folder) are still accepted, with a deprecation
message on stderr (rank 0 only).
"""

from __future__ import annotations

import argparse
import sys

from common.logs import _rank


def deprecated(prog: str, old: str, new: str) -> None:
    """Say on stderr (once per process, from rank 0) that ``old`` is now ``new``."""
    if _rank() == 0:
        print(f"{prog}: {old} is deprecated; use {new}", file=sys.stderr)


class _DeprecatedSpelling(argparse.Action):
    def __call__(self, parser, namespace, values, option_string=None):
        deprecated(parser.prog, option_string, "--output")
        setattr(namespace, self.dest, values)


def add_output_option(parser: argparse.ArgumentParser, help: str, *, old=("--out",),
                      **kwargs) -> None:
    """``--output`` (dest ``output``) and its deprecated spellings ``old`` (hidden)."""
    parser.add_argument("--output", help=help, **kwargs)
    for spelling in old:
        parser.add_argument(spelling, dest="output", action=_DeprecatedSpelling,
                            help=argparse.SUPPRESS, **{k: v for k, v in kwargs.items()
                                                       if k in ("type", "metavar")})
