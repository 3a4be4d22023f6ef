r"""A block-CSR (BAIJ) copy of the velocity block for its products, refilled from the
AIJ matrix in place (``StokesSolver(velocity_matrix="blocked")``).

The P2 velocity block has three interleaved components per node, and PETSc's
``MatMult`` for BAIJ with block size 3 (one column index per 3 × 3 block, the block's
products unrolled) is faster than AIJ's, inode routines included: 0.0199 against
0.0339 s a product at 5.9e5 DOFs on 2 ranks (column partition, 2026-12-18,
``benchmarks/results/stokes_solver_np2_columns_blocked.json``), and the column
multigrid's Krylov solve 1.29-1.34x faster in the same rounds with the same iterations
(``stokes_efficiency_same_process_blocked.json``).  The AIJ matrix stays: the refill's
COO assembly, the preconditioners' set-ups (Galerkin products, column blocks,
BoomerAMG) and their rebuilds need it.  So the copy costs memory: its values (9 per
block, the blocks' missing entries stored as zeros) and one 32-bit index per AIJ entry,
3.76 against 2.81 kB per DOF for the solver at 5.9e5 DOFs; and each refill costs a
scatter (0.02 s a step on the report's full chute, about what the faster products save
in its warm solves: README).

PETSc's own ``MatConvert`` inserts entry by entry: 0.64 s for a new copy at 5e4 DOFs on
2 ranks, and a new copy and one ``MAT_REUSE_MATRIX`` refill of it at 5.9e5 DOFs had not
finished after 7 minutes.  Here the copy's pattern is built once from the AIJ pattern
and every refill is one numpy scatter from the AIJ's value arrays into the copy's
(diagonal and off-diagonal parts of each rank; a SeqBAIJ block stores its entries
column by column).
petsc4py 3.18 wraps none of the part and array accessors; they are called through
ctypes (:func:`fullmodel.solvers.petsc_library.petsc_library`).
"""

from __future__ import annotations

import ctypes

import numpy as np
from petsc4py import PETSc

from fullmodel.solvers.petsc_library import petsc_library

__all__ = ["BlockedCopy"]

# Entries handled at once while the copy's pattern and places are made: their index arrays
# are the construction's memory peak (about 40 bytes an entry).
CHUNK_ENTRIES = 2**21
_INT = ctypes.c_int64 if np.dtype(PETSc.IntType).itemsize == 8 else ctypes.c_int32
_P = ctypes.c_void_p


def _lib() -> ctypes.CDLL:
    lib = petsc_library()
    if not getattr(lib, "_blocked_copy_declared", False):
        for name in ("MatMPIAIJGetSeqAIJ", "MatMPIBAIJGetSeqBAIJ"):
            getattr(lib, name).argtypes = [_P, ctypes.POINTER(_P), ctypes.POINTER(_P),
                                           ctypes.POINTER(ctypes.POINTER(_INT))]
        for name in ("MatSeqAIJGetArrayRead", "MatSeqAIJRestoreArrayRead",
                     "MatSeqBAIJGetArray", "MatSeqBAIJRestoreArray"):
            getattr(lib, name).argtypes = [_P, ctypes.POINTER(ctypes.POINTER(ctypes.c_double))]
        for name in ("MatGetRowIJ", "MatRestoreRowIJ"):
            getattr(lib, name).argtypes = [_P, _INT, ctypes.c_int, ctypes.c_int,
                                           ctypes.POINTER(_INT),
                                           ctypes.POINTER(ctypes.POINTER(_INT)),
                                           ctypes.POINTER(ctypes.POINTER(_INT)),
                                           ctypes.POINTER(ctypes.c_int)]
        lib.MatGetSize.argtypes = [_P, ctypes.POINTER(_INT), ctypes.POINTER(_INT)]
        lib._blocked_copy_declared = True
    return lib


def _check(error: int) -> None:
    if error:
        raise PETSc.Error(error)


def _parts(M: PETSc.Mat, blocked: bool) -> tuple[list[int], np.ndarray | None]:
    """The sequential parts' handles of ``M`` ([diagonal] or [diagonal, off-diagonal]) and
    the off-diagonal part's global (block) columns."""
    if M.getComm().getSize() == 1:
        return [M.handle], None
    lib = _lib()
    d, o, colmap = _P(), _P(), ctypes.POINTER(_INT)()
    get = lib.MatMPIBAIJGetSeqBAIJ if blocked else lib.MatMPIAIJGetSeqAIJ
    _check(get(M.handle, ctypes.byref(d), ctypes.byref(o), ctypes.byref(colmap)))
    rows, columns = _INT(), _INT()
    _check(lib.MatGetSize(o, ctypes.byref(rows), ctypes.byref(columns)))
    count = columns.value // (M.getBlockSize() if blocked else 1)
    garray = np.ctypeslib.as_array(colmap, shape=(count,)).astype(np.int64) if count else \
        np.zeros(0, np.int64)
    return [d.value, o.value], garray


