"""The layered chute mesh of the full model and its column-stretching motion.

    chute = build_chute(Lx, Ly, lambda x, y: h0 + 0 * x, nx, ny, nz, grading=2.0)
    ds = chute.ds()            # ds(Tags.SURFACE), ds(Tags.BOTTOM), ...
    move_to_surface(chute, h)  # z = ζ h(x, y); raises MeshMotionError, mesh unchanged
"""

from geometry.chute import Chute, Tags, build_chute, layer_levels
from geometry.motion import (
    MeshMotionError,
    Quality,
    check_quality,
    heights_at_nodes,
    move_to_surface,
    quality,
    signed_volumes,
)

__all__ = [
    "Chute",
    "MeshMotionError",
    "Quality",
    "Tags",
    "build_chute",
    "check_quality",
    "heights_at_nodes",
    "layer_levels",
    "move_to_surface",
    "quality",
    "signed_volumes",
]
