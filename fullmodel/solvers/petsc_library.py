"""PETSc 3.18 functions that petsc4py 3.18 does not wrap, called through ctypes on the
library this process's petsc4py loaded (its handle, not a copy): the COO assembly of
:mod:`fullmodel.solvers.stokes_refill`, ``MatProductClear`` for
:func:`galerkin_product`; :mod:`fullmodel.solvers.blocked_copy` declares its own (the
parts and value arrays of AIJ and BAIJ matrices) on the same library."""

from __future__ import annotations

import ctypes
import functools

from petsc4py import PETSc


class PetscLibraryNotFound(RuntimeError):
    pass


@functools.cache
def petsc_library() -> ctypes.CDLL:
    """The loaded PETSc shared library, with the signatures used here declared."""
    with open("/proc/self/maps") as maps:
        paths = {line.split()[-1] for line in maps if "libpetsc" in line.split()[-1]}
    if len(paths) != 1:
        raise PetscLibraryNotFound(f"cannot tell which PETSc library is loaded: {paths}")
    lib = ctypes.CDLL(paths.pop())
    lib.MatSetPreallocationCOO.argtypes = [ctypes.c_void_p, ctypes.c_int64,
                                           ctypes.c_void_p, ctypes.c_void_p]
    lib.MatSetValuesCOO.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    lib.MatProductClear.argtypes = [ctypes.c_void_p]
    return lib


# MatPtAP's algorithms for MPIAIJ in PETSc 3.18 (``-matptap_via``).
PTAP_ALGORITHMS = ("nonscalable", "scalable", "allatonce", "allatonce_merged")


def galerkin_product(A: PETSc.Mat, P: PETSc.Mat, algorithm: str = "allatonce") -> PETSc.Mat:
    """``Pᵀ A P`` by PETSc's ``algorithm`` (on one rank SeqAIJ's default), without the
    intermediate data PETSc keeps on the result for a later product of the same pattern
    (``MAT_REUSE_MATRIX``, not used here; kept if the library cannot be found).

    On the column multigrid's levels at 5.9e5 DOFs (2 ranks, ``stokes_solver.py``) the
    kept data was 1.36 kB per DOF, more than the levels' operators.  With it freed, the
    solver's memory at the set-up's peak: 3.16 kB per DOF with ``nonscalable`` (PETSc's
    choice here; set-up 7.2 s) and 2.85 with ``allatonce`` after a 2.2e5-DOF case in the
    same process; 2.65 with ``scalable`` (13.6 s) and 2.08 with ``allatonce`` (14.2 s)
    alone in it."""
    if algorithm not in PTAP_ALGORITHMS:
        raise ValueError(f"unknown PtAP algorithm {algorithm!r}; one of {PTAP_ALGORITHMS}")
    if A.getComm().getSize() == 1:  # SeqAIJ: its own algorithms, the default kept
        return _cleared(A.ptap(P))
    options = PETSc.Options()
    before = options.getString("matptap_via") if options.hasName("matptap_via") else None
    options["matptap_via"] = algorithm
    try:
        C = A.ptap(P)
    finally:
        if before is None:
            options.delValue("matptap_via")
        else:
            options["matptap_via"] = before
    return _cleared(C)


def _cleared(C: PETSc.Mat) -> PETSc.Mat:
    """``C`` with its product's intermediate data freed (``MatProductClear``)."""
    try:
        lib = petsc_library()
    except PetscLibraryNotFound:
        return C
    error = lib.MatProductClear(C.handle)
    if error:
        raise PETSc.Error(error)
    return C
