r"""The monolithic Taylor–Hood Stokes operator refilled from vectorized element matrices.

In the kept-factorization time loop the operator [[A, Bᵀ], [B, 0]] is reassembled on
every step because the mesh moved.  dolfinx's ``assemble_matrix_block`` spends about
90 % of that in PETSc's entry-by-entry insertion (``MatSetValuesLocal`` through a
local sub-matrix: 0.21 of 0.23 s for the velocity block of the report's full chute
with an empty kernel, measured 2026-12-17).  Here the element matrices of all cells
are computed at once with numpy on affine tetrahedra into one array, in an order
fixed at construction, and handed to PETSc's COO assembly (``MatSetPreallocationCOO``
once, ``MatSetValuesCOO`` per refill: PETSc sums the repeated entries and sends those
of other ranks' rows itself).  petsc4py 3.18 does not wrap the COO calls: they are
called through ctypes on the PETSc library petsc4py loaded
(:func:`fullmodel.solvers.petsc_library.petsc_library`).

The terms are those of :func:`fullmodel.stokes.stokes_operator` with a constant
viscosity η: for velocity test ψ e_c and trial φ e_d,

    2η D(φ e_d):D(ψ e_c) = η (δ_cd ∇φ·∇ψ + ∂_c φ ∂_d ψ),     -p ∇·w → -ψ_p ∂_c φ_m,

integrated exactly (degree 2: products of P2 gradients and of P1 with P2 gradients)
with the reference tensors R_ab = ∫ ∂_a φ_m ∂_b φ_n and P_a = ∫ ∂_a φ_m ψ_n of basix's
elements, mapped by each cell's Jacobian.  Dirichlet rows and columns are dropped (negative
COO indices) and a unit diagonal put on owned Dirichlet rows, as dolfinx does; the
explicit zeros dolfinx keeps there are not stored.

:meth:`OperatorRefill.check` compares a refill with dolfinx's own assembly: the solver
calls it at construction and falls back to dolfinx's assembly if they differ, so the
form in ``stokes.py`` stays the definition.
"""

from __future__ import annotations

import ctypes

import basix
import numpy as np
from dolfinx import cpp as _cpp
from dolfinx import fem
from petsc4py import PETSc

from fullmodel.solvers.petsc_library import PetscLibraryNotFound, petsc_library

# Degree-2 rule on the reference tetrahedron (4 points, weights 1/24): exact for the
# products here.
_A, _B = 0.5854101966249685, 0.1381966011250105
_POINTS = np.array([[_B, _B, _B], [_A, _B, _B], [_B, _A, _B], [_B, _B, _A]])
_WEIGHTS = np.full(4, 1.0 / 24.0)


def _reference_tensors():
    """R[a, b, m, n] = ∫ ∂_a φ_m ∂_b φ_n and P[a, m, n] = ∫ ∂_a φ_m ψ_n on the reference
    tetrahedron (φ: P2, ψ: P1, basix's reference numbering)."""
    p2 = basix.create_element(basix.ElementFamily.P, basix.CellType.tetrahedron, 2)
    p1 = basix.create_element(basix.ElementFamily.P, basix.CellType.tetrahedron, 1)
    d2 = p2.tabulate(1, _POINTS)[1:, :, :, 0]  # (3, q, 10)
    v1 = p1.tabulate(0, _POINTS)[0, :, :, 0]  # (q, 4)
    R = np.einsum("q,aqm,bqn->abmn", _WEIGHTS, d2, d2)
    P = np.einsum("q,aqm,qn->amn", _WEIGHTS, d2, v1)
    return R, P


def _petsc_library() -> ctypes.CDLL:
    try:
        return petsc_library()
    except PetscLibraryNotFound as error:
        raise RefillNotApplicable(str(error)) from error


_INSERT_VALUES = 1  # PETSc's InsertMode


def _global_indices(index_map, bs: int) -> np.ndarray:
    """Global indices of a space's local (owned, then ghost) dofs, unrolled by ``bs``."""
    n = index_map.size_local + index_map.num_ghosts
    nodes = index_map.local_to_global(np.arange(n, dtype=np.int32)).astype(np.int64)
    return (bs * nodes[:, None] + np.arange(bs)).ravel()


class RefillNotApplicable(ValueError):
    """The spaces or mesh are not what this refill computes (the caller assembles)."""


LAYOUTS = ("block", "nest")


