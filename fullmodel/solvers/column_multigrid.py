r"""A multigrid preconditioner for the velocity block matched to a layer: exact column
solves, horizontal coarsening, and a depth-integrated coarse space
(``velocity_amg = "columns"``).

The velocity block ``A`` (P2, three components per node) of a layer couples most
strongly inside each *column*: the dofs at one ``(x, y)``.  Solved exactly, the columns
leave as slow error the fields that vary smoothly in ``(x, y)``; where the columns are
at least half the layer's depth apart, those have the layer's own vertical profile and
a 2D coarse space holds them.  Where the columns are closer, the smooth fields of
several vertical shapes remain, so the column grid is first coarsened horizontally
(every other grid line, the same vertical levels, bilinear interpolation in ``(x, y)``)
until it is that coarse.  Level by level, with :math:`A_{k+1} = P_k^T A_k P_k`:

.. math::

    y = \omega_k D_k^{-1} r \ (\text{finest level only}), \qquad
    y \leftarrow y + P_k\, \mathrm{cycle}_{k+1}\big(P_k^T (r - A_k y)\big), \qquad
    y \leftarrow y + \omega_k D_k^{-1} (r - A_k y),

and on the coarsest column level the depth integration :math:`P` with one BoomerAMG
V-cycle on :math:`P^T A P` as its cycle.  Here

- :math:`D_k` is :math:`A_k`'s block diagonal over the columns, one block per column and
  component (``couple_components``: one per column), factored exactly by the column's
  owner rank (the lowest rank holding one of its dofs), so a column split between ranks
  is still solved whole; ordered by height, a column's block is banded and its LU
  factors fill nothing outside the band (cost and memory linear in its depth);
- :math:`\omega_k` = ``weight`` / λ_max(D_k⁻¹A_k), λ_max from power iterations;
- :math:`P` has one basis function per column and force direction ``k``: the layer's
  response to a depth-uniform unit force in direction ``k`` (``profile_iterations``
  Richardson steps with the coarsest level's cycle built on the columns' own responses
  :math:`D^{-1} e_k`), restricted to the column;
- the coarsest operator :math:`P^T A P` is a 2D one, three unknowns per column.

Measured (``benchmarks/stokes_solver.py``, 2 ranks, rtol 1e-8 from zero;
``benchmarks/results/stokes_solver_np2_columns*.json``): see the README's Stokes
section.  With the depth integration alone (no horizontal coarsening) GMRES needed
20-22 iterations with cells as wide as the layer is deep, but 35 at half that width,
70 at a third and 113 at a quarter: the horizontal coarsening is what makes the
iterations independent of the cells' width.

Columns are found from the dof coordinates (dofs whose ``(x, y)`` agree to 1e-8 of the
domain size), so any layered mesh whose nodes move vertically qualifies
(``geometry.motion``); the horizontal coarsening needs a tensor grid of columns of one
height (the chute's) and is skipped otherwise.  With periodic sides the rows are the
reduced dofs (the coarsening does not wrap around the seam).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from common.logs import get_logger
from common.memory import return_freed_memory
from fullmodel.solvers.boomeramg import BOOMERAMG
from fullmodel.solvers.petsc_library import PTAP_ALGORITHMS, galerkin_product

log = get_logger(__name__)

__all__ = ["ColumnGrid", "ColumnMultigrid", "COARSE_AMG"]


def _values_at(A: PETSc.Mat, local: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """The entries at global ``indices`` of the distributed vector (in ``A``'s row layout)
    whose owned entries are ``local`` (collective)."""
    r0, r1 = A.getOwnershipRange()
    owned = (indices >= r0) & (indices < r1)
    out = np.empty(indices.size)
    out[owned] = local[indices[owned] - r0]
    needed = np.unique(indices[~owned])
    source = A.createVecLeft()
    source.array[:] = local
    target = PETSc.Vec().createSeq(needed.size, comm=PETSc.COMM_SELF)
    where = PETSc.IS().createGeneral(needed.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
    scatter = PETSc.Scatter().create(source, where, target, None)
    scatter.scatter(source, target, addv=PETSc.InsertMode.INSERT,
                    mode=PETSc.ScatterMode.FORWARD)
    out[~owned] = target.array[np.searchsorted(needed, indices[~owned])]
    for obj in (scatter, where, target, source):
        obj.destroy()
    return out


def _factor_blocks(gid, block, component, dirichlet, height, ei, ej, ev, bs):
    """The LU factors of every block of rows (global ids ``gid``, block keys ``block``)
    from the entries ``(ei, ej, ev)`` inside the blocks, and every row's ``bs`` profiles
    (the block's response to a unit force in each direction, zero at Dirichlet rows
    unless the block's component is Dirichlet throughout, scaled to a peak of 1).

    The rows are ordered block by block, in each by ``height`` (and component): a
    column's operator is then banded (a P2 node couples only to the nodes of its cells,
    at most a layer above and below) and its LU factors in that order fill nothing
    outside the band, about 5 entries a row where the dense inverse had 2 nz + 1.
    Returns the rows' order (indices into ``gid``), the factored sequential matrix in
    that order, and the profiles in ``gid``'s order."""
    m = gid.size
    order = np.lexsort((component, height, block))
    position = np.empty(m, dtype=np.int64)
    position[order] = np.arange(m)
    sorter = np.argsort(gid)
    local_i = position[sorter[np.searchsorted(gid, ei, sorter=sorter)]]
    local_j = position[sorter[np.searchsorted(gid, ej, sorter=sorter)]]
    factor = _aij(PETSc.COMM_SELF, m, m, local_i, local_j, ev)
    natural = factor.getOrdering("natural")
    factor.factorLU(*natural, {"fill": 1.0})
    for ordering in natural:
        ordering.destroy()
    # The profiles: each direction's unit load on the free rows of its component (on
    # all its rows in a block where it has no free row), solved for every block at once.
    keys, which_block = np.unique(block, return_inverse=True)
    free = ~dirichlet
    has_free = np.zeros((keys.size, bs), bool)
    np.logical_or.at(has_free, (which_block[free], component[free]), True)
    load, response = factor.createVecRight(), factor.createVecLeft()
    profiles = np.empty((m, bs))
    for k in range(bs):
        on = (component == k) & (free | ~has_free[which_block, k])
        load.array[:] = on[order]
        factor.solve(load, response)
        profiles[order, k] = response.array_r
    load.destroy()
    response.destroy()
    peak = np.zeros((keys.size, bs))
    np.maximum.at(peak, which_block, np.abs(profiles))
    profiles /= np.where(peak[which_block] > 0, peak[which_block], 1.0)
    return order, factor, profiles


class _ColumnSolves:
    """ω D⁻¹ applied as a matrix would be (``mult``, ``mult_add``): the columns' rows
    scattered to their owner rank, solved with its factors (:func:`_factor_blocks`) and
    scattered back (each row is in exactly one rank's factors)."""

    def __init__(self, template: PETSc.Vec, rows: np.ndarray, factor: PETSc.Mat):
        self.factor, self.weight = factor, 1.0
        self.rhs, self.solution = factor.createVecRight(), factor.createVecLeft()
        where = PETSc.IS().createGeneral(rows.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
        self.scatter = PETSc.Scatter().create(template, where, self.rhs, None)
        where.destroy()

    @property
    def rows(self) -> int:
        """The rows this rank's factors solve (its owned columns')."""
        return self.rhs.getSize()

    def scale(self, weight: float) -> None:
        self.weight *= weight

    def _solve(self, r: PETSc.Vec) -> None:
        self.scatter.scatter(r, self.rhs, addv=PETSc.InsertMode.INSERT,
                             mode=PETSc.ScatterMode.FORWARD)
        self.factor.solve(self.rhs, self.solution)
        self.solution.scale(self.weight)

    def mult(self, r: PETSc.Vec, y: PETSc.Vec) -> None:
        """y = ω D⁻¹ r."""
        self._solve(r)
        self.scatter.scatter(self.solution, y, addv=PETSc.InsertMode.INSERT,
                             mode=PETSc.ScatterMode.REVERSE)

    def mult_add(self, r: PETSc.Vec, y: PETSc.Vec) -> None:
        """y += ω D⁻¹ r."""
        self._solve(r)
        self.scatter.scatter(self.solution, y, addv=PETSc.InsertMode.ADD,
                             mode=PETSc.ScatterMode.REVERSE)

    def entries(self, comm: MPI.Comm) -> float:
        """The factors' entries on all ranks (collective)."""
        return comm.allreduce(float(self.factor.getInfo()["nz_used"]), op=MPI.SUM)

    def destroy(self) -> None:
        for obj in (self.scatter, self.rhs, self.solution, self.factor):
            obj.destroy()


# The coarsest operator is a 2D one on the column grid, nearly isotropic: BoomerAMG's 2D
# strength threshold and scalar coarsening, and otherwise the velocity AMG's options.
COARSE_AMG: dict[str, Any] = {"ksp_type": "preonly"} | {
    key: value for key, value in BOOMERAMG.items()
    if key != "pc_hypre_boomeramg_nodal_coarsen"} | {
    "pc_hypre_boomeramg_strong_threshold": 0.25}


class ColumnGrid:
    """The columns of a layered mesh from its nodes' ``(x, y)`` (collective): the global
    column of every local node (``column``), and per global column its owner rank (the
    lowest rank holding one of its nodes) and its position, as indices ``ix``, ``iy``
    into the sorted grid lines ``x_lines``, ``y_lines``.  ``tensor``: every pair of
    lines has a column (a structured column grid, which the horizontal coarsening needs)."""

    def __init__(self, xy: np.ndarray, comm: MPI.Comm):
        xy = np.asarray(xy, dtype=float)
        scale = comm.allreduce(float(np.abs(xy).max(initial=1.0)), op=MPI.MAX)
        unit = 1e-8 * scale
        grid = np.rint(xy / unit).astype(np.int64)
        low = np.array([comm.allreduce(int(grid[:, k].min(initial=2**62)), op=MPI.MIN)
                        for k in range(2)])
        grid -= low
        key = grid[:, 0] * (1 << 31) + grid[:, 1]
        local = np.unique(key)
        gathered = comm.allgather(local)
        keys = np.unique(np.concatenate(gathered))
        owner = np.full(keys.size, comm.size, dtype=np.int64)
        ranks = np.zeros(keys.size, dtype=np.int64)
        for rank in range(comm.size - 1, -1, -1):
            where = np.searchsorted(keys, gathered[rank])
            owner[where] = rank
            ranks[where] += 1
        self.split = ranks > 1  # columns with nodes on more than one rank
        gx, gy = keys >> 31, keys & ((1 << 31) - 1)
        lines_x, self.ix = np.unique(gx, return_inverse=True)
        lines_y, self.iy = np.unique(gy, return_inverse=True)
        self.x_lines = (lines_x + low[0]) * unit
        self.y_lines = (lines_y + low[1]) * unit
        self.column = np.searchsorted(keys, key)
        self.owner = owner
        self.tensor = keys.size == lines_x.size * lines_y.size


def _coarse_lines(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every other grid line (and the last), and for each fine line its two coarse
    neighbours' indices and linear-interpolation weights."""
    n = lines.size
    chosen = np.arange(0, n, 2)
    if chosen[-1] != n - 1:
        chosen = np.append(chosen, n - 1)
    coarse = lines[chosen]
    left = np.clip(np.searchsorted(coarse, lines, side="right") - 1, 0, max(coarse.size - 2, 0))
    right = np.minimum(left + 1, coarse.size - 1)
    span = coarse[right] - coarse[left]
    w_right = np.where(span > 0, (lines - coarse[left]) / np.where(span > 0, span, 1.0), 0.0)
    return chosen, np.stack([left, right], 1), np.stack([1.0 - w_right, w_right], 1)


def _exchange(comm: MPI.Comm, items: list) -> list:
    """``comm.alltoall(items)`` with this rank's own item kept, not pickled (it is most of
    the data: columns are split between ranks only along their partitions' borders)."""
    own = items[comm.rank]
    received = comm.alltoall([None if r == comm.rank else item
                              for r, item in enumerate(items)])
    received[comm.rank] = own
    return received


def _block_entries(A: PETSc.Mat, row_block: np.ndarray, split_rows: np.ndarray,
                   chunk: int = 1 << 16):
    """The Dirichlet rows of ``A`` (no nonzero off the diagonal) and its entries inside the
    blocks ``row_block`` (keys per local row; global rows, columns, values; collective).

    The entries come from the rank's diagonal block (owned columns), a chunk of rows at a
    time, and for the rows of ``split_rows`` (local rows whose block has rows on other
    ranks) from their whole rows: extracting the whole local matrix at once took 2.6 kB
    per DOF at the set-up's peak.  A row's nonzeros in other ranks' columns are found
    from one product with ``A``."""
    r0, r1 = A.getOwnershipRange()
    n = r1 - r0
    diagonal_block = A.getDiagonalBlock()
    indptr, indices, values = diagonal_block.getValuesCSR()
    off_diagonal = np.zeros(n, dtype=np.int64)
    pieces = []
    for a in range(0, n, chunk):
        b = min(a + chunk, n)
        lo, hi = indptr[a], indptr[b]
        row = np.repeat(np.arange(a, b), np.diff(indptr[a:b + 1]))
        col = indices[lo:hi]
        val = values[lo:hi]
        off_diagonal[a:b] = np.bincount(row[(col != row) & (val != 0.0)] - a,
                                        minlength=b - a)
        same = row_block[col] == row_block[row]
        pieces.append((row[same] + r0, col[same].astype(np.int64) + r0, val[same]))
    del indptr, indices, values
    # Nonzeros in other ranks' columns: A x against its owned part, x without zeros.
    x, y, owned_part = A.createVecRight(), A.createVecLeft(), A.createVecLeft()
    x.array[:] = 1.0 + 0.5 * np.cos(0.7 * np.arange(r0, r1))
    A.mult(x, y)
    seq_x, seq_part = _seq(x), _seq(owned_part)
    diagonal_block.mult(seq_x, seq_part)
    scale = float(np.abs(y.array_r).max(initial=1.0))
    remote = np.abs(y.array_r - owned_part.array_r) > 1e-14 * scale
    for v in (seq_x, seq_part, x, y, owned_part):
        v.destroy()
    dirichlet = (off_diagonal == 0) & ~remote
    # The split blocks' entries in other ranks' columns.
    rows, cols, vals = [], [], []
    for i in np.flatnonzero(split_rows):
        c, v = A.getRow(int(i) + r0)
        far = (c < r0) | (c >= r1)
        rows.append(np.full(int(far.sum()), int(i) + r0))
        cols.append(c[far].astype(np.int64))
        vals.append(v[far])
    far_rows = np.concatenate(rows) if rows else np.empty(0, dtype=np.int64)
    far_cols = np.concatenate(cols) if cols else np.empty(0, dtype=np.int64)
    far_vals = np.concatenate(vals) if vals else np.empty(0)
    far_block = _values_at(A, row_block.astype(float), far_cols)
    same = far_block == row_block[far_rows - r0]
    pieces.append((far_rows[same], far_cols[same], far_vals[same]))
    ei, ej, ev = (np.concatenate([p[k] for p in pieces]) for k in range(3))
    return dirichlet, ei.astype(np.int64, copy=False), ej.astype(np.int64, copy=False), ev


def _joined(arrays: list[np.ndarray]) -> np.ndarray:
    """The arrays concatenated; the one non-empty array itself (no copy) if so."""
    full = [a for a in arrays if len(a)]
    return full[0] if len(full) == 1 else np.concatenate(arrays)


def _seq(v: PETSc.Vec) -> PETSc.Vec:
    """A sequential vector on ``v``'s owned entries (no copy)."""
    return PETSc.Vec().createWithArray(v.array, comm=PETSc.COMM_SELF)


def _block_smoother(A: PETSc.Mat, row_block: np.ndarray, row_owner: np.ndarray,
                    height: np.ndarray, bs: int, split_rows: np.ndarray):
    """``A``'s block diagonal over ``row_block`` (keys per local row), each block factored
    by the rank ``row_owner`` names (collective): ``D⁻¹`` as :class:`_ColumnSolves`, the
    Dirichlet rows (no off-diagonal entry), the blocks' own profiles
    (:func:`_factor_blocks`), each row's vertical level (its rank by ``height`` among its
    block's rows of its component) and the largest block."""
    comm = A.getComm().tompi4py()
    r0, r1 = A.getOwnershipRange()
    n = r1 - r0
    component = np.tile(np.arange(bs), n // bs)
    dirichlet, ei, ej, ev = _block_entries(A, row_block, split_rows)
    sends = []
    for rank in range(comm.size):
        mine = row_owner == rank
        entries = mine[ei - r0]
        sends.append((np.flatnonzero(mine) + r0, row_block[mine], component[mine],
                      dirichlet[mine], height[mine], ei[entries], ej[entries], ev[entries]))
    del ei, ej, ev
    received = _exchange(comm, sends)
    del sends
    counts = [len(r[0]) for r in received]
    gid, blk, comp, bc, z, ei, ej, ev = (_joined([r[k] for r in received]) for k in range(8))
    del received
    order, factor, profiles = _factor_blocks(gid, blk, comp, bc, z, ei, ej, ev, bs)
    del ei, ej, ev
    by_level = np.lexsort((z, comp, blk))
    group = np.unique(blk[by_level] * bs + comp[by_level], return_index=True,
                      return_inverse=True)
    levels = np.empty(gid.size, dtype=np.int64)
    levels[by_level] = np.arange(gid.size) - group[1][group[2]]
    sizes = np.unique(blk, return_counts=True)[1]
    largest = comm.allreduce(int(sizes.max(initial=0)), op=MPI.MAX)
    bounds = np.concatenate(([0], np.cumsum(counts)))
    answers = _exchange(comm, [(profiles[a:b], levels[a:b])
                               for a, b in zip(bounds[:-1], bounds[1:], strict=True)])
    profile = np.empty((n, bs))
    level = np.empty(n, dtype=np.int64)
    for rank, (prof, lev) in enumerate(answers):
        rows = np.flatnonzero(row_owner == rank)
        profile[rows], level[rows] = prof, lev
    template = A.createVecLeft()
    D = _ColumnSolves(template, gid[order], factor)
    template.destroy()
    return D, dirichlet, profile, level, largest


def _lambda_max(A: PETSc.Mat, D: _ColumnSolves, iterations: int = 12) -> float:
    """The largest eigenvalue of D⁻¹A (power iterations from a smooth-and-rough start;
    D⁻¹A is self-adjoint in the A inner product, so the Rayleigh quotient in it)."""
    x, ax, y = A.createVecLeft(), A.createVecLeft(), A.createVecLeft()
    r0, r1 = A.getOwnershipRange()
    x.array[:] = 1.0 + np.cos(0.7 * np.arange(r0, r1))
    estimate = 1.0
    for _ in range(iterations):
        x.scale(1.0 / x.norm())
        A.mult(x, ax)
        D.mult(ax, y)  # y = D^-1 A x (D holds no ω yet)
        estimate = ax.dot(y) / ax.dot(x)  # (x, D⁻¹A x)_A / (x, x)_A
        x, y = y, x
    for v in (x, ax, y):
        v.destroy()
    return float(estimate)


def _aij(comm, rows: int, columns: int, row_of: np.ndarray, col_of: np.ndarray,
         value: np.ndarray) -> PETSc.Mat:
    """An assembled AIJ matrix from local rows' entries (global columns)."""
    order = np.lexsort((col_of, row_of))
    indptr = np.concatenate(([0], np.cumsum(np.bincount(row_of, minlength=rows))))
    M = PETSc.Mat().createAIJ(((rows, None), (columns, None)), comm=comm,
                              csr=(indptr.astype(PETSc.IntType),
                                   col_of[order].astype(PETSc.IntType), value[order]))
    M.assemble()
    return M


class _Level:
    """One level of the hierarchy: its operator, ω D⁻¹, and the interpolation from the
    next (coarser) level; work vectors for the cycle."""

    def __init__(self, A, D, P, product=None):
        self.A, self.D, self.P = A, D, P
        # The cycle's products: A, or the same operator in faster storage (the finest level
        # with StokesSolver's velocity_matrix = "blocked"; the caller's).
        self.product = A if product is None else product
        self.t = A.createVecLeft()
        self.rc, self.ec = P.createVecRight(), P.createVecRight()

    def destroy(self, own_operator: bool):
        for obj in (self.D, self.P, self.t, self.rc, self.ec) + ((self.A,) if own_operator
                                                                   else ()):
            obj.destroy()


PRE_SMOOTHINGS = ("multiplicative", "additive")


class ColumnMultigrid:
    """The cycle of the module docstring, as a petsc4py Python PC context.

    Parameters
    ----------
    coordinates:
        ``(n, 3)`` coordinates of the operator's local rows' nodes (``bs`` rows each).
    comm:
        The operator's communicator.
    bs:
        Rows per node (3: the velocity components, interleaved).
    weight:
        ω λ_max(D⁻¹A) of the column smoothers, in (0, 2): 1.5 is the centre of a
        Chebyshev interval [λ/3, 1.1 λ] (1.2 gave 30 iterations where 1.5 gave 26, at
        dx/h = 0.67, with two levels).
    couple_components:
        One block per column with its three components coupled (three times the
        entries in the factors; 24 iterations where the uncoupled blocks needed 25).
    profile_iterations:
        Richardson steps for the layer's responses that make the depth-integrated
        coarse space (0: the columns' own responses ``D⁻¹ e_k``, 28 iterations where 4
        steps gave 24).
    coarsen_below:
        Coarsen the column grid horizontally while its spacing is below this fraction of
        the layer's depth (0: never, the two-level cycle).
    pre_smoothing:
        The finest level's smoothing before the coarse correction, where the grid is
        coarsened horizontally: ``"multiplicative"`` (the coarse correction of the
        smoothed residual; always before the depth integration alone) or ``"additive"``
        (of the residual itself, added to the smoothing: one product with the fine
        operator less a cycle, two or three more iterations; from zero 13-16 % fewer
        flops, in the time loop's warm solves no gain; README).
    galerkin_algorithm:
        PETSc's PtAP algorithm for the Galerkin operators (:data:`PTAP_ALGORITHMS`):
        ``"allatonce"`` for the least memory (the solver at the set-up's peak, 5.9e5
        DOFs on 2 ranks: 2.85 kB per DOF, set-up 9.5-14 s), ``"nonscalable"`` for the
        fastest set-up (3.16 kB, 7.2 s); see :func:`galerkin_product`.
    coarse_options:
        PETSc options of the coarsest solver over :data:`COARSE_AMG`.
    prefix:
        Options prefix of the coarsest solver.
    """

    def __init__(self, coordinates: np.ndarray, comm: MPI.Comm, bs: int = 3,
                 weight: float = 1.5, couple_components: bool = False,
                 profile_iterations: int = 4, coarsen_below: float = 0.5,
                 pre_smoothing: str = "multiplicative", galerkin_algorithm: str = "allatonce",
                 coarse_options: Mapping[str, Any] | None = None,
                 prefix: str = "columns_coarse_"):
        if not 0.0 < weight < 2.0:
            raise ValueError(f"the column smoother's weight (ω times the largest eigenvalue "
                             f"of D⁻¹A) must be in (0, 2), got {weight!r}")
        if profile_iterations < 0 or coarsen_below < 0:
            raise ValueError("profile_iterations and coarsen_below must be >= 0, got "
                             f"{profile_iterations!r}, {coarsen_below!r}")
        if galerkin_algorithm not in PTAP_ALGORITHMS:
            raise ValueError(f"unknown galerkin_algorithm {galerkin_algorithm!r}; one of "
                             f"{PTAP_ALGORITHMS}")
        self.galerkin_algorithm = galerkin_algorithm
        if pre_smoothing not in PRE_SMOOTHINGS:
            raise ValueError(f"unknown pre_smoothing {pre_smoothing!r}; one of {PRE_SMOOTHINGS}")
        self.pre_smoothing = pre_smoothing
        coordinates = np.asarray(coordinates, dtype=float)
        self.comm, self.bs = comm, int(bs)
        self.weight = float(weight)
        self.couple_components = bool(couple_components)
        self.profile_iterations = int(profile_iterations)
        self.coarsen_below = float(coarsen_below)
        self.coarse_options = COARSE_AMG | dict(coarse_options or {})
        self.prefix = prefix
        self.grid = ColumnGrid(coordinates[:, :2], comm)
        z = coordinates[:, 2]
        self.depth = (comm.allreduce(float(z.max(initial=-np.inf)), op=MPI.MAX)
                      - comm.allreduce(float(z.min(initial=np.inf)), op=MPI.MIN))
        self._height = np.repeat(z, self.bs)
        self.levels: list[_Level] = []
        self._bottom: _Level | None = None
        self.P = self.Ac = self.coarse = None
        self.stats: dict[str, Any] = {}
        # The finest level's products in the cycle: the operator, or this matrix with the
        # same values in faster storage (StokesSolver's velocity_matrix = "blocked").
        self.fine_product: PETSc.Mat | None = None

    # -- set-up ------------------------------------------------------------------------------
    def setUp(self, pc: PETSc.PC) -> None:
        self._destroy()
        A = pc.getOperators()[1]
        if self.fine_product is not None and self.fine_product.getSizes() != A.getSizes():
            raise ValueError(f"the finest level's product matrix has sizes "
                             f"{self.fine_product.getSizes()}, the operator {A.getSizes()}")
        comm, bs = self.comm, self.bs
        n = A.getLocalSize()[0]
        if n != self.grid.column.size * bs:
            raise ValueError(f"the column preconditioner has {self.grid.column.size} nodes of "
                             f"{bs} rows, the operator {n} local rows")
        component = np.tile(np.arange(bs), n // bs)
        row_column = np.repeat(self.grid.column, bs)
        row_owner = self.grid.owner[row_column]
        ix, iy, x_lines, y_lines, owner = (self.grid.ix, self.grid.iy, self.grid.x_lines,
                                           self.grid.y_lines, self.grid.owner)
        height = self._height
        split_rows = self.grid.split[row_column]  # coarser levels: every column on one rank
        level_stats = []
        while True:
            row_block = row_column * bs + component if not self.couple_components \
                else row_column
            D, dirichlet, profile, level, largest = _block_smoother(A, row_block, row_owner,
                                                                    height, bs, split_rows)
            lam = _lambda_max(A, D)
            D.scale(self.weight / lam)
            # The grid's spacing, the finer direction's mean (a coarsened grid keeps its
            # last line, so its last interval may be the finer grid's).
            spacing = min((lines[-1] - lines[0]) / max(lines.size - 1, 1)
                          for lines in (x_lines, y_lines))
            level_stats.append({"rows": int(A.getSize()[0]), "lambda_max": lam,
                                "block_size_max": largest, "column_spacing": float(spacing),
                                "entries": float(A.getInfo(INFO)["nz_used"])})
            levels_in_column = comm.allreduce(int(level.max(initial=-1)), op=MPI.MAX) + 1
            # Coarsening keeps every column's vertical levels: a tensor grid of columns of
            # one height (every global row a column's level and component).
            uniform = A.getSize()[0] == owner.size * levels_in_column * bs
            coarsen = (self.grid.tensor and uniform and min(x_lines.size, y_lines.size) > 2
                       and spacing < self.coarsen_below * self.depth * (1 - 1e-6))
            if not coarsen:
                break
            # The next level: every other grid line, the same vertical levels.
            cx, pair_x, weight_x = _coarse_lines(x_lines)
            cy, pair_y, weight_y = _coarse_lines(y_lines)
            position_x = np.full(x_lines.size, -1)
            position_x[cx] = np.arange(cx.size)
            position_y = np.full(y_lines.size, -1)
            position_y[cy] = np.arange(cy.size)
            kept = (position_x[ix] >= 0) & (position_y[iy] >= 0)
            new_ix, new_iy = position_x[ix[kept]], position_y[iy[kept]]
            new_owner = owner[kept]
            by = np.lexsort((new_ix, new_iy, new_owner))
            index = np.empty(by.size, dtype=np.int64)
            index[by] = np.arange(by.size)  # coarse column -> its place, by owner
            at = np.full((cx.size, cy.size), -1, dtype=np.int64)
            at[new_ix, new_iy] = index
            stride = levels_in_column * bs
            my_columns = int(np.sum(new_owner == comm.rank))
            # Interpolation: each row from the (up to four) coarse columns around it.
            rows = np.repeat(np.arange(n), 4)
            corner_x = np.tile([0, 0, 1, 1], n)
            corner_y = np.tile([0, 1, 0, 1], n)
            fx, fy = ix[row_column][rows], iy[row_column][rows]
            target = at[pair_x[fx, corner_x], pair_y[fy, corner_y]]
            w = weight_x[fx, corner_x] * weight_y[fy, corner_y]
            dof = target * stride + level[rows] * bs + component[rows]
            keep = w > 0
            P = _aij(comm, n, my_columns * stride, rows[keep], dof[keep], w[keep])
            self.levels.append(_Level(A, D, P, self.fine_product if not self.levels
                                      else None))
            A = galerkin_product(A, P, self.galerkin_algorithm)
            # The coarse level's rows: its owned columns, levels, components, in order.
            first = comm.exscan(my_columns) or 0
            n = my_columns * stride
            local = first + np.arange(my_columns)
            mine = np.argsort(index)[local]  # coarse columns in place order
            row_column = np.repeat(mine, stride)
            component = np.tile(np.arange(bs), n // bs)
            height = np.tile(np.repeat(np.arange(levels_in_column, dtype=float), bs),
                             my_columns)
            row_owner = np.full(n, comm.rank)
            split_rows = np.zeros(n, bool)
            ix, iy, owner = new_ix, new_iy, new_owner
            x_lines, y_lines = x_lines[cx], y_lines[cy]
        # The coarsest level: the depth-integrated coarse space.
        self._bottom_A, self._bottom_D = A, D
        self._p_layout = self._profile_layout(row_column, owner, n)
        self._coarse_setup(profile)
        if self.profile_iterations:
            # Dirichlet rows keep the columns' own profile: zero, or for a component that is
            # Dirichlet throughout its column a nonzero one (no empty coarse unknown).
            responses = self._layer_responses(~dirichlet)
            self._coarse_setup(np.where(dirichlet[:, None], profile, responses))
        return_freed_memory()  # the set-up's index arrays, back to the system
        self.stats = {
            "columns": int(self.grid.owner.size),
            "galerkin_algorithm": self.galerkin_algorithm,
            "pre_smoothing": self.pre_smoothing,
            "levels": level_stats,
            "lambda_max": level_stats[0]["lambda_max"],
            "block_size_max": level_stats[0]["block_size_max"],
            "coarse_rows": int(self.Ac.getSize()[0]),
            "coarse_entries": float(self.Ac.getInfo(INFO)["nz_used"]),
            "block_factor_entries": sum(lv.D.entries(comm) for lv in self.levels)
            + self._bottom_D.entries(comm),
            "operator_entries": level_stats[0]["entries"],
            # columns with nodes on more than one rank (each solved by its lowest rank)
            "split_columns": float(self.grid.split.mean()) if self.grid.split.size else 0.0,
            "finest_rows_solved_per_rank": comm.allgather(
                (self.levels[0].D if self.levels else self._bottom_D).rows),
        }
        if self.stats["split_columns"] > SPLIT_WARNING and comm.rank == 0:
            log.warning("column multigrid: %.0f %% of the columns have nodes on more than one "
                        "rank, and each is solved by its lowest rank (rows solved per rank: "
                        "%s); a partition by columns keeps them whole (mesh.partition = "
                        "'columns', geometry.build_chute)", 100 * self.stats["split_columns"],
                        self.stats["finest_rows_solved_per_rank"])
        log.info("column multigrid: %d column level(s) (%s rows; column spacing %s of the "
                 "depth %.3g), depth-integrated coarse operator of %d rows",
                 len(level_stats), "/".join(str(lv["rows"]) for lv in level_stats),
                 "/".join(f"{lv['column_spacing'] / self.depth:.2g}" for lv in level_stats),
                 self.depth, self.stats["coarse_rows"])

    def _profile_layout(self, row_column: np.ndarray, owner: np.ndarray, n: int):
        """The depth-integration's sparsity: each row to its column's unknown of its own
        component (``bs`` per column, numbered by owner)."""
        comm, bs = self.comm, self.bs
        counts = np.bincount(owner, minlength=comm.size)
        index = np.empty(owner.size, dtype=np.int64)
        index[np.argsort(owner, kind="stable")] = np.arange(owner.size)
        indptr = np.arange(0, bs * n + 1, bs, dtype=PETSc.IntType)
        indices = ((index[row_column] * bs)[:, None] + np.arange(bs)).ravel()
        return ((n, None), (int(counts[comm.rank]) * bs, None)), indptr, \
            indices.astype(PETSc.IntType)

    def _layer_responses(self, free: np.ndarray) -> np.ndarray:
        """The coarsest level's responses to a depth-uniform unit force on the ``free`` rows
        in each direction, after ``profile_iterations`` Richardson steps with its
        two-level cycle, scaled to a largest entry of 1."""
        A, bs = self._bottom_A, self.bs
        n = A.getLocalSize()[0]
        component = np.tile(np.arange(bs), n // bs)
        b, x, r, y = (A.createVecLeft() for _ in range(4))
        out = np.empty((n, bs))
        for k in range(bs):
            b.array[:] = (component == k) & free
            x.set(0.0)
            for _ in range(self.profile_iterations):
                A.mult(x, r)
                r.aypx(-1.0, b)
                self._bottom_cycle(r, y)
                x.axpy(1.0, y)
            out[:, k] = x.array_r
        scale = self.comm.allreduce(float(np.abs(out).max(initial=0.0)), op=MPI.MAX)
        for v in (b, x, r, y):
            v.destroy()
        return out / scale

    def _coarse_setup(self, profile: np.ndarray) -> None:
        comm, A = self.comm, self._bottom_A
        for name in ("P", "Ac", "coarse"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.destroy()
        sizes, p_indptr, p_indices = self._p_layout
        P = PETSc.Mat().createAIJ(sizes, comm=comm, csr=(p_indptr, p_indices, profile.ravel()))
        P.assemble()
        self.P = P
        self.Ac = galerkin_product(A, P, self.galerkin_algorithm)
        coarse = PETSc.KSP().create(comm)
        coarse.setOptionsPrefix(self.prefix)
        coarse.setOperators(self.Ac)
        opts = PETSc.Options()
        for key, value in self.coarse_options.items():
            opts[self.prefix + key] = value
        try:
            coarse.setFromOptions()
            coarse.setUp()
        finally:
            for key in self.coarse_options:
                opts.delValue(self.prefix + key)
        self.coarse = coarse
        if self._bottom is not None:
            for v in (self._bottom.t, self._bottom.rc, self._bottom.ec):
                v.destroy()
        self._bottom = _Level(A, self._bottom_D, P,
                              None if self.levels else self.fine_product)

    # -- application -------------------------------------------------------------------------
    def apply(self, pc: PETSc.PC, r: PETSc.Vec, y: PETSc.Vec) -> None:
        self._cycle(0, r, y)

    def _cycle(self, index: int, r: PETSc.Vec, y: PETSc.Vec) -> None:
        if index == len(self.levels):
            self._bottom_cycle(r, y)
            return
        # Smoothing before the coarse correction on the finest level only: 24 iterations
        # either way, 5 % less work (without it on the finest level: 33).
        self._smoothed(self.levels[index], r, y, lambda rc, ec: self._cycle(index + 1, rc, ec),
                       pre=self.pre_smoothing if index == 0 else None)

    def _bottom_cycle(self, r: PETSc.Vec, y: PETSc.Vec) -> None:
        # The depth integration's correction overlaps the column solves' own (its basis is
        # their response to a depth-uniform force): added to them it overshoots (195
        # iterations where the multiplicative cycle took 22), so never additive.
        self._smoothed(self._bottom, r, y, self.coarse.solve,
                       pre=None if self.levels else "multiplicative")

    @staticmethod
    def _smoothed(level: _Level, r, y, coarse, pre: str | None) -> None:
        """y = the two-grid cycle on ``r``: smooth, coarse correction, smooth.  ``pre``
        ``"multiplicative"``: the coarse correction of the smoothed residual;
        ``"additive"``: of ``r`` itself, added to the smoothing (one product with ``A``
        less); ``None``: the coarse correction first."""
        A, D, P, t = level.product, level.D, level.P, level.t
        if pre == "multiplicative":
            D.mult(r, y)  # D holds ω
            A.mult(y, t)
            t.aypx(-1.0, r)  # t = r - A y
            P.multTranspose(t, level.rc)
        elif pre == "additive":
            D.mult(r, y)
            P.multTranspose(r, level.rc)
        else:
            y.set(0.0)
            P.multTranspose(r, level.rc)
        coarse(level.rc, level.ec)
        P.multAdd(level.ec, y, y)
        A.mult(y, t)
        t.aypx(-1.0, r)
        D.mult_add(t, y)

    def _destroy(self) -> None:
        for i, level in enumerate(self.levels):
            level.destroy(own_operator=i > 0)  # the finest operator is the caller's
        if self._bottom is not None:
            if self.levels:
                self._bottom.A.destroy()
            for obj in (self._bottom.D, self._bottom.t, self._bottom.rc, self._bottom.ec):
                obj.destroy()
        self.levels, self._bottom = [], None
        for name in ("P", "Ac", "coarse"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.destroy()
            setattr(self, name, None)

    def destroy(self, pc: PETSc.PC | None = None) -> None:
        self._destroy()


INFO = PETSc.Mat.InfoType.GLOBAL_SUM
# Above this fraction of split columns the set-up warns (the graph partition of flat cells
# split every column at 28 layers of aspect 8: one rank did every column solve).
SPLIT_WARNING = 0.25
