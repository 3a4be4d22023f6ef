"""Cell geometry of the chute mesh: the local nodes, each cell's nodes, its Jacobians.

The dolfinx 0.5.2–specific geometry accessors of the package are here,
:func:`_coordinates` and :func:`_cell_nodes` (``msh.geometry.x`` of shape (N, 3),
``msh.geometry.dofmap`` an ``AdjacencyList``); :func:`signed_volumes` and
:func:`corner_jacobians` work on plain arrays.  Both :mod:`geometry.chute` (orienting and
measuring the flat slab) and :mod:`geometry.motion` (checking a moved mesh) use them.
"""

from __future__ import annotations

import numpy as np


def _coordinates(msh) -> np.ndarray:
    """The local geometry nodes' coordinates, a writable (N, 3) view (dolfinx 0.5.2)."""
    return msh.geometry.x


def _cell_nodes(msh) -> np.ndarray:
    """Geometry nodes of every local cell, shape (num_cells, 4 or 8) (dolfinx 0.5.2)."""
    nodes_per_cell = {"tetrahedron": 4, "hexahedron": 8}[msh.topology.cell_type.name]
    return msh.geometry.dofmap.array.reshape(-1, nodes_per_cell)


def signed_volumes(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Signed volume ``det[x1 - x0, x2 - x0, x3 - x0] / 6`` of every tetrahedron."""
    x0 = x[cells[:, 0]]
    e1, e2, e3 = (x[cells[:, k]] - x0 for k in (1, 2, 3))
    return np.einsum("ij,ij->i", np.cross(e1, e2), e3) / 6.0


def corner_jacobians(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Jacobian determinants of the cells' maps at their corners, shape (num_cells, m).

    A tetrahedron (4 nodes) has one, ``6 × volume``; a trilinear hexahedron (8 nodes, in
    DOLFINx's tensor-product order, node ``a + 2b + 4c`` at reference ``(a, b, c)``) has
    one at each of its 8 corners: the cell is valid when all are positive.
    """
    if cells.shape[1] == 4:
        return 6.0 * signed_volumes(x, cells)[:, None]
    out = np.empty((cells.shape[0], 8))
    for corner in range(8):
        sign = [1.0 if not corner & bit else -1.0 for bit in (1, 2, 4)]
        e = [sign[k] * (x[cells[:, corner ^ bit]] - x[cells[:, corner]])
             for k, bit in enumerate((1, 2, 4))]
        out[:, corner] = np.einsum("ij,ij->i", np.cross(e[0], e[1]), e[2])
    return out