def _pattern(handle: int, blocked: bool) -> tuple[np.ndarray, np.ndarray]:
    """Copies of a sequential part's row offsets and columns (block rows and columns if
    ``blocked``)."""
    lib = _lib()
    n, ia, ja, done = _INT(), ctypes.POINTER(_INT)(), ctypes.POINTER(_INT)(), ctypes.c_int()
    args = (handle, 0, 0, int(blocked), ctypes.byref(n), ctypes.byref(ia), ctypes.byref(ja),
            ctypes.byref(done))
    _check(lib.MatGetRowIJ(*args))
    if not done.value:
        raise RuntimeError("MatGetRowIJ gave no pattern")
    indptr = np.ctypeslib.as_array(ia, shape=(n.value + 1,)).astype(np.int64)
    indices = np.ctypeslib.as_array(ja, shape=(int(indptr[-1]),)).astype(np.int64) \
        if indptr[-1] else np.zeros(0, np.int64)
    _check(lib.MatRestoreRowIJ(*args))
    return indptr, indices


def _values(handle: int, size: int, blocked: bool):
    """A numpy view of a sequential part's values, and the call that hands them back."""
    lib = _lib()
    array = ctypes.POINTER(ctypes.c_double)()
    get, give = ((lib.MatSeqBAIJGetArray, lib.MatSeqBAIJRestoreArray) if blocked else
                 (lib.MatSeqAIJGetArrayRead, lib.MatSeqAIJRestoreArrayRead))
    _check(get(handle, ctypes.byref(array)))
    view = np.ctypeslib.as_array(array, shape=(size,)) if size else np.zeros(0)
    return view, lambda: _check(give(handle, ctypes.byref(array)))


