r"""Periodic sides y = 0 ≡ y = Ly (and periodic ends x = 0 ≡ x = Lx) by prolongation:
u = P û.

The dofs of a space on the side y = Ly ("images") are identified with their translates
on y = 0 ("sources"); the reduced unknowns û are the values of all the other dofs.  P
has one 1 per row: row i picks û of dof i itself, or of its source if i is an image.
A linear system A u = b of the space (Dirichlet rows included, as dolfinx assembles
them) becomes

    Pᵀ A P û = Pᵀ b,      u = P û ,

the Galerkin system of the periodic subspace (Pᵀ adds the image rows onto their
sources).  A Dirichlet dof and its image carry the same value, so their folded row is
2 (u - g) = 0: still the condition.  This is what dolfinx_mpc does for a periodic
constraint, without its assembly kernels: any matrix dolfinx assembles (nest blocks,
the order-parameter Jacobian) is reduced by ``MatPtAP`` and solved with the unchanged
solvers, on any number of ranks.

The sides must match: the chute's mesh is a structured slab whose side y = Ly is the
translate of y = 0, and x = Lx that of x = 0 (``geometry.chute``); dofs are paired by
their wrapped positions at set-up (a uniform surface), once.  ``P`` keeps the space's
block size, so the reduced velocity block keeps its nodal (3 × 3) structure for
BoomerAMG.
"""

from __future__ import annotations

import numpy as np
from dolfinx import fem
from petsc4py import PETSc
from scipy.spatial import cKDTree


class PeriodicMap:
    """The prolongation P of a space with y = Ly identified with y = 0, and with x = Lx
    identified with x = 0 if ``Lx`` is given (periodic ends; collective).

    A dof on a seam (x = Lx or y = Ly) is an image; its source is the dof at its wrapped
    position (x mod Lx, y mod Ly, z), so the edge x = Lx, y = Ly maps to x = 0, y = 0
    directly, not through a chain of images.
    """

    def __init__(self, V: fem.FunctionSpace, Ly: float | None, tol: float | None = None,
                 Lx: float | None = None):
        if Ly is None and Lx is None:
            raise ValueError("PeriodicMap needs Ly, Lx or both")
        comm = V.mesh.comm
        index_map = V.dofmap.index_map
        bs = V.dofmap.index_map_bs
        n_owned = index_map.size_local
        x = V.tabulate_dof_coordinates()[:n_owned]
        scale = max(Ly or 0.0, Lx or 0.0, float(np.abs(x).max(initial=1.0)))
        tol = 1e-9 * scale if tol is None else tol
        wrapped = x.copy()
        seams = [(axis, L) for axis, L in ((1, Ly), (0, Lx)) if L is not None]
        on_seam = {axis: np.abs(x[:, axis] - L) < tol for axis, L in seams}
        on_line = {axis: np.abs(x[:, axis]) < tol for axis, _ in seams}
        image = np.zeros(n_owned, bool)
        for axis, _ in seams:
            wrapped[on_seam[axis], axis] = 0.0
            image |= on_seam[axis]
        # The sources: dofs on the lines the seams wrap onto, that are not images.
        source = ~image & np.logical_or.reduce([on_line[axis] for axis, _ in seams])
        sides = " and ".join({0: "x = Lx", 1: "y = Ly"}[axis] for axis, _ in seams)
        keep = ~image
        n_reduced = int(keep.sum())
        start = comm.exscan(n_reduced) or 0
        reduced = np.full(n_owned, -1, dtype=np.int64)
        reduced[keep] = start + np.arange(n_reduced)

        # Opposite sides hold as many dofs, seam by seam (collective: all ranks refuse).
        for axis, _ in seams:
            n_images, n_sources = (comm.allreduce(int(a[axis].sum()))
                                   for a in (on_seam, on_line))
            if n_images != n_sources:
                what, name = {0: ("ends", "x"), 1: ("sides", "y")}[axis]
                raise ValueError(f"periodic {what} do not match: {n_images} dofs on "
                                 f"{name} = L{name}, {n_sources} on {name} = 0")

        # Pair every owned image with its source, wherever that is owned.
        keys = np.concatenate(comm.allgather(x[source]))
        targets = np.concatenate(comm.allgather(reduced[source]))
        n_images = comm.allreduce(int(image.sum()))
        if image.any():
            distance, nearest = cKDTree(keys).query(wrapped[image])
            if distance.max() > tol:
                raise ValueError(f"periodic sides do not match: a dof on {sides} is "
                                 f"{distance.max():.3g} from every dof it could wrap to")
            reduced[image] = targets[nearest]

        self.comm, self.bs = comm, bs
        self.n_owned, self.n_reduced = n_owned, n_reduced
        self.size_global = comm.allreduce(n_reduced) * bs
        self.images_global = n_images
        self.kept_nodes = keep  # owned nodes that are reduced unknowns (in order)
        self._keep = np.repeat(keep, bs)  # owned entries (scalars) that are reduced unknowns
        columns = (bs * reduced[:, None] + np.arange(bs)).ravel().astype(PETSc.IntType)
        indptr = np.arange(n_owned * bs + 1, dtype=PETSc.IntType)
        self.P = PETSc.Mat().createAIJ(((n_owned * bs, None), (n_reduced * bs, None)),
                                       bsize=bs, csr=(indptr, columns,
                                                      np.ones(n_owned * bs)), comm=comm)
        self.P.assemble()

    # -- vectors -----------------------------------------------------------------------------
    def create_vector(self) -> PETSc.Vec:
        """A reduced vector (û)."""
        return self.P.createVecRight()

    def restrict(self, u: PETSc.Vec, out: PETSc.Vec) -> PETSc.Vec:
        """û from a periodic u: its own values at the reduced dofs (local, no sum)."""
        out.array[:] = self.restrict_values(u.array_r)
        return out

    def restrict_values(self, owned: np.ndarray) -> np.ndarray:
        """:meth:`restrict` of this rank's owned values (an array, not a Vec)."""
        return owned[: self.n_owned * self.bs][self._keep]

    def fold(self, b: PETSc.Vec, out: PETSc.Vec) -> PETSc.Vec:
        """Pᵀ b: a residual or right-hand side of the space onto the reduced dofs."""
        self.P.multTranspose(b, out)
        return out

    def expand(self, u_reduced: PETSc.Vec, u: fem.Function) -> None:
        """u = P û, ghosts updated."""
        self.P.mult(u_reduced, u.vector)
        u.x.scatter_forward()

    # -- matrices ----------------------------------------------------------------------------
    def reduce(self, A: PETSc.Mat, result: PETSc.Mat | None = None,
               columns: PeriodicMap | None = None) -> PETSc.Mat:
        """Pᵀ A P (``columns``: the map of A's column space, if not this one's)."""
        if columns is None or columns is self:
            return A.ptap(self.P, result=result)
        AP = A.matMult(columns.P)
        out = self.P.transposeMatMult(AP, result=result)
        AP.destroy()
        return out

    def destroy(self) -> None:
        self.P.destroy()

