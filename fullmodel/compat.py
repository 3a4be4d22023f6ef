"""The dolfinx-release-specific pieces, in one place.

The code targets Debian 12's dolfinx 0.5.2.  Later releases renamed or
changed what is collected here (``fem.FunctionSpace`` → ``fem.functionspace``,
``ufl.VectorElement`` → ``basix.ufl.element``, ``BoundingBoxTree`` →
``bb_tree``, gmshio's signature); port this file, not the physics.
"""

from __future__ import annotations

import dolfinx

SUPPORTED_DOLFINX = ("0.5.2",)


class UnsupportedDolfinx(ImportError):
    pass


def check_dolfinx_version() -> None:
    if dolfinx.__version__ not in SUPPORTED_DOLFINX:
        raise UnsupportedDolfinx(
            f"this code targets dolfinx {' or '.join(SUPPORTED_DOLFINX)} (Debian 12); found "
            f"{dolfinx.__version__}. Port fullmodel/compat.py (and geometry's gmsh import) first.")
