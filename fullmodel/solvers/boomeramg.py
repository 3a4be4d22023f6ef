"""The BoomerAMG V-cycle the Stokes solvers share (PETSc options, relative to a
sub-solver's prefix): the velocity block's AMGs (:mod:`fullmodel.solvers.stokes_solver`)
and the column multigrid's coarsest solver (:mod:`fullmodel.solvers.column_multigrid`)."""

from __future__ import annotations

from typing import Any

__all__ = ["BOOMERAMG"]

# One BoomerAMG V-cycle: with velocity_amg = "nodal" on the vector P2 velocity block, nodal
# ("systems") coarsening on the 3 components of each node; with "components" the same
# options (but the nodal coarsening) on each component's block.  HMIS coarsening with ext+i
# interpolation truncated to 4 entries, no aggressive coarsening, one hybrid
# Gauss-Seidel sweep down (forward) and up (backward).  Strong threshold 0.7:
# on chute meshes with cells 2, 4, 8 times wider than high it gave 44, 41, 37
# outer iterations where 0.5 gave 49, 61, 86 (the vertical couplings dominate); for the
# component AMGs at aspect 8 (1.1e5 DOFs), 54 against 90 with 0.5 and 120 with 0.25.
# (Those counts are the block-diagonal preconditioner's that "upper" amounted to before
# the night of 2026-12-17; with the triangular one, component AMGs: 0.7 gives 30-34 at
# aspect 2 and 8, 0.4 gives 29-32 at aspect 2 but 39-44 at aspect 8.)
BOOMERAMG: dict[str, Any] = {
    "pc_type": "hypre",
    "pc_hypre_type": "boomeramg",
    "pc_hypre_boomeramg_max_iter": 1,
    "pc_hypre_boomeramg_tol": 0.0,
    "pc_hypre_boomeramg_coarsen_type": "HMIS",
    "pc_hypre_boomeramg_interp_type": "ext+i",
    "pc_hypre_boomeramg_P_max": 4,
    # Drop interpolation weights below 0.3 of a row's largest: same iterations,
    # lower operator complexity (solve 7.4 s -> 6.6 s at 1.1e5 DOFs).
    "pc_hypre_boomeramg_truncfactor": 0.3,
    "pc_hypre_boomeramg_agg_nl": 0,
    "pc_hypre_boomeramg_strong_threshold": 0.7,
    "pc_hypre_boomeramg_nodal_coarsen": 4,
    "pc_hypre_boomeramg_relax_type_down": "SOR/Jacobi",
    "pc_hypre_boomeramg_relax_type_up": "backward-SOR/Jacobi",
    "pc_hypre_boomeramg_relax_type_coarse": "Gaussian-elimination",
}
