"""The layered chute mesh of the full model and its column-stretching motion.

    chute = build_chute(Lx, Ly, lambda x, y: h0 + 0 * x, nx, ny, nz, grading=2.0)
    # cell="hexahedron": z-only (uniform-flow) states stay column-independent
    ds = chute.ds()            # ds(Tags.SURFACE), ds(Tags.BOTTOM), ds(Tags.INLET), ...
    move_to_surface(chute, h)  # z = ζ h(x, y); MeshMotionError and mesh unchanged if bad

Per-node arrays (``chute.zeta``, ``chute.layer``, ``chute.column``,
``chute.surface_height_at_nodes()``) follow the local geometry nodes
``chute.msh.geometry.x`` (owned and ghost), not the P1 dof order:

- ``h`` as a P1 (Q1 on hexahedra) function constant along columns:
  ``u.x.array[:] = chute.surface_height_at_nodes()[chute.node_of_p1_dof(V)]``
  (a per-column array ``H`` of length ``(nx+1)(ny+1)`` gives ``H[chute.column]`` per node);
- the mesh velocity of a move from ``h_old`` to ``h_new`` over ``dt`` is vertical,
  ``w_z = ζ (h_new - h_old) / dt`` at the nodes, P1 in each cell;
- after a move, forms see the new coordinates at the next assembly; anything derived
  from coordinates (``BoundingBoxTree``, tabulated dof coordinates) must be rebuilt.
"""

from geometry.cells import corner_jacobians, signed_volumes
from geometry.chute import PARTITIONS, Chute, Tags, build_chute, column_blocks, layer_levels
from geometry.motion import (
    MeshMotionError,
    Quality,
    check_quality,
    heights_at_nodes,
    move_to_surface,
    quality,
)

__all__ = [
    "PARTITIONS",
    "Chute",
    "MeshMotionError",
    "Quality",
    "Tags",
    "build_chute",
    "column_blocks",
    "check_quality",
    "corner_jacobians",
    "heights_at_nodes",
    "layer_levels",
    "move_to_surface",
    "quality",
    "signed_volumes",
]
