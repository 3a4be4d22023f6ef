"""The dolfinx release this code targets, checked once at import.

The code targets Debian 12's dolfinx 0.5.2, and ``check_dolfinx_version`` (called by
``fullmodel/__init__.py``) refuses any other release with a clear message, before
anything fails in a less readable way.  This module does *not* hold the
version-specific calls themselves: they are written where they are used, with the
0.5.2 API, in

- ``geometry/chute.py`` (``dolfinx.io.gmshio.model_to_mesh`` and, for the column
  partition, its module's ``create_mesh`` patched to pass a cell partitioner,
  ``msh.geometry.input_global_indices``, ``V.dofmap.list.array``) and
  ``geometry/cells.py`` (``msh.geometry.x``, ``msh.geometry.dofmap`` as an
  ``AdjacencyList``);
- the function spaces (``fem.FunctionSpace``): most of ``fullmodel`` (``stokes.py``,
  ``order_parameter.py``, ``column.py``, ``surface.py``, ``flow.py``, ``output.py``,
  ``simulation.py``, ``solvers/``); the elements (``ufl.FiniteElement``,
  ``ufl.VectorElement``, ``ufl.MixedElement``): ``fullmodel/stokes.py``;
- the PETSc assembly (``dolfinx.fem.petsc``): ``fullmodel/solvers/``, ``column.py``,
  ``surface.py``; the output (``dolfinx.io.XDMFFile``): ``fullmodel/output.py``;
  ``V.dofmap.list``: also ``fullmodel/surface.py``; the vectorized Stokes refill
  (``fullmodel/solvers/stokes_refill.py``: ``msh.geometry.dofmap.array``,
  ``_cpp.la.petsc.create_index_sets``, ``element.needs_dof_transformations``, basix's
  reference numbering, and PETSc 3.18's ``MatSetPreallocationCOO``/``MatSetValuesCOO``
  through ctypes (``fullmodel/solvers/petsc_library.py``, with ``MatProductClear`` for the
  column multigrid's Galerkin products), which petsc4py 3.18 does not wrap; it checks
  itself against dolfinx's assembly and steps aside when it does not apply); the point location
  (``dolfinx.geometry.BoundingBoxTree``, ``compute_collisions``,
  ``compute_colliding_cells``, ``Function.eval``): ``fullmodel/remesh.py``.

Later releases renamed or changed these (``fem.FunctionSpace`` → ``fem.functionspace``,
``ufl.VectorElement`` → ``basix.ufl.element``, ``BoundingBoxTree`` → ``bb_tree``,
gmshio's signature, ``dofmap.list`` an array): porting means those modules, then
``SUPPORTED_DOLFINX`` here.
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
            f"{dolfinx.__version__}. Port the version-specific calls (listed in "
            f"fullmodel/compat.py) first.")