class BlockedCopy:
    """``matrix``: a BAIJ copy (block size ``A``'s) of the AIJ matrix ``A``, refilled
    from it by :meth:`refill` while ``A``'s pattern stays; :meth:`difference` checks it."""

    def __init__(self, A: PETSc.Mat, chunk: int = CHUNK_ENTRIES):
        bs = A.getBlockSize()
        if bs < 2:
            raise ValueError(f"a blocked copy needs a block size > 1, the matrix has {bs}")
        if A.getType() not in ("seqaij", "mpiaij"):
            raise ValueError(f"a blocked copy is made of an AIJ matrix, not {A.getType()!r}")
        self.source, self.bs = A, bs
        (r0, r1), (c0, c1) = A.getOwnershipRange(), A.getOwnershipRangeColumn()
        if r0 % bs or r1 % bs or c0 % bs or c1 % bs:
            raise ValueError("the rows' or columns' ranges are not whole blocks")
        n_blocks = (r1 - r0) // bs
        sources, garray = _parts(A, blocked=False)
        patterns = [_pattern(handle, blocked=False) for handle in sources]
        # Each part's block columns in its own numbering (the diagonal part's local ones,
        # the off-diagonal part's places in its sorted global block columns).
        block_garray = np.unique(garray // bs) if garray is not None else None

        def block_columns(part, indices):
            return indices // bs if part == 0 else np.searchsorted(block_garray,
                                                                   garray[indices] // bs)

        def block_chunks(indptr):
            """Ranges of block rows holding about ``chunk`` entries each."""
            ends = np.searchsorted(indptr[::bs], np.arange(chunk, indptr[-1] + chunk, chunk))
            bounds = np.unique(np.concatenate([[0], np.minimum(ends, n_blocks), [n_blocks]]))
            return zip(bounds[:-1], bounds[1:], strict=True)

        # The copy's pattern, part by part: every block that holds an entry.
        part_rows, part_columns = [], []
        for part, (indptr, indices) in enumerate(patterns):
            counts, columns = np.zeros(n_blocks, np.int64), []
            for R0, R1 in block_chunks(indptr):
                lo, hi = indptr[bs * R0], indptr[bs * R1]
                rows = np.repeat(np.arange(bs * R0, bs * R1) // bs - R0,
                                 np.diff(indptr[bs * R0:bs * R1 + 1]))
                C = block_columns(part, indices[lo:hi])
                width = int(C.max(initial=0)) + 1
                keys = np.unique(rows * width + C)
                counts[R0:R1] = np.bincount(keys // width, minlength=R1 - R0)
                columns.append(keys % width)
            part_rows.append(counts)
            part_columns.append(np.concatenate(columns) if columns else np.zeros(0, np.int64))
        # Global block columns, each block row's diagonal-part blocks then its others.
        counts = part_rows[0] + (part_rows[1] if len(part_rows) > 1 else 0)
        indptr = np.concatenate([[0], np.cumsum(counts)])
        global_columns = np.empty(indptr[-1], dtype=PETSc.IntType)
        first = np.concatenate([[0], np.cumsum(part_rows[0])])
        at = np.repeat(indptr[:-1] - first[:-1], part_rows[0]) + np.arange(first[-1])
        global_columns[at] = part_columns[0] + c0 // bs
        if len(part_rows) > 1:
            first_o = np.concatenate([[0], np.cumsum(part_rows[1])])
            at = (np.repeat(indptr[:-1] + part_rows[0] - first_o[:-1], part_rows[1])
                  + np.arange(first_o[-1]))
            global_columns[at] = block_garray[part_columns[1]]
        del part_columns, at
        self.matrix = PETSc.Mat().createBAIJ(
            (A.getSizes()[0], A.getSizes()[1]), bs,
            csr=(indptr.astype(PETSc.IntType), global_columns), comm=A.getComm())
        del global_columns
        self.matrix.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
        self.matrix.assemble()
        targets, target_garray = _parts(self.matrix, blocked=True)
        if target_garray is not None and not np.array_equal(target_garray, block_garray):
            raise RuntimeError("the blocked copy's off-diagonal columns are not the matrix's")
        # Each entry's place in its part's value array: block k of the part, column-major
        # inside the block.
        self._places, self._sizes = [], []
        for part, ((a_indptr, indices), handle) in enumerate(zip(patterns, targets, strict=True)):
            b_indptr, b_indices = _pattern(handle, blocked=True)
            places = np.empty(indices.size, np.int32 if bs * bs * b_indices.size < 2**31
                              else np.int64)
            for R0, R1 in block_chunks(a_indptr):
                lo, hi = a_indptr[bs * R0], a_indptr[bs * R1]
                rows = np.repeat(np.arange(bs * R0, bs * R1),
                                 np.diff(a_indptr[bs * R0:bs * R1 + 1]))
                C = block_columns(part, indices[lo:hi])
                width = max(int(C.max(initial=0)), int(b_indices.max(initial=0))) + 1
                b_lo, b_hi = b_indptr[R0], b_indptr[R1]
                b_keys = (np.repeat(np.arange(R1 - R0), np.diff(b_indptr[R0:R1 + 1])) * width
                          + b_indices[b_lo:b_hi])
                keys = (rows // bs - R0) * width + C
                k = np.searchsorted(b_keys, keys)
                if not np.array_equal(b_keys[np.minimum(k, b_keys.size - 1)], keys):
                    raise RuntimeError("the blocked copy's pattern misses entries of the matrix")
                column = indices[lo:hi] if part == 0 else garray[indices[lo:hi]]
                places[lo:hi] = (k + b_lo) * bs * bs + (column % bs) * bs + rows % bs
            self._places.append(places)
            self._sizes.append((indices.size, b_indices.size * bs * bs))
        self._sources, self._targets = sources, targets
        self.refill()

    @property
    def index_bytes(self) -> int:
        """This rank's bytes of the refill's index arrays."""
        return sum(p.nbytes for p in self._places)

    def refill(self) -> None:
        """The copy's values from the AIJ matrix's current ones."""
        for source, target, places, (n_source, n_target) in zip(
                self._sources, self._targets, self._places, self._sizes, strict=True):
            values, give_values = _values(source, n_source, blocked=False)
            copy, give_copy = _values(target, n_target, blocked=True)
            try:
                copy[places] = values
            finally:
                give_copy()
                give_values()
        self.matrix.assemble()  # marks the values changed

    def difference(self, repeats: int = 2) -> float:
        """Largest relative difference of the copy's products from the matrix's, over
        random vectors (collective)."""
        x = self.source.createVecRight()
        y, z = self.source.createVecLeft(), self.source.createVecLeft()
        worst = 0.0
        for _ in range(repeats):
            x.setRandom()
            self.source.mult(x, y)
            self.matrix.mult(x, z)
            z.axpy(-1.0, y)
            worst = max(worst, z.norm() / max(y.norm(), 1e-300))
        for v in (x, y, z):
            v.destroy()
        return worst

    def destroy(self) -> None:
        self.matrix.destroy()