class OperatorRefill:
    """The operator of ``assemble_matrix_block(a, bcs)`` as a PETSc AIJ matrix
    (:attr:`matrix`, the same layout and global numbering as ``reference``, dolfinx's
    assembled block matrix), refilled by :meth:`refill` for the current mesh geometry;
    with ``layout = "nest"`` that of ``assemble_matrix_nest(a, bcs)``, a MatNest of three
    AIJ blocks [[A, Bᵀ], [B, None]] in V's and Q's own numberings (the iterative
    solvers').  ``V``: vector P2, ``Q``: P1, on an affine tetrahedral mesh."""

    def __init__(self, V: fem.FunctionSpace, Q: fem.FunctionSpace, eta, bcs,
                 reference: PETSc.Mat, layout: str = "block"):
        if layout not in LAYOUTS:
            raise ValueError(f"unknown layout {layout!r}; expected one of {LAYOUTS}")
        msh = V.mesh
        if msh.topology.cell_name() != "tetrahedron" or msh.geometry.cmap.degree != 1:
            raise RefillNotApplicable("needs an affine tetrahedral mesh")
        if (V.dofmap.index_map_bs != 3 or V.dofmap.dof_layout.num_dofs != 10
                or Q.dofmap.index_map_bs != 1 or Q.dofmap.dof_layout.num_dofs != 4):
            raise RefillNotApplicable("needs vector P2 velocity and P1 pressure")
        if V.element.needs_dof_transformations:
            raise RefillNotApplicable("needs a P2 element without dof transformations")
        if not (isinstance(eta, fem.Constant) and np.ndim(eta.value) == 0
                or isinstance(eta, (int, float))):
            raise RefillNotApplicable("needs a constant scalar viscosity")
        if PETSc.IntType != np.int32 and PETSc.IntType != np.int64:
            raise RefillNotApplicable(f"unexpected PetscInt {PETSc.IntType}")
        self.msh, self.eta, self.layout = msh, eta, layout
        self.R, self.P = _reference_tensors()
        nc = msh.topology.index_map(3).size_local  # dolfinx integrates over owned cells
        self.n_cells = nc
        self.nodes = msh.geometry.dofmap.array.reshape(-1, 4)[:nc]
        if layout == "block":
            # The block matrix's local numbering (dolfinx's index sets), then global.
            is_u, is_p = _cpp.la.petsc.create_index_sets(
                [(V.dofmap.index_map, 3), (Q.dofmap.index_map, 1)])
            to_global = reference.getLGMap()[0]
            gu = to_global.apply(is_u.getIndices())
            gp = to_global.apply(is_p.getIndices())
        else:  # each space's own global numbering, V's unrolled (3 per node)
            gu, gp = (_global_indices(space.dofmap.index_map, bs)
                      for space, bs in ((V, 3), (Q, 1)))
        vdofs = V.dofmap.list.array.reshape(-1, 10)[:nc]
        urow = gu[3 * vdofs[:, None, :] + np.arange(3)[None, :, None]]  # (nc, 3, 10)
        prow = gp[Q.dofmap.list.array.reshape(-1, 4)[:nc]]  # (nc, 4)
        # Dirichlet dofs (V's unrolled local dofs, sub-space conditions too).
        owned_u = V.dofmap.index_map.size_local * 3
        bc_local = [np.asarray(bc.dof_indices()[0]) for bc in bcs]
        bc_local = np.unique(np.concatenate(bc_local)) if bc_local else np.zeros(0, int)
        bc_global = np.zeros(0, dtype=gu.dtype) if bc_local.size == 0 else gu[bc_local]
        bc_owned = gu[bc_local[bc_local < owned_u]]
        # Entries in the order of values(): [z, c, d, m, n] (uu), the Dirichlet diagonal,
        # [z, c, m, n] (up), its transpose (pu); in the nest the first two are A's.
        uu_r = np.broadcast_to(urow[:, :, None, :, None], (nc, 3, 3, 10, 10))
        uu_c = np.broadcast_to(urow[:, None, :, None, :], (nc, 3, 3, 10, 10))
        up_r = np.broadcast_to(urow[:, :, :, None], (nc, 3, 10, 4))
        up_c = np.broadcast_to(prow[:, None, None, :], (nc, 3, 10, 4))
        n_uu, n_up, n_bc = nc * 900, nc * 120, bc_owned.size
        rows = np.concatenate([uu_r.ravel(), bc_owned, up_r.ravel(), up_c.ravel()])
        cols = np.concatenate([uu_c.ravel(), bc_owned, up_c.ravel(), up_r.ravel()])
        # Entries in a Dirichlet row or column of A (B's pressure indices are never one:
        # in the nest they are another numbering, so only the velocity index is tested).
        in_bc = np.isin(urow, bc_global)  # (nc, 3, 10)
        drop_up = np.broadcast_to(in_bc[:, :, :, None], (nc, 3, 10, 4)).ravel()
        dropped = np.concatenate([
            (in_bc[:, :, None, :, None] | in_bc[:, None, :, None, :]).ravel(),
            np.zeros(n_bc, dtype=bool), drop_up, drop_up])
        rows = rows.astype(PETSc.IntType)
        cols = cols.astype(PETSc.IntType)
        rows[dropped] = -1  # ignored by MatSetValuesCOO
        cols[dropped] = -1
        self.sizes = (n_uu, n_up)
        self._values = np.empty(rows.size, dtype=PETSc.ScalarType)
        self._values[n_uu:n_uu + n_bc] = 1.0
        # The COO matrices and their slices of the entries.
        a, b, c = n_uu + n_bc, n_uu + n_bc + n_up, rows.size
        if layout == "block":
            parts = [((0, c), reference)]
        else:
            parts = [((0, a), reference.getNestSubMatrix(0, 0)),
                     ((a, b), reference.getNestSubMatrix(0, 1)),
                     ((b, c), reference.getNestSubMatrix(1, 0))]
        self._lib = _petsc_library()
        self._blocks, self._slices = [], []
        for (lo, hi), like in parts:
            M = PETSc.Mat().create(msh.comm)  # the solver's garbage_cleanup comm
            M.setSizes(like.getSizes())
            M.setBlockSizes(*like.getBlockSizes())  # A's 3: the component AMG splits by it
            M.setType(PETSc.Mat.Type.AIJ)
            self._blocks.append(M)
            self._slices.append((lo, hi))
            r, k = rows[lo:hi], cols[lo:hi]
            err = self._lib.MatSetPreallocationCOO(M.handle, r.size, r.ctypes.data,
                                                   k.ctypes.data)
            if err:
                for M in self._blocks:
                    M.destroy()
                raise RefillNotApplicable(f"MatSetPreallocationCOO failed (PETSc error {err})")
        if layout == "block":
            self.matrix = self._blocks[0]
        else:
            A, Bt, B = self._blocks
            self.matrix = PETSc.Mat().createNest([[A, Bt], [B, None]], comm=msh.comm)

    def values(self) -> np.ndarray:
        """Every element entry for the current geometry, in the order of ``__init__``
        (the unit Dirichlet diagonal last, set once)."""
        x = self.msh.geometry.x[self.nodes]  # (nc, 4, 3)
        J = np.swapaxes(x[:, 1:] - x[:, :1], 1, 2)  # J[:, i, a] = ∂x_i/∂X_a
        K = np.linalg.inv(J)  # K[:, a, i] = ∂X_a/∂x_i
        det = np.abs(np.linalg.det(J))
        eta = float(self.eta.value) if isinstance(self.eta, fem.Constant) else float(self.eta)
        nc = self.n_cells
        n_uu, n_up = self.sizes
        n_bc = self._values.size - n_uu - 2 * n_up
        out = self._values
        uu = out[:n_uu].reshape(nc * 9, 100)
        # η ∂_c φ_n ∂_d φ_m = η Σ_ab K[a,d] K[b,c] R[a,b,m,n] |det J| at [z, c, d, m, n]
        KK = np.einsum("zad,zbc,z->zcdab", K, K, eta * det).reshape(nc * 9, 9)
        np.matmul(KK, self.R.reshape(9, 100), out=uu)
        # + δ_cd η ∇φ_m·∇φ_n, ∇φ_m·∇φ_n = Σ_ab (K Kᵀ)[a,b] R[a,b,m,n] |det J|
        C = np.einsum("zai,zbi,z->zab", K, K, eta * det).reshape(nc, 9)
        lap = C @ self.R.reshape(9, 100)
        uu = uu.reshape(nc, 3, 3, 100)
        for c in range(3):
            uu[:, c, c] += lap
        # -∫ ψ_n ∂_c φ_m = -Σ_a K[a,c] P[a,m,n] |det J|, twice (B and Bᵀ)
        start = n_uu + n_bc
        up = out[start:start + n_up].reshape(nc * 3, 40)
        np.matmul(np.einsum("zac,z->zca", K, -det).reshape(nc * 3, 3),
                  self.P.reshape(3, 40), out=up)
        out[start + n_up:start + 2 * n_up] = out[start:start + n_up]
        return out

    def refill(self) -> PETSc.Mat:
        """:attr:`matrix` ← the operator on the current mesh (assembled); returns it."""
        values = self.values()
        for M, (lo, hi) in zip(self._blocks, self._slices, strict=True):
            err = self._lib.MatSetValuesCOO(M.handle, values[lo:hi].ctypes.data,
                                            _INSERT_VALUES)
            if err:
                raise RuntimeError(f"MatSetValuesCOO failed (PETSc error {err})")
        if self.layout == "nest":
            self.matrix.assemble()
        return self.matrix

    def difference(self, reference: PETSc.Mat) -> float:
        """max-row-sum |matrix - reference| / max-row-sum |reference| (collective); for
        the nest the largest of its blocks'."""
        if self.layout == "block":
            pairs = [(reference, self.matrix)]
        else:
            pairs = [(reference.getNestSubMatrix(i, j), M)
                     for (i, j), M in zip(((0, 0), (0, 1), (1, 0)), self._blocks, strict=True)]
        worst = 0.0
        for ref, M in pairs:
            diff = ref.copy()
            diff.axpy(-1.0, M, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
            scale = ref.norm(PETSc.NormType.INFINITY)
            err = diff.norm(PETSc.NormType.INFINITY)
            diff.destroy()
            worst = max(worst, err / scale if scale > 0 else err)
        return worst

    def destroy(self) -> None:
        if self.layout == "nest":
            self.matrix.destroy()
        for M in self._blocks:
            M.destroy()
