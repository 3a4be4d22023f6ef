r"""Linear solvers for the Taylor–Hood (P2–P1) Stokes problem.

Find :math:`(v, p) \in V \times Q`, :math:`v = 0` on the Dirichlet part of the
boundary, such that for all :math:`(w, q)`

.. math::

    \int_\Omega 2\eta\, D(v):D(w) - p\, \nabla\cdot w - q\, \nabla\cdot v \,dx = L(w),

with natural (traction) conditions elsewhere, so that the pressure has no null
space.  In block form

.. math::

    \begin{pmatrix} A & B^T \\ B & 0 \end{pmatrix}
    \begin{pmatrix} v \\ p \end{pmatrix} = \begin{pmatrix} f \\ g \end{pmatrix},
    \qquad S = -B A^{-1} B^T \simeq -\tfrac{1}{\eta} M_p ,

where :math:`M_p` is the P1 pressure mass matrix (spectrally equivalent to the
Schur complement, uniformly in the mesh size).

Methods (``method=``):

``"gmres"`` (default)
    GMRES, right-preconditioned (so ``rtol`` applies to the true residual
    :math:`\|b - Ax\|/\|b\|`; flexible GMRES by default, see ``krylov`` below), with
    the block upper-triangular preconditioner
    :math:`\begin{pmatrix} \hat A & B^T \\ 0 & -\eta^{-1}\hat M_p\end{pmatrix}^{-1}`
    (PETSc ``fieldsplit`` of Schur type, ``fact_type=upper``, with ``B^T`` taken from
    the operator: until the night of 2026-12-17 PETSc took it from the preconditioning
    matrix, which has none, so the preconditioner was block-diagonal in effect;
    ``block_preconditioner = "diagonal"`` keeps that for reruns of the past): for the velocity
    block, one scalar BoomerAMG V-cycle on each component's diagonal block, added
    (``velocity_amg="components"``, hybrid Gauss–Seidel smoothing; ``"nodal"``: one
    systems-AMG V-cycle on the whole block, nodal coarsening on the 3 components, the
    default before 2026-12-17), and four Chebyshev–Jacobi iterations with the
    pressure mass matrix (fixed eigenvalue bounds, so a fixed linear operator).
    The fastest configuration measured (see ``benchmarks/stokes_solver.py``): the
    component blocks hold a third of the block's entries, so their V-cycles cost about a
    third, for about as many iterations (33 against 34 at 5.9e5 DOFs, 4.2 against 8.7 s
    on 2 ranks).
``"minres"``
    MINRES with the symmetric positive block-diagonal preconditioner
    :math:`\mathrm{diag}(\hat A, \eta^{-1}\hat M_p)^{-1}` (additive fieldsplit,
    symmetric smoothing).  Its norm is the preconditioned residual; it needs
    about 1.3× the iterations of ``"gmres"`` at a similar cost per iteration.
``"mumps"``
    A direct LU factorization with MUMPS of the monolithic (block-assembled)
    matrix.
``"factored"``
    GMRES (right-preconditioned, true-residual ``rtol``; flexible by default) on the
    monolithic matrix,
    preconditioned by a MUMPS factorization of an *earlier* operator: the time
    loop's operator changes only through the mesh motion (ρ enters the right-hand
    side alone), so a factorization made a few steps before is a near-exact
    inverse and GMRES needs one to three iterations.  :meth:`StokesSolver.update_operator`
    reassembles the matrix in place and keeps the factorization unless asked to
    rebuild it (or the last solve needed more than ``rebuild_iterations``).  On the
    report's 150k-DOF chute: 2 iterations per step against 66 for ``"gmres"``; memory
    that of MUMPS (about 18 kB per DOF, measured), so it is the method up to a few
    10⁵ DOFs per node (``benchmarks/fullmodel_step_cost.py``).

Krylov method of ``"gmres"`` and ``"factored"`` (``krylov=``): ``"fgmres"`` (default,
since 2026-12-18) or ``"gmres"``.  Both minimize the same true residual over the same
space (the preconditioner is a fixed linear operator), so their iterates agree to
round-off.  Right-preconditioned GMRES keeps only the Krylov basis V and builds the
solution x0 + P⁻¹(V y) at the end, one more application of the preconditioner; flexible
GMRES keeps the preconditioned vectors Z = P⁻¹V too and builds x0 + Z y.  A warm solve
on kept factors takes 1-2 iterations, so that last application was a third or more of
it (one application of the factors costs about 16 operator products): on the report's
full chute 49-57 -> 33-34 operator products per warm solve, the same 1.8 iterations
(``benchmarks/fullmodel_step_cost.py``, README).  The price is one more stored vector
per iteration (0.26 kB per DOF at a from-zero solve's 33 iterations).

The operator and the preconditioner are assembled and set up once by
:meth:`StokesSolver.assemble_operator` and reused by every :meth:`StokesSolver.solve`
(which reassembles only the right-hand side); call ``assemble_operator()``
again after the mesh moves or a coefficient of the bilinear form changes.

PETSc options are a plain dict merged over the method's defaults
(``defaults | options``), set under ``prefix`` for the set-up and removed from
the global options database right after it.  Option names are relative to the
prefix; the velocity and pressure splits are ``fieldsplit_u_`` and
``fieldsplit_p_``.

Memory guard (``"mumps"``, ``"factored"``): with ``memory_fraction`` (or
``memory_limit_mb``) every factorization gets a per-rank limit in MUMPS's ICNTL(23).
MUMPS then sizes its work space to fit the limit and refuses a factorization that cannot
fit it (INFOG(1) = −19): exact factors before it allocates them.  It also gives its work
space much of a generous limit (virtual memory, not touched): so from the second
factorization on the limit passed is capped at the last factorization's own estimate
(the sparsity never changes), which is what MUMPS allocates without a limit.  The
solver raises :class:`FactorizationMemoryError` (or, with ``blr_fallback``, first retries
with block low-rank factors) where the OOM killer would otherwise end the job.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from common.logs import get_logger
from common.memory import node_share_mb, return_freed_memory
from fullmodel.params import (
    AMORTIZED_WINDOW_FRACTION,
    LDLT_FACTOR_FLOP_RATE,
    SOLVE_TO_FACTOR_FLOP_RATE,
)
from fullmodel.solvers.blocked_copy import BlockedCopy
from fullmodel.solvers.boomeramg import BOOMERAMG as _BOOMERAMG
from fullmodel.solvers.column_multigrid import ColumnMultigrid
from fullmodel.solvers.records import SolveRecord, check, record_from_ksp
from fullmodel.solvers.stokes_refill import OperatorRefill, RefillNotApplicable

log = get_logger(__name__)

__all__ = [
    "BLOCK_PRECONDITIONERS",
    "METHODS",
    "FactorizationMemoryError",
    "REBUILD_RULES",
    "StokesSolver",
    "FactorCost",
    "KRYLOV_METHODS",
    "SOLVE_TO_FACTOR_FLOP_RATE",
    "amortized_rebuild_due",
    "block_low_rank_options",
    "mumps_factor_cost",
    "default_options",
    "product_seconds",
    "rigid_body_modes",
    "VELOCITY_AMGS",
    "velocity_amg_options",
    "component_options",
]

METHODS = ("gmres", "minres", "mumps", "factored")
# The Krylov method of "gmres" and "factored" (module docstring): flexible GMRES saves the
# application of the preconditioner that GMRES spends building its solution.
KRYLOV_METHODS = ("fgmres", "gmres")
REBUILD_RULES = ("amortized", "amortized_seconds", "iterations")
OPERATOR_ASSEMBLIES = ("vectorized", "dolfinx")
# The velocity block of the Krylov methods' products: the assembled AIJ matrix, or a BAIJ
# copy refilled from it (fullmodel.solvers.blocked_copy).
VELOCITY_MATRICES = ("aij", "blocked")
# dolfinx's assembly of each operator layout (the refill's reference and fall-back).
_DOLFINX_ASSEMBLY = {"block": fem_petsc.assemble_matrix_block,
                     "nest": fem_petsc.assemble_matrix_nest}
# The vectorized refill is used only if it agrees with dolfinx's assembly to this
# (relative, max row sum): both compute the same exact integrals, to round-off.
REFILL_TOLERANCE = 1e-12
# "amortized", "amortized_seconds": the kept factorization is rebuilt anyway after a solve
# that needed more Krylov iterations than this — well inside one GMRES restart (30), where
# the cost of an iteration stays what it was when the rule priced it.
AMORTIZED_MAX_ITERATIONS = 20
# "factored": GMRES on the factorization of an earlier operator stops after this many
# iterations, and the solver refactorizes the current operator and solves again from where
# it stopped (a kept AMG is rebuilt likewise after a solve that failed at its own limit):
# on the pattern chute near a rupture, GMRES on stale factors ran to its 200-iteration
# limit (9 s at 8e4 DOFs) and the time loop halved Δt and redid the step, where a fresh
# factorization costs 1-2 s.
STALE_MAX_ITERATIONS = 3 * AMORTIZED_MAX_ITERATIONS
MUMPS_MEMORY_REFUSED = -19  # INFOG(1): the estimate exceeds the work-space limit ICNTL(23)


def block_low_rank_options(tolerance: float) -> dict[str, Any]:
    """The PETSc options (relative to the prefix) of MUMPS block low-rank factors with this
    dropping tolerance (ICNTL(35), CNTL(7))."""
    return {"mat_mumps_icntl_35": 1, "mat_mumps_cntl_7": tolerance}


class FactorizationMemoryError(MemoryError):
    """MUMPS refused a factorization that does not fit the guard's limit per rank.

    Exact factors are refused after the analysis, before anything is allocated; block
    low-rank ones, whose compression is known only as they are made, can also stop during
    the factorization, inside the limit (measured: ``tests/test_memory_guard.py``).
    ``estimate_mb`` is MUMPS's estimate for its largest rank (INFOG(16), compressed:
    INFOG(36)), with its margin for delayed pivots (ICNTL(14)), which the limit may trim;
    ``allocated_mb`` what MUMPS had allocated when it stopped (INFOG(18): 0 when refused
    after the analysis)."""

    def __init__(self, estimate_mb: float, limit_mb: float, detail: str, compressed: bool,
                 allocated_mb: float = 0.0):
        self.estimate_mb, self.limit_mb = float(estimate_mb), float(limit_mb)
        self.compressed = compressed
        self.allocated_mb = float(allocated_mb)
        advice = ("run on more nodes or ranks, or set solver.stokes = 'iterative'"
                  if compressed else "run on more nodes or ranks, or set "
                  "solver.blr_tolerance (compressed factors) or solver.stokes = "
                  "'iterative'")
        kind = "block low-rank" if compressed else "exact"
        super().__init__(
            f"the Stokes factorization ({kind} factors) does not fit the memory guard's "
            f"{limit_mb:.0f} MB per rank ({detail}; MUMPS estimates {estimate_mb:.0f} MB "
            f"for its largest rank with its pivoting margin); {advice}")


def _local_values(v: PETSc.Vec) -> np.ndarray:
    """A copy of this rank's values of a vector (a nest's blocks one after the other)."""
    if v.getType() == PETSc.Vec.Type.NEST:
        return np.concatenate([sub.array_r for sub in v.getNestSubVecs()])
    return v.array_r.copy()


def _add_local_values(v: PETSc.Vec, values: np.ndarray) -> None:
    """v += values, in the layout of :func:`_local_values`."""
    if v.getType() == PETSc.Vec.Type.NEST:
        start = 0
        for sub in v.getNestSubVecs():
            n = sub.getLocalSize()
            sub.array[:] += values[start:start + n]
            start += n
        v.stateIncrease()
    else:
        v.array[:] += values


def amortized_rebuild_due(costs: Sequence[float],
                          window_fraction: float = AMORTIZED_WINDOW_FRACTION) -> bool:
    """Whether to rebuild a preconditioner before the next solve, given the cost of each
    solve since it was built (``costs[0]`` includes building it).

    The mean cost per solve of a cycle of n solves, (c₁ + … + cₙ)/n, falls while the
    next solve costs less than the mean and rises after.  The rule rebuilds once the
    recent solves have cost at least the mean: with costs that do not fall with the
    factors' age, keeping them can only raise the mean.  "Recent" is the last
    ``window_fraction`` of the cycle's solves after the first (at least one): a single
    dear solve (the inlet noise's knots cost a warm solve an iteration or two more) does
    not trigger a rebuild that fresh factors would not make cheaper, while for costs
    that grow with age the window lags the optimum by about an eighth of the cycle,
    where the mean is flat (a few 1e-3 above the least on the profiles of the tests).
    With ``window_fraction = 0`` it rebuilds after the first solve that costs the mean
    (the rule until the night of 2026-12-17), one solve past the least mean.  A cost
    paid at every solve whatever the decision (the refill of the operator, the rest of
    the time step) shifts every cₙ and the mean alike and does not change the decision.
    """
    n = len(costs)
    if n < 2:
        return False
    recent = costs[n - max(1, int(window_fraction * (n - 1))):]
    return sum(recent) / len(recent) >= sum(costs) / n


@dataclasses.dataclass(frozen=True)
class FactorCost:
    """MUMPS's own count of a factorization's work, in units of one Krylov iteration on
    the kept factors: what the ``"amortized"`` rule charges.

    The rule uses the analysis phase's estimates, which depend on the matrix's structure
    and ordering only: ``flops`` (RINFOG(1)) and ``entries`` (INFOG(3), the estimated
    space of the factors, all ranks).  The factorization's effective counts
    (RINFOG(3), INFOG(29)) also depend on the numerical pivoting — two runs whose states
    differed by 1e-15 had effective flops 6 % apart on 2 ranks — and are kept for the
    record.  An application of the factors uses each entry once (2 flops; twice for the
    one triangle of an LDLᵀ factorization, ``symmetric``), an iteration adds one product
    with the operator (``nnz``)."""

    flops: float
    entries: float
    nnz: float
    effective_flops: float
    effective_entries: float
    solve_to_factor_flop_rate: float = SOLVE_TO_FACTOR_FLOP_RATE
    symmetric: bool = False

    @property
    def iteration_flops(self) -> float:
        return (4.0 if self.symmetric else 2.0) * self.entries + 2.0 * self.nnz

    @property
    def in_iterations(self) -> float:
        """The factorization's cost in Krylov iterations on its factors (an LDLᵀ
        factorization's flops at :data:`~fullmodel.params.LDLT_FACTOR_FLOP_RATE` of LU's
        rate)."""
        rate = self.solve_to_factor_flop_rate / (LDLT_FACTOR_FLOP_RATE if self.symmetric
                                                 else 1.0)
        return rate * self.flops / self.iteration_flops


def _mumps_count(value: float) -> float:
    """MUMPS reports integer counts above 2^31 in millions, negated."""
    return -value * 1e6 if value < 0 else float(value)


def mumps_factor_cost(factor: PETSc.Mat, operator: PETSc.Mat,
                      solve_to_factor_flop_rate: float = SOLVE_TO_FACTOR_FLOP_RATE,
                      symmetric: bool = False) -> FactorCost:
    """The :class:`FactorCost` of a MUMPS factorization of ``operator`` (collective);
    ``symmetric``: an LDLᵀ factorization (its entries are one triangle's)."""
    nnz = float(operator.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"])
    return FactorCost(flops=float(factor.getMumpsRinfog(1)),
                      entries=_mumps_count(factor.getMumpsInfog(3)), nnz=nnz,
                      effective_flops=float(factor.getMumpsRinfog(3)),
                      effective_entries=_mumps_count(factor.getMumpsInfog(29)),
                      solve_to_factor_flop_rate=solve_to_factor_flop_rate,
                      symmetric=symmetric)

# Reason code of a direct solve whose true residual exceeds ``direct_residual_tol``
# (outside PETSc's range of KSP reasons).
TRUE_RESIDUAL_TOO_LARGE = -100

# MINRES needs a symmetric positive preconditioner: symmetric smoothing.
_BOOMERAMG_SYMMETRIC = _BOOMERAMG | {
    "pc_hypre_boomeramg_relax_type_down": "symmetric-SOR/Jacobi",
    "pc_hypre_boomeramg_relax_type_up": "symmetric-SOR/Jacobi",
}

# The pressure mass matrix: four Chebyshev-Jacobi iterations inside a PCKSP (its
# inner solver works on the mass matrix, not on the Schur complement).  The
# eigenvalues of diag(M)^-1 M for P1 tetrahedra lie in [1/2, 5/2] on any mesh
# (Wathen 1987), so the bounds are fixed: no estimate, a fixed linear operator.
_PRESSURE_MASS = {
    "fieldsplit_p_ksp_type": "preonly",
    "fieldsplit_p_pc_type": "ksp",
    "fieldsplit_p_ksp_ksp_type": "chebyshev",
    "fieldsplit_p_ksp_ksp_max_it": 4,
    "fieldsplit_p_ksp_ksp_norm_type": "none",
    "fieldsplit_p_ksp_ksp_chebyshev_eigenvalues": "0.5,2.5",
    "fieldsplit_p_ksp_pc_type": "jacobi",
}

_DEFAULTS: dict[str, dict[str, Any]] = {
    "gmres": {
        # ksp_type: default_options' krylov.  Right preconditioning: rtol applies to the
        # true residual.  The preconditioner is a fixed linear operator; the flexible
        # variant only keeps P^-1 V, to build the solution without one more application.
        "ksp_pc_side": "right",
        "ksp_gmres_restart": 100,
        "ksp_rtol": 1e-8,
        "ksp_atol": 1e-50,
        "ksp_max_it": 500,
        "pc_type": "fieldsplit",
        "pc_fieldsplit_type": "schur",
        "pc_fieldsplit_schur_fact_type": "upper",
        # The upper block B^T taken from the operator: PETSc takes the off-diagonal
        # blocks from the preconditioning matrix by default, and ours are empty, which
        # made "upper" block-diagonal in effect until the night of 2026-12-17
        # (block_preconditioner "diagonal"): 48 -> 30 iterations at 5e4 DOFs, 35 -> 18
        # with an exact velocity block.
        "pc_fieldsplit_off_diag_use_amat": True,
        "fieldsplit_u_ksp_type": "preonly",
        **_PRESSURE_MASS,
    },
    "minres": {
        "ksp_type": "minres",
        "ksp_rtol": 1e-8,
        "ksp_atol": 1e-50,
        "ksp_max_it": 500,
        "pc_type": "fieldsplit",
        "pc_fieldsplit_type": "additive",
        "fieldsplit_u_ksp_type": "preonly",
        **_PRESSURE_MASS,
    },
    "factored": {
        # ksp_type: default_options' krylov (flexible GMRES unless asked otherwise)
        "ksp_pc_side": "right",
        "ksp_gmres_restart": 30,
        "ksp_rtol": 1e-8,
        "ksp_atol": 1e-50,
        "ksp_max_it": 200,
        "pc_type": "lu",
        "pc_factor_mat_solver_type": "mumps",
        "mat_mumps_icntl_14": 80,
    },
    "mumps": {
        "ksp_type": "preonly",
        "pc_type": "lu",
        "pc_factor_mat_solver_type": "mumps",
        # Working-space increase (percent) for the delayed pivots of a saddle point.
        "mat_mumps_icntl_14": 80,
    },
}


VELOCITY_AMGS = ("components", "nodal", "columns")
# "gmres": "upper", the block upper-triangular preconditioner, or "diagonal", the
# block-diagonal one that "upper" amounted to before the night of 2026-12-17 (its B^T
# block was the preconditioning matrix's, which is zero), selectable to rerun the past.
BLOCK_PRECONDITIONERS = ("upper", "diagonal")


def velocity_amg_options(velocity_amg: str, symmetric: bool = False) -> dict[str, Any]:
    """The options of the velocity block's AMG (relative to the prefix; ``symmetric``:
    symmetric smoothing, for MINRES).

    ``"components"``: an additive split of the three velocity components (the matrix's
    block size), one scalar BoomerAMG V-cycle on each component's diagonal block — a
    third of the block's entries, so a V-cycle costs about a third of the systems AMG's,
    while the couplings between components (the strain rate's ∂ᵢvⱼ∂ⱼwᵢ terms) are left
    to GMRES: 1 fewer to 4 more iterations at cell aspect 2-8.  Measured
    (``benchmarks/stokes_solver.py``, 2 ranks, 5.9e5 DOFs, the night of 2026-12-17): 4.2 s
    against 8.7 s per solve (earlier that day, block-diagonal in effect: 9.4 against
    20.2 s, 2.9 against 3.9 kB per DOF).
    ``"nodal"``: one systems-AMG V-cycle on the whole block (the default before
    2026-12-17).
    ``"columns"`` (``"gmres"`` only): the column multigrid cycle of
    :mod:`fullmodel.solvers.column_multigrid`, which :class:`StokesSolver` attaches as a
    Python PC once the split exists.
    """
    if velocity_amg not in VELOCITY_AMGS:
        raise ValueError(f"unknown velocity AMG {velocity_amg!r}; expected one of "
                         f"{VELOCITY_AMGS}")
    if velocity_amg == "columns":
        # The column multigrid cycle (column_multigrid), attached by StokesSolver after the
        # split is set up: "none" until then, so PETSc builds nothing for it.
        return {"fieldsplit_u_pc_type": "none"}
    amg = _BOOMERAMG_SYMMETRIC if symmetric else _BOOMERAMG
    if velocity_amg == "nodal":
        return {f"fieldsplit_u_{k}": v for k, v in amg.items()}
    scalar = {k: v for k, v in amg.items() if k != "pc_hypre_boomeramg_nodal_coarsen"}
    options = {"fieldsplit_u_pc_type": "fieldsplit",
               "fieldsplit_u_pc_fieldsplit_type": "additive",
               "fieldsplit_u_pc_fieldsplit_block_size": 3}
    options |= component_options({"ksp_type": "preonly"} | scalar)
    return options


def component_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` (relative to a sub-solver's prefix) for each velocity component's
    solver of the ``"components"`` velocity AMG, under their prefixes."""
    return {f"fieldsplit_u_fieldsplit_{i}_{key}": value
            for i in range(3) for key, value in options.items()}


def default_options(method: str, velocity_amg: str = "components",
                    block_preconditioner: str = "upper",
                    krylov: str = "fgmres") -> dict[str, Any]:
    """A copy of the default PETSc options (relative to the prefix) of ``method``;
    ``"gmres"`` and ``"minres"`` with the velocity AMG ``velocity_amg``, ``"gmres"`` with
    the block preconditioner ``block_preconditioner`` (:data:`BLOCK_PRECONDITIONERS`),
    ``"gmres"`` and ``"factored"`` with the Krylov method ``krylov``
    (:data:`KRYLOV_METHODS`)."""
    if method not in _DEFAULTS:
        raise ValueError(f"unknown Stokes method {method!r}; expected one of {METHODS}")
    if block_preconditioner not in BLOCK_PRECONDITIONERS:
        raise ValueError(f"unknown block preconditioner {block_preconditioner!r}; expected "
                         f"one of {BLOCK_PRECONDITIONERS}")
    if krylov not in KRYLOV_METHODS:
        raise ValueError(f"unknown Krylov method {krylov!r}; expected one of "
                         f"{KRYLOV_METHODS}")
    options = dict(_DEFAULTS[method])
    if method in ("gmres", "factored"):
        options["ksp_type"] = krylov
    if method in ("gmres", "minres"):
        options |= velocity_amg_options(velocity_amg, symmetric=method == "minres")
    if method == "gmres":
        options["pc_fieldsplit_off_diag_use_amat"] = block_preconditioner == "upper"
    return options


def product_seconds(A: PETSc.Mat, comm: MPI.Comm, repeats: int = 10) -> float:
    """Seconds of one product ``A x``, the mean of ``repeats`` after a warm-up one, between
    barriers on ``comm`` (the slowest rank's; ``A`` may be a sequential matrix of each
    rank, timed on all at once)."""
    x = A.createVecRight()
    y = A.createVecLeft()
    x.set(1.0)
    A.mult(x, y)  # warm-up
    comm.Barrier()
    t0 = time.perf_counter()
    for _ in range(repeats):
        A.mult(x, y)
    comm.Barrier()
    elapsed = (time.perf_counter() - t0) / repeats
    x.destroy()
    y.destroy()
    return elapsed


def rigid_body_modes(V: fem.FunctionSpace, periodic=None) -> PETSc.NullSpace:
    """The six rigid-body modes of a 3D vector space, orthonormalized (near null space for AMG);
    with a :class:`~fullmodel.solvers.periodic.PeriodicMap`, their values at its reduced dofs
    (the modes that involve y are then only nearly periodic: a hint, as AMG takes it)."""
    index_map = V.dofmap.index_map
    bs = V.dofmap.index_map_bs
    n_local = index_map.size_local
    x = V.tabulate_dof_coordinates()[:n_local]
    basis = [np.zeros(n_local * bs, dtype=PETSc.ScalarType) for _ in range(6)]
    for i in range(3):
        basis[i][i::bs] = 1.0
    basis[3][0::bs], basis[3][1::bs] = -x[:, 1], x[:, 0]
    basis[4][0::bs], basis[4][2::bs] = x[:, 2], -x[:, 0]
    basis[5][2::bs], basis[5][1::bs] = x[:, 1], -x[:, 2]
    vecs = []
    for b in basis:
        vec = PETSc.Vec().createMPI((n_local * bs, None), bsize=bs, comm=V.mesh.comm)
        vec.array[:] = b
        if periodic is not None:
            vec = periodic.restrict(vec, periodic.create_vector())
        vecs.append(vec)
    # Orthonormalize (Gram-Schmidt, twice for safety).
    for _ in range(2):
        for i, vi in enumerate(vecs):
            for vj in vecs[:i]:
                vi.axpy(-vi.dot(vj), vj)
            vi.normalize()
    return PETSc.NullSpace().create(vectors=vecs, comm=V.mesh.comm)


def _as_form(form):
    if form is None or isinstance(form, fem.FormMetaClass):
        return form
    return fem.form(form)


def _as_forms(forms):
    if isinstance(forms, (list, tuple)):
        return [_as_forms(f) for f in forms]
    return _as_form(forms)


class StokesSolver:
    """Solve the P2–P1 Stokes system assembled from UFL block forms.

    Parameters
    ----------
    V, Q:
        Velocity (vector P2) and pressure (P1) spaces.
    a:
        ``[[a00, a01], [a10, None]]`` UFL (or compiled) bilinear forms.
    L:
        ``[L0, L1]`` UFL (or compiled) linear forms, reassembled at every solve.
    bcs:
        Dirichlet conditions on ``V`` (or a sub-space of it).
    eta:
        The viscosity (a ``fem.Constant`` or any positive UFL expression): it
        scales the pressure mass matrix that stands in for the Schur complement.
    method:
        ``"gmres"`` (block-triangular GMRES), ``"minres"`` (block-diagonal) or
        ``"mumps"`` (direct).
    options:
        PETSc options (names relative to ``prefix``) merged over the defaults.
    prefix:
        The PETSc options prefix of this problem.
    velocity_pc:
        The matrix the velocity preconditioner is built from: ``"operator"``
        (the strain-rate block ``a00`` itself) or ``"vector_laplacian"``
        (``∫ η ∇v:∇w dx`` with the same Dirichlet conditions, which decouples
        the components).
    velocity_amg:
        ``"gmres"``, ``"minres"``: the velocity block's AMG, ``"components"`` (a scalar
        V-cycle on each component's diagonal block) or ``"nodal"`` (one systems-AMG
        V-cycle on the whole block; before 2026-12-17); see :func:`velocity_amg_options`.
        ``"gmres"`` also ``"columns"``: the multigrid cycle of exact column solves,
        horizontal coarsening and a depth-integrated coarse space
        (:mod:`fullmodel.solvers.column_multigrid`).
    column_options:
        ``"columns"``: keywords of :class:`~fullmodel.solvers.column_multigrid.ColumnMultigrid`
        (``weight``, ``couple_components``, ``profile_iterations``, ``coarsen_below``,
        ``coarse_options``).
    block_preconditioner:
        ``"gmres"``: ``"upper"`` (the block upper-triangular preconditioner) or
        ``"diagonal"`` (block-diagonal: what ``"upper"`` amounted to before the night of
        2026-12-17, about 1.6-1.9x the iterations); see :data:`BLOCK_PRECONDITIONERS`.
    krylov:
        ``"gmres"``, ``"factored"``: ``"fgmres"`` (flexible GMRES, no application of the
        preconditioner to build the solution) or ``"gmres"`` (before 2026-12-18); the
        same iterates to round-off (module docstring).
    near_nullspace:
        Attach the rigid-body modes to the velocity preconditioning matrix
        (used by GAMG, ignored by BoomerAMG).
    direct_residual_tol:
        ``"mumps"`` only: the largest true relative residual ``‖b − Ax‖/‖b‖``
        accepted from the factorization (a singular or wrongly-declared
        symmetric matrix fails here rather than silently).
    warm_start:
        Start every Krylov solve from the current values of ``u`` and ``p``
        (the previous solution in a time loop); the tolerance stays relative to
        the right-hand side.
    rebuild_rule:
        ``"factored"``: when :meth:`update_operator` rebuilds the factorization.
        ``"amortized"``: once the last quarter of the solves since the factorization
        cost at least the mean cost per solve since then, that factorization included:
        when the cost grows with the factorization's age, near the rebuild point that
        minimizes the mean cost per step (:func:`amortized_rebuild_due`; ``amortized_window``
        is that share).  The costs are counted, not timed: a solve costs its Krylov
        iterations, the factorization
        :attr:`FactorCost.in_iterations` from MUMPS's estimate of its flops, so the
        decisions are the same on every run of the same case (the mesh partition is
        repeatable, ``geometry.chute``).  ``"amortized_seconds"``: the same rule on
        measured seconds (the slowest rank's, with the refill of the operator; the
        default for a day, 2026-12-16: timing noise made its decisions change from run
        to run, and refactorize where costs were flat).  Both also rebuild
        after a solve that needed more than ``AMORTIZED_MAX_ITERATIONS`` or did not
        converge.
        ``"iterations"``: after a solve that needed more than ``rebuild_iterations``
        (the rule until 2026-12-16; deterministic, but in the nonlinear stage it
        refactorized every 2-3 steps).
    memory_fraction:
        ``"mumps"``, ``"factored"``: the memory guard (module docstring): each
        factorization may use at most this fraction of its rank's even share of the
        memory available on the node when it starts (``common.memory.node_share_mb``:
        the kernel's available memory, or a control group's room); 0 = no guard.
    memory_limit_mb:
        The guard's limit per rank in MB, instead of ``memory_fraction`` (0 = unset).
    blr_fallback:
        ``"factored"``: when the guard refuses exact factors, factor with block low-rank
        compression at this tolerance instead (only the preconditioner changes, not the
        solve's tolerance), for this and every later factorization; 0 = raise.
    rebuild_iterations:
        ``"factored"`` with ``rebuild_rule = "iterations"``: :meth:`update_operator`
        rebuilds the factorization after a solve that needed more iterations than this.
        With ``reuse_preconditioner`` (``"gmres"``, ``"minres"``): after a solve that
        needed more than this or 20 % more than the first solve after the set-up,
        whichever is larger.
    reuse_preconditioner:
        ``"gmres"``, ``"minres"``: :meth:`update_operator` reassembles the operator in
        place and keeps the AMG hierarchy and the pressure mass matrix of an earlier
        mesh, rebuilt by the rule above (``"factored"`` always reuses).
    operator_assembly:
        ``"mumps"``, ``"factored"`` (walls or periodic sides, where it makes the full
        operator before the reduction): ``"vectorized"`` refills the monolithic operator
        from numpy element matrices through PETSc's COO assembly
        (:mod:`fullmodel.solvers.stokes_refill`; 4× faster than dolfinx's block assembly
        on the report's full chute, 2–4 kB more per DOF at the peak); it is checked against
        dolfinx's assembly of ``a`` at the first assembly and not used (a log line says
        so) unless they agree to ``REFILL_TOLERANCE``.  ``"gmres"``, ``"minres"`` with
        walls (since 2026-12-17): the same for their nest of blocks [[A, Bᵀ], [B, 0]].
        ``"dolfinx"``: always dolfinx's.
    velocity_matrix:
        ``"gmres"``, ``"minres"`` (no periodic sides; moot for the factorizations): the
        velocity block in the Krylov solve's products (the operator's, the column
        multigrid's finest level's): ``"aij"``, the assembled matrix, or ``"blocked"``, a
        BAIJ copy (block size 3) refilled from it after every assembly
        (:mod:`fullmodel.solvers.blocked_copy`: a faster product for more memory;
        README).  The preconditioners are built on the AIJ matrix either way.
    periodic:
        ``(map_V, map_Q)``, the :class:`~fullmodel.solvers.periodic.PeriodicMap` of
        each space for periodic sides: every block is reduced to Pᵢᵀ Aᵢⱼ Pⱼ, the
        right-hand side folded, the solution expanded (the same preconditioners
        on the reduced blocks; ``"mumps"`` factorizes the reduced nest as AIJ).
    """

    def __init__(
        self,
        V: fem.FunctionSpace,
        Q: fem.FunctionSpace,
        a: Sequence[Sequence[Any]],
        L: Sequence[Any],
        bcs: Sequence[fem.DirichletBCMetaClass],
        eta,
        method: str = "gmres",
        options: Mapping[str, Any] | None = None,
        prefix: str = "stokes_",
        velocity_pc: str = "operator",
        velocity_amg: str = "components",
        block_preconditioner: str = "upper",
        krylov: str = "fgmres",
        near_nullspace: bool = True,
        direct_residual_tol: float = 1e-8,
        periodic: tuple[Any, Any] | None = None,
        warm_start: bool = False,
        rebuild_iterations: int = 5,
        reuse_preconditioner: bool = False,
        rebuild_rule: str = "amortized",
        solve_to_factor_flop_rate: float = SOLVE_TO_FACTOR_FLOP_RATE,
        amortized_window: float = AMORTIZED_WINDOW_FRACTION,
        memory_fraction: float = 0.0,
        memory_limit_mb: float = 0.0,
        blr_fallback: float = 0.0,
        operator_assembly: str = "vectorized",
        step_rtol: float = 0.0,
        column_options: Mapping[str, Any] | None = None,
        velocity_matrix: str = "aij",
    ):
        if method not in METHODS:
            raise ValueError(f"unknown Stokes method {method!r}; expected one of {METHODS}")
        if velocity_pc not in ("operator", "vector_laplacian"):
            raise ValueError(
                f"velocity_pc must be 'operator' or 'vector_laplacian', got {velocity_pc!r}"
            )
        if velocity_amg not in VELOCITY_AMGS:
            raise ValueError(f"unknown velocity AMG {velocity_amg!r}; expected one of "
                             f"{VELOCITY_AMGS}")
        if velocity_amg == "columns" and method == "minres":
            # (the factorizations have no velocity preconditioner: the choice is moot there)
            raise ValueError("velocity_amg 'columns' is a preconditioner of method 'gmres', "
                             "not of 'minres' (its cycle is not symmetric)")
        if not 0.0 <= memory_fraction <= 1.0:
            raise ValueError(f"memory_fraction must be in [0, 1], got {memory_fraction!r}")
        if memory_limit_mb < 0 or blr_fallback < 0:
            raise ValueError("memory_limit_mb and blr_fallback must be >= 0")
        if operator_assembly not in OPERATOR_ASSEMBLIES:
            raise ValueError(f"unknown operator assembly {operator_assembly!r}; expected one "
                             f"of {OPERATOR_ASSEMBLIES}")
        if velocity_matrix not in VELOCITY_MATRICES:
            raise ValueError(f"unknown velocity matrix {velocity_matrix!r}; expected one of "
                             f"{VELOCITY_MATRICES}")
        if velocity_matrix == "blocked" and periodic and method in ("gmres", "minres"):
            # (the factorizations' monolithic matrix has no velocity block: moot there)
            raise ValueError("velocity_matrix 'blocked' is not implemented with periodic "
                             "sides (their reduced blocks PᵀAP)")
        if not 0.0 <= step_rtol < 1.0:
            raise ValueError(f"step_rtol must be in [0, 1), got {step_rtol!r}")
        if rebuild_rule not in REBUILD_RULES:
            raise ValueError(f"unknown rebuild rule {rebuild_rule!r}; expected one of "
                             f"{REBUILD_RULES}")
        self.V, self.Q = V, Q
        self.comm = V.mesh.comm
        self.method = method
        self.prefix = prefix
        self.velocity_amg = velocity_amg
        self.column_options = dict(column_options or {})
        self._columns: ColumnMultigrid | None = None
        self.block_preconditioner = block_preconditioner
        self.options = default_options(method, velocity_amg, block_preconditioner,
                                       krylov) | dict(options or {})
        self.bcs = list(bcs)
        self.velocity_pc = velocity_pc
        self.near_nullspace = near_nullspace
        self.direct_residual_tol = float(direct_residual_tol)
        self.periodic = periodic
        self.warm_start = bool(warm_start)
        # A warm solve may stop at step_rtol times its initial residual, the flow's change
        # since the last solve (never below rtol·‖b‖); see _set_tolerance.
        self.step_rtol = float(step_rtol) if method != "mumps" else 0.0
        self._solution = None  # (u, p) that the last converged solve wrote its solution into
        self._warm_from_solution = False  # this solve's initial guess is that solution
        self._increment = None  # this solve's predicted change of the solution (solve())
        self._directions = []  # or the changes its guess is projected on (solve())
        # ‖b - A x0‖ after / before the projection of the last solve's guess (or None)
        self.guess_residual_reduction: float | None = None
        self._guess_time = 0.0  # seconds of the last solve's guess (in its solve_time)
        self._rtol = None  # the configured relative tolerance (after the set-up)
        self._rtol_now = None  # this solve's
        self.rebuild_iterations = int(rebuild_iterations)
        self.rebuild_rule = rebuild_rule
        self.rebuild_reasons: collections.Counter = collections.Counter()
        self._cycle_costs: list[float] = []  # cost of each solve since the factorization
        self.solve_to_factor_flop_rate = float(solve_to_factor_flop_rate)
        if not 0.0 <= amortized_window < 1.0:
            raise ValueError(f"amortized_window must be in [0, 1), got {amortized_window!r}")
        self.amortized_window = float(amortized_window)
        self.memory_fraction = float(memory_fraction)
        self.memory_limit_mb = float(memory_limit_mb)
        self.blr_fallback = float(blr_fallback) if method == "factored" else 0.0
        self.memory_fallbacks = 0  # exact factorizations refused, redone compressed
        self.factor_memory_limit_mb: float | None = None  # of the last factorization
        self._factor_estimate_mb: int | None = None  # MUMPS's, of the last one (all ranks)
        self.factor_cost: FactorCost | None = None  # of the factorization in use
        self.pc_setup_seconds = 0.0  # of the last preconditioner set-up (this rank)
        self.monolithic = method in ("mumps", "factored")
        self.reuse = method == "factored" or (bool(reuse_preconditioner)
                                              and method in ("gmres", "minres"))
        self._first_iterations = None  # of the first solve after the set-up
        self.factorizations = 0  # preconditioner set-ups so far
        self.solves_since_setup = 0
        self._rebuild_next = False
        self.a = _as_forms(a)
        self.L = _as_forms(L)
        p, q = ufl.TrialFunction(Q), ufl.TestFunction(Q)
        # Sign of the Schur complement approximation: negative for the
        # triangular preconditioner (S = -B A^-1 B^T), positive (SPD) for MINRES.
        sign = -1.0 if method == "gmres" else 1.0
        self._a_mass = fem.form(sign / eta * p * q * ufl.dx)
        self._a_velocity_pc = None
        if velocity_pc == "vector_laplacian":
            v, w = ufl.TrialFunction(V), ufl.TestFunction(V)
            self._a_velocity_pc = fem.form(eta * ufl.inner(ufl.grad(v), ufl.grad(w)) * ufl.dx)
        V_map, Q_map = V.dofmap.index_map, Q.dofmap.index_map
        self._n_u_local = V_map.size_local * V.dofmap.index_map_bs
        self._n_p_local = Q_map.size_local
        self.dofs = V_map.size_global * V.dofmap.index_map_bs + Q_map.size_global
        self.ksp: PETSc.KSP | None = None
        self.A = self.P = None
        self.setup_time = 0.0
        self._setup_pending = 0.0
        self.timings = {"assemble": 0.0, "setup": 0.0}
        self._b = self._x = None
        self._full = None  # periodic, monolithic: the kept full operator (see below)
        self.eta = eta
        # 'vectorized': decided at the first monolithic assembly (None until then)
        self.operator_assembly = operator_assembly
        self._refill: OperatorRefill | None = None
        self.velocity_matrix = velocity_matrix
        self._blocked: BlockedCopy | None = None  # velocity_matrix "blocked": A00's copy
        self._krylov_A: PETSc.Mat | None = None  # ... and the nest of blocks holding it
        self.refill_difference: float | None = None  # its check against dolfinx's

    # -- operator -------------------------------------------------------------------------
    def assemble_operator(self) -> float:
        """Assemble the matrices and set up the preconditioner; returns the seconds taken.

        ``self.timings`` keeps the split: ``assemble`` (matrices) and ``setup``
        (KSP and preconditioner: AMG hierarchy, or the MUMPS factorization).
        """
        t0 = time.perf_counter()
        rebuilt = self.ksp is not None
        self._destroy()
        # petsc4py 3.18 only queues objects that Python drops (on a communicator other
        # than COMM_SELF) for a collective clean-up: without it, 7 MB per call leaked.
        # It frees everything queued on the mesh's communicator, so once per time step.
        PETSc.garbage_cleanup(self.comm)
        if rebuilt:
            # The old factorization's pages back to the system before the new one: kept by
            # the allocator, they grew the process by ~40 % at the first refactorization.
            return_freed_memory()
        if self.periodic is not None:
            self._assemble_reduced()
        elif self.monolithic:
            self.A = self._assemble_operator("block")
            if self.options.get("pc_type") == "cholesky":
                # LDL^T of the symmetric indefinite matrix (MUMPS sym=2): the caller
                # vouches that a01 and a10 are transposes of each other.
                self.A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
            self.P = self.A
        else:
            self.A = self._assemble_operator("nest")
            A00 = self.A.getNestSubMatrix(0, 0)
            if self._a_velocity_pc is not None:
                P00 = fem_petsc.assemble_matrix(self._a_velocity_pc, bcs=self.bcs)
                P00.assemble()
            else:
                P00 = A00
            if self.near_nullspace:
                P00.setNearNullSpace(rigid_body_modes(self.V))
            M = fem_petsc.assemble_matrix(self._a_mass)
            M.assemble()
            self.P = PETSc.Mat().createNest([[P00, None], [None, M]], comm=self.comm)
            self.P.assemble()
            self._pc_blocks = (P00, M)
            if self.velocity_matrix == "blocked":  # (moot for the factorizations)
                self._make_blocked()
        t1 = time.perf_counter()
        self._make_ksp()
        t2 = time.perf_counter()
        self.timings = {"assemble": t1 - t0, "setup": t2 - t1}
        self.setup_time = t2 - t0
        self._setup_pending = self.setup_time
        return self.setup_time

    def _assemble_operator(self, layout: str, A: PETSc.Mat | None = None) -> PETSc.Mat:
        """The operator for the current mesh, ``layout`` ``"block"`` (monolithic, the
        factorizations') or ``"nest"`` (the Krylov methods'): into ``A`` (in place) or a
        new matrix.  With ``operator_assembly = "vectorized"`` the refill's own matrix,
        which outlives the preconditioners (:meth:`_destroy` keeps it)."""
        if self._refill is None and self.operator_assembly == "vectorized":
            self._start_refill(layout)
        if self._refill is not None:
            return self._refill.refill()
        assemble = _DOLFINX_ASSEMBLY[layout]
        if A is None:
            A = assemble(self.a, bcs=self.bcs)
        else:
            A.zeroEntries()
            assemble(A, self.a, bcs=self.bcs)
        A.assemble()
        return A

    def _make_blocked(self) -> None:
        """``velocity_matrix = "blocked"``: the Krylov operator, the nest of ``self.A``'s
        blocks with a BAIJ copy of the velocity block (kept with the refill's matrix,
        which keeps its pattern; made anew for dolfinx's new matrices).  A copy whose
        products differ from the block's by more than ``REFILL_TOLERANCE`` is an error."""
        if self._blocked is not None and self._refill is not None:
            self._blocked.refill()
        else:
            if self._blocked is not None:
                self._blocked.destroy()
            self._blocked = BlockedCopy(self.A.getNestSubMatrix(0, 0))
            difference = self._blocked.difference()
            if not difference <= REFILL_TOLERANCE:
                raise RuntimeError(f"the velocity block's BAIJ copy differs from it by "
                                   f"{difference:.2e} (relative) in a product")
        blocks = [[self._blocked.matrix if (i, j) == (0, 0) else self.A.getNestSubMatrix(i, j)
                   for j in range(2)] for i in range(2)]
        blocks = [[b if b is not None and b.handle else None for b in row] for row in blocks]
        self._krylov_A = PETSc.Mat().createNest(blocks, comm=self.comm)
        self._krylov_A.assemble()

    def _start_refill(self, layout: str = "block") -> None:
        """Build the vectorized refill and check it against dolfinx's assembly of ``a``
        (``layout``: ``"block"``, the monolithic operator, or ``"nest"``); keep dolfinx's
        assembly (``operator_assembly = "dolfinx"``) if it does not apply or does not
        agree."""
        self.operator_assembly = "dolfinx"  # unless the check below passes
        reference = _DOLFINX_ASSEMBLY[layout](self.a, bcs=self.bcs)
        reference.assemble()
        try:
            refill = OperatorRefill(self.V, self.Q, self.eta, self.bcs, reference,
                                    layout=layout)
        except RefillNotApplicable as exc:
            log.info("Stokes operator: dolfinx's assembly (the vectorized refill does not "
                     "apply: %s)", exc)
            reference.destroy()
            return
        refill.refill()
        self.refill_difference = refill.difference(reference)
        reference.destroy()
        if not self.refill_difference <= REFILL_TOLERANCE:
            log.info("Stokes operator: dolfinx's assembly (the vectorized refill differs "
                     "from it by %.2e, relative: the forms are not the model's operator)",
                     self.refill_difference)
            refill.destroy()
            return
        self._refill = refill
        self.operator_assembly = "vectorized"

    def _assemble_reduced_monolithic(self, refill: bool = False) -> None:
        """The monolithic operator of periodic sides, Pᵀ A P with P = diag(P_u, P_p).

        The full blocks, their nest, its AIJ copy and the reduced product keep their
        sparsity from the first call: later calls (``refill``, and the rebuilds) assemble
        in place and redo only the numeric conversion and ``MatPtAP`` — about 0.1 s
        where a fresh symbolic product of the velocity block cost 1.5 s at 4e4 DOFs.
        ``refill`` also keeps ``self.A`` (the factorized matrix) the same object.
        With ``operator_assembly = "vectorized"`` the full operator is the refill's own
        matrix (dolfinx's block numbering, which is the nest's AIJ numbering too)."""
        maps = self.periodic
        if self._full is None:
            prolongation = PETSc.Mat().createNest([[maps[0].P, None], [None, maps[1].P]],
                                                  comm=self.comm)
            prolongation.assemble()
            self._full = {"blocks": None, "nest": None, "aij": None,
                          "P": prolongation.convert("aij")}  # in place: P is now AIJ
            if self.operator_assembly == "vectorized":
                self._start_refill()
            if self._refill is None:
                blocks = [[None, None], [None, None]]
                for i in range(2):
                    for j in range(2):
                        if self.a[i][j] is not None:
                            blocks[i][j] = fem_petsc.create_matrix(self.a[i][j])
                self._full["blocks"] = blocks
                self._full["nest"] = PETSc.Mat().createNest(blocks, comm=self.comm)
        full = self._full
        if self._refill is not None:
            full["aij"] = self._refill.refill()
        else:
            for i in range(2):
                for j in range(2):
                    block = full["blocks"][i][j]
                    if block is not None:
                        block.zeroEntries()
                        fem_petsc.assemble_matrix(block, self.a[i][j], bcs=self.bcs)
                        block.assemble()
            full["nest"].assemble()
            if full["aij"] is None:
                full["aij"] = PETSc.Mat()
            full["nest"].convert("aij", out=full["aij"])  # numeric only after the first
        if refill:
            full["aij"].ptap(full["P"], result=self.A)
            return
        self.A = self.P = full["aij"].ptap(full["P"])
        if self.options.get("pc_type") == "cholesky":  # Pᵀ keeps a01 = a10ᵀ
            self.A.setOption(PETSc.Mat.Option.SYMMETRIC, True)

    def _assemble_reduced(self) -> None:
        """The operator of periodic sides: every block Pᵢᵀ Aᵢⱼ Pⱼ (see ``periodic``)."""
        maps = self.periodic
        if self.monolithic:
            self._assemble_reduced_monolithic()
            return
        reduced = [[None, None], [None, None]]
        for i in range(2):
            for j in range(2):
                if self.a[i][j] is None:
                    continue
                full = fem_petsc.assemble_matrix(self.a[i][j], bcs=self.bcs)
                full.assemble()
                reduced[i][j] = maps[i].reduce(full, columns=maps[j])
                full.destroy()
        nest = PETSc.Mat().createNest(reduced, comm=self.comm)
        nest.assemble()
        self.A = nest
        A00 = reduced[0][0]
        if self._a_velocity_pc is not None:
            full = fem_petsc.assemble_matrix(self._a_velocity_pc, bcs=self.bcs)
            full.assemble()
            P00 = maps[0].reduce(full)
            full.destroy()
        else:
            P00 = A00
        if self.near_nullspace:
            P00.setNearNullSpace(rigid_body_modes(self.V, maps[0]))
        full = fem_petsc.assemble_matrix(self._a_mass)
        full.assemble()
        M = maps[1].reduce(full)
        full.destroy()
        self.P = PETSc.Mat().createNest([[P00, None], [None, M]], comm=self.comm)
        self.P.assemble()
        self._pc_blocks = (P00, M)

    def _guard_limit(self) -> tuple[int, str] | None:
        """The memory guard's limit per rank in MB for a factorization starting now, and
        how it was set; None without a guard or a factorization (collective)."""
        if not (self.monolithic and self.options.get("pc_type") in ("lu", "cholesky")):
            return None
        if self.memory_limit_mb > 0:
            return int(self.memory_limit_mb), "solver.memory_limit_mb"
        if self.memory_fraction <= 0:
            return None
        share, ranks = node_share_mb(self.comm)
        limit = int(self.memory_fraction * share)
        return limit, (f"solver.memory_fraction = {self.memory_fraction:g} of "
                       f"{share * ranks:.0f} MB available on the node, {ranks} rank(s)")

    def _make_ksp(self) -> None:
        guard = self._guard_limit()
        if guard is not None and self.factorizations == 0:
            log.info("memory guard: the Stokes factorization may use %d MB per rank (%s)",
                     guard[0], guard[1])
        try:
            self._make_guarded_ksp(guard)
        except FactorizationMemoryError:
            if not self.blr_fallback or self.options.get("mat_mumps_icntl_35"):
                raise
            self.memory_fallbacks += 1
            if self.comm.rank == 0:  # a warning: every rank would print it
                log.warning("exact Stokes factors refused by the memory guard (limit %d MB "
                            "per rank); factoring with block low-rank compression, "
                            "tolerance %g, from now on", guard[0], self.blr_fallback)
            self.options |= block_low_rank_options(self.blr_fallback)
            self._make_guarded_ksp(guard)

    def _make_guarded_ksp(self, guard: tuple[int, str] | None) -> None:
        ksp = PETSc.KSP().create(self.comm)
        ksp.setOptionsPrefix(self.prefix)
        ksp.setOperators(self.krylov_operator, self.P)
        pc = ksp.getPC()
        opts = PETSc.Options()
        options = dict(self.options)
        if guard is not None:
            # MUMPS gives its work space most of the limit, needed or not (5.3 GB of a
            # 10.5 GB limit for an 80 MB factorization: virtual, but it counts against a
            # strict overcommit limit).  The operator's sparsity is fixed, so from the
            # second factorization on the cap is the last one's own estimate, which is
            # what MUMPS allocates without a limit.
            cap = guard[0]
            if self._factor_estimate_mb is not None:
                cap = min(cap, self._factor_estimate_mb)
            options["mat_mumps_icntl_23"] = max(cap, 1)
        self.factor_memory_limit_mb = None if guard is None else float(guard[0])
        keys = [self.prefix + k for k in options]
        for k, v in options.items():
            opts[self.prefix + k] = v
        try:
            ksp.setFromOptions()
            if not self.monolithic:
                nested_is = self.P.getNestISs()
                pc.setType("fieldsplit")
                pc.setFieldSplitIS(("u", nested_is[0][0]), ("p", nested_is[0][1]))
                if self.method == "gmres":
                    # The Schur split is preconditioned by the (scaled) mass matrix.
                    pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.USER, self._pc_blocks[1])
                ksp.setFromOptions()
            # Set the preconditioner up now (sub-solvers read their options here).
            t_setup = time.perf_counter()
            pc.setUp()
            self.pc_setup_seconds = time.perf_counter() - t_setup
            if not self.monolithic:
                for index, sub in enumerate(pc.getFieldSplitSubKSP()):
                    sub.setFromOptions()
                    if index == 0 and self.velocity_amg == "columns":
                        self._attach_columns(sub.getPC())
                    sub.setUp()
                    if sub.getPC().getType() == "fieldsplit":
                        # The velocity components' AMGs: set up now, not at the first
                        # application (inside the first solve's time).
                        for inner in sub.getPC().getFieldSplitSubKSP():
                            inner.setUp()
        finally:
            for k in keys:
                opts.delValue(k)
        self.factor_cost = None
        if guard is not None:
            factor = pc.getFactorMatrix()
            if factor.getMumpsInfog(1) == MUMPS_MEMORY_REFUSED:
                compressed = bool(options.get("mat_mumps_icntl_35"))
                estimate = factor.getMumpsInfog(36 if compressed else 16)
                allocated = factor.getMumpsInfog(18)
                ksp.destroy()
                return_freed_memory()  # what a compressed attempt had allocated
                if cap < guard[0]:  # the last estimate was too tight: the limit decides
                    self._factor_estimate_mb = None
                    self._make_guarded_ksp(guard)
                    return
                raise FactorizationMemoryError(estimate, guard[0], guard[1], compressed,
                                               allocated)
            # INFO(15): this rank's estimate with the pivoting margin, full-rank (an upper
            # bound for compressed factors too).
            self._factor_estimate_mb = self.comm.allreduce(factor.getMumpsInfo(15),
                                                           op=MPI.MAX)
        if self.monolithic and pc.getType() in ("lu", "cholesky"):
            self.factor_cost = mumps_factor_cost(pc.getFactorMatrix(), self.A,
                                                 self.solve_to_factor_flop_rate,
                                                 symmetric=pc.getType() == "cholesky")
        if self.reuse:
            # The factorization (AMG hierarchy) stays while update_operator() changes the
            # operator; the splits' own PCs would otherwise rebuild on the changed blocks.
            pc.setReusePreconditioner(True)
            if not self.monolithic:
                for sub in pc.getFieldSplitSubKSP():
                    sub.getPC().setReusePreconditioner(True)
        if self.warm_start and self.method != "mumps":
            ksp.setInitialGuessNonzero(True)
        self._max_iterations = ksp.getTolerances()[3]  # the method's own limit
        self._rtol = ksp.getTolerances()[0]
        self.ksp = ksp
        self.factorizations += 1
        self.solves_since_setup = 0
        self._rebuild_next = False
        self._first_iterations = None
        self._cycle_costs = []

    def _attach_columns(self, pc: PETSc.PC) -> None:
        """The velocity split's PC as the column multigrid cycle
        (:mod:`fullmodel.solvers.column_multigrid`), on the rows' node coordinates."""
        if self._columns is None:
            n_owned = self.V.dofmap.index_map.size_local
            coordinates = self.V.tabulate_dof_coordinates()[:n_owned]
            if self.periodic is not None:
                coordinates = coordinates[self.periodic[0].kept_nodes]
            self._columns = ColumnMultigrid(coordinates, self.comm,
                                           bs=self.V.dofmap.index_map_bs,
                                           **self.column_options,
                                           prefix=f"{self.prefix}columns_coarse_")
        # velocity_matrix "blocked": the cycle's finest products with the BAIJ copy (the
        # split's own operator is the preconditioning matrix's AIJ block).
        self._columns.fine_product = self._blocked.matrix if self._blocked is not None \
            else None
        pc.setType(PETSc.PC.Type.PYTHON)
        pc.setPythonContext(self._columns)

    def update_operator(self, rebuild: bool | str = False) -> float:
        """The operator for the current mesh and coefficients; returns the seconds taken.

        ``"factored"`` (and the Krylov methods with ``reuse_preconditioner``): the matrix
        is reassembled in place and the preconditioner of an earlier operator kept,
        unless ``rebuild`` is set, none exists yet, or the rebuild rule asks for it after
        the last solve (see ``rebuild_rule``); then it is rebuilt.  The
        other methods rebuild everything (:meth:`assemble_operator`).  A string
        ``rebuild`` is the caller's reason, counted in ``rebuild_reasons``.
        """
        if not self.reuse or self.ksp is None or rebuild or self._rebuild_next:
            if self.reuse and self.ksp is not None:
                reason = rebuild if isinstance(rebuild, str) else (
                    "requested" if rebuild else self._rebuild_next)
                self.rebuild_reasons[reason] += 1
            return self.assemble_operator()
        t0 = time.perf_counter()
        PETSc.garbage_cleanup(self.comm)  # what Python dropped since the last step
        if self.periodic is not None and self.monolithic:
            self._assemble_reduced_monolithic(refill=True)  # the factorized A, refilled
        elif self.periodic is not None:
            old_A, old_P = self.A, self.P
            old_blocks = getattr(self, "_pc_blocks", None)
            self._assemble_reduced()  # new reduced matrices; keep the preconditioning blocks
            self.P.destroy()
            self.P, self._pc_blocks = old_P, old_blocks
            self.ksp.setOperators(self.A, self.P)
            old_A.destroy()
        elif self.monolithic:
            self._assemble_operator("block", self.A)
        else:
            self._assemble_operator("nest", self.A)
            if self._blocked is not None:
                self._blocked.refill()
        t1 = time.perf_counter()
        self.timings = {"assemble": t1 - t0, "setup": 0.0}
        self.setup_time = t1 - t0
        self._setup_pending = self.setup_time
        return self.setup_time

    # -- solve ------------------------------------------------------------------------------
    def _assemble_rhs(self) -> PETSc.Vec:
        if self.monolithic and self.periodic is None:
            if self._b is None:
                self._b = fem_petsc.create_vector_block(self.L)
            with self._b.localForm() as b_local:
                b_local.set(0.0)
            fem_petsc.assemble_vector_block(self._b, self.L, self.a, bcs=self.bcs)
            return self._b
        if self._b is None:
            self._b = fem_petsc.create_vector_nest(self.L)
        for b_sub in self._b.getNestSubVecs():
            with b_sub.localForm() as b_local:
                b_local.set(0.0)
        fem_petsc.assemble_vector_nest(self._b, self.L)
        fem_petsc.apply_lifting_nest(self._b, self.a, bcs=self.bcs)
        for b_sub in self._b.getNestSubVecs():
            b_sub.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        bcs0 = fem.bcs_by_block(fem.extract_function_spaces(self.L), self.bcs)
        fem_petsc.set_bc_nest(self._b, bcs0)
        return self._b

    def solve(self, u: fem.Function, p: fem.Function,
              increment: tuple[np.ndarray, np.ndarray] | None = None,
              directions: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
              ) -> SolveRecord:
        """Solve for the current right-hand side; write the solution into ``u`` and ``p``.

        Returns the :class:`SolveRecord`; raises :class:`SolverError` if the
        solve did not converge.  The current values of ``u`` and ``p`` are the
        initial guess only if ``ksp_initial_guess_nonzero`` is set.  ``increment``
        (``warm_start``, when ``u`` and ``p`` hold the last solution): a predicted change
        of the solution, (du, dp) at this rank's owned dofs, added to the initial guess
        after the step tolerance is set from the last solution
        (:mod:`fullmodel.solvers.predictor`).  ``directions`` instead: changes
        (du, dp) whose combination is added to the guess, the one that minimizes the
        true residual ‖b - A x0‖ on this operator (one product with A per direction;
        :meth:`_project_guess`); with both, the projection starts from the guess with the
        increment (one more product).  A solve on a kept
        preconditioner of an earlier operator that does not converge (``"factored"``:
        within ``STALE_MAX_ITERATIONS``) is made again on a preconditioner rebuilt for
        this operator (counted in ``rebuild_reasons["stale"]``; the record sums both).
        """
        if self.ksp is None:
            self.assemble_operator()
        stale = self.reuse and self.solves_since_setup > 0
        cap = STALE_MAX_ITERATIONS if stale and self.method == "factored" else None
        self._rtol_now = None  # set from this solve's initial guess, kept for a retry
        self._warm_from_solution = (self._solution is not None and self._solution[0] is u
                                    and self._solution[1] is p)
        self._increment = increment if self._warm_from_solution else None
        self._directions = list(directions or ()) if self._warm_from_solution else []
        self.guess_residual_reduction = None
        record = self._solve_once(u, p, max_iterations=cap)
        if stale and not record.converged:
            log.warning("%s on the preconditioner of an operator %d solve(s) old; rebuilding "
                        "it for this operator and solving again from there",
                        record.summary(), self.solves_since_setup)
            self.update_operator(rebuild="stale")
            retry = self._solve_once(u, p)  # the stopped iterate is the initial guess
            record = dataclasses.replace(
                retry, iterations=record.iterations + retry.iterations,
                setup_time=record.setup_time + retry.setup_time,
                solve_time=record.solve_time + retry.solve_time,
                info={**retry.info, "stale_attempt": record.summary()})
        self._solution = (u, p) if record.converged and self.warm_start else None
        return self._checked(record)

    def solve_detached(self, u: fem.Function, p: fem.Function,
                       rtol: float | None = None) -> SolveRecord:
        """A solve outside the time loop's sequence of warm solves (the inlet modes'
        responses, :mod:`fullmodel.inlet_response`): for the current right-hand side, from
        the values of ``u`` and ``p`` (with ``warm_start``; else from zero), to the solver's
        rtol or the larger ``rtol``, on the current preconditioner.  The next
        :meth:`solve`'s warm start, step tolerance and set-up time, and the rebuild rule's
        record of solves, are left as they were.  Returns the checked record; raises
        :class:`SolverError` if it did not converge."""
        if self.ksp is None:
            self.assemble_operator()
        saved = self._solution, self._setup_pending
        self._solution, self._setup_pending = None, 0.0
        self._rtol_now = None if rtol is None or self.method == "mumps" else max(
            float(rtol), self._rtol)
        self._warm_from_solution = False
        self._increment, self._directions = None, []
        try:
            record = self._solve_once(u, p)
        finally:  # (solve() sets its own _rtol_now)
            self._solution, self._setup_pending = saved
        return check(self.ksp, record)

    def _set_tolerance(self, b: PETSc.Vec, x: PETSc.Vec) -> PETSc.Vec | None:
        """This solve's relative tolerance (against ‖b‖): rtol, or with ``step_rtol`` and
        the last solve's solution as the initial guess x0 (the same u and p it was written
        into), max(rtol, step_rtol ‖b - A x0‖/‖b‖).
        In a time step ‖b - A x0‖ is the flow's change over the step, and its time
        discretization error a fraction Δt·rate of that change; a fraction step_rtol of
        it keeps the solver's error below that, in the linear regime (small changes) as
        in the nonlinear one.  Computed once per solve: a retry keeps it.  Returns the
        residual b - A x0 when it computed it (the caller destroys it), else None."""
        residual = None
        if self._rtol_now is None:
            rtol = self._rtol
            if self.step_rtol > 0 and self._warm_from_solution and \
                    self.ksp.getInitialGuessNonzero():
                residual = self._residual(b, x)
                b_norm = b.norm()
                if b_norm > 0:
                    rtol = max(rtol, self.step_rtol * residual.norm() / b_norm)
            self._rtol_now = rtol
        self.ksp.setTolerances(rtol=self._rtol_now)
        return residual

    def _residual(self, b: PETSc.Vec, x: PETSc.Vec) -> PETSc.Vec:
        """b - A x with the KSP's operator (a new vector)."""
        r = b.duplicate()
        self.ksp.getOperators()[0].mult(x, r)
        r.aypx(-1.0, b)
        return r

    @property
    def owned_sizes(self) -> tuple[int, int]:
        """(velocity, pressure) values this rank owns: the sizes of a ``solve`` increment."""
        return self._n_u_local, self._n_p_local

    def _add_owned(self, x: PETSc.Vec, du: np.ndarray, dp: np.ndarray) -> None:
        """x += (du, dp), owned values of u and p, in the KSP's layout of ``x``."""
        if du.shape != (self._n_u_local,) or dp.shape != (self._n_p_local,):
            raise ValueError(f"increment of shapes {du.shape}, {dp.shape}; this rank owns "
                             f"({self._n_u_local},), ({self._n_p_local},)")
        if self.periodic is not None:  # restricted to the reduced dofs, as the guess is
            du, dp = (m.restrict_values(v) for m, v in zip(self.periodic, (du, dp),
                                                           strict=True))
        if self.monolithic:
            n_u = du.size
            x.array[:n_u] += du
            x.array[n_u:] += dp
        else:
            sub_u, sub_p = x.getNestSubVecs()
            sub_u.array[:] += du
            sub_p.array[:] += dp
            x.stateIncrease()

    def _add_prediction(self, b: PETSc.Vec, x: PETSc.Vec,
                        residual: PETSc.Vec | None) -> None:
        """Add this solve's ``increment``, or its ``directions``' projection, to the
        initial guess ``x`` (once: a retry starts where the first attempt stopped).
        ``residual``: b - A x if the tolerance computed it (destroyed here)."""
        increment, self._increment = self._increment, None
        directions, self._directions = self._directions, []
        try:
            if not self.ksp.getInitialGuessNonzero():
                return
            if increment is not None:
                self._add_owned(x, *increment)
                if directions and residual is not None:  # of the guess before it
                    residual.destroy()
                    residual = None
            if directions:
                if residual is None:
                    residual = self._residual(b, x)
                self._project_guess(x, residual, directions)
        finally:
            if residual is not None:
                residual.destroy()

    def _project_guess(self, x: PETSc.Vec, residual: PETSc.Vec,
                       directions: Sequence[tuple[np.ndarray, np.ndarray]]) -> None:
        """x += D c with c minimizing ‖r - A D c‖ (r = b - A x, the true residual that
        right-preconditioned GMRES reduces): the earlier solutions' best combination on
        this operator (Fischer 1998, CMAME 163, "Projection techniques for iterative
        solution of Ax = b with successive right-hand sides").  The columns A d are
        orthonormalized by classical Gram-Schmidt twice (CGS2: one reduction per pass),
        so nearly parallel directions (the changes of a smooth flow) lose no accuracy;
        a column that adds less than 1e-10 of its norm is dropped.  Works on this rank's
        values of the KSP's vectors; sets ``guess_residual_reduction``."""
        A = self.ksp.getOperators()[0]
        comm = self.comm

        def dots(rows, v):
            return comm.allreduce(rows @ v, op=MPI.SUM) if len(rows) else np.zeros(0)

        r = _local_values(residual)
        r0_norm = math.sqrt(comm.allreduce(float(r @ r)))
        if r0_norm == 0:
            self.guess_residual_reduction = 0.0
            return
        d_vec, w_vec = x.duplicate(), x.duplicate()
        basis, images = np.zeros((0, r.size)), np.zeros((0, r.size))  # D, A D orthonormal
        for du, dp in directions:
            d_vec.zeroEntries()
            self._add_owned(d_vec, du, dp)
            A.mult(d_vec, w_vec)
            d, w = _local_values(d_vec), _local_values(w_vec)
            w_norm = math.sqrt(comm.allreduce(float(w @ w)))
            for _ in range(2):
                c = dots(images, w)
                w -= c @ images
                d -= c @ basis
            kept = math.sqrt(comm.allreduce(float(w @ w)))
            if w_norm > 0 and kept > 1e-10 * w_norm:
                basis = np.vstack([basis, d / kept])
                images = np.vstack([images, w / kept])
        d_vec.destroy()
        w_vec.destroy()
        c = dots(images, r)
        _add_local_values(x, c @ basis)
        r = r - c @ images
        self.guess_residual_reduction = math.sqrt(comm.allreduce(float(r @ r))) / r0_norm

    def _guess_and_solve(self, b: PETSc.Vec, x: PETSc.Vec) -> float:
        """Set the tolerance, complete the guess ``x`` and solve; the seconds of all three
        (the guess's share, the step tolerance's residual and the projection's operator
        products, also in ``_guess_time``)."""
        t0 = time.perf_counter()
        self._add_prediction(b, x, self._set_tolerance(b, x))
        self._guess_time = time.perf_counter() - t0
        self.ksp.solve(b, x)
        return time.perf_counter() - t0

    def _solve_once(self, u: fem.Function, p: fem.Function,
                    max_iterations: int | None = None) -> SolveRecord:
        """One Krylov (or direct) solve for the current right-hand side, unchecked;
        ``max_iterations`` caps it below the method's own limit."""
        limit = self._max_iterations
        self.ksp.setTolerances(max_it=limit if max_iterations is None
                               else min(limit, max_iterations))
        b = self._assemble_rhs()
        if self.periodic is not None:
            return self._solve_reduced(b, u, p)
        if self.monolithic:
            x = self.A.createVecRight() if self._x is None else self._x
            self._x = x
            if self.ksp.getInitialGuessNonzero():
                x.array[: self._n_u_local] = u.x.array[: self._n_u_local]
                x.array[self._n_u_local :] = p.x.array[: self._n_p_local]
        else:
            x = PETSc.Vec().createNest([u.vector, p.vector], comm=self.comm)
        solve_time = self._guess_and_solve(b, x)
        if self.monolithic:
            u.x.array[: self._n_u_local] = x.array_r[: self._n_u_local]
            p.x.array[: self._n_p_local] = x.array_r[self._n_u_local :]
        u.x.scatter_forward()
        p.x.scatter_forward()
        record = self._record(b, x, solve_time)
        if not self.monolithic:
            x.destroy()
        return record

    def _checked(self, record: SolveRecord) -> SolveRecord:
        self.solves_since_setup += 1
        if self._first_iterations is None:
            self._first_iterations = record.iterations
        if not record.converged:
            self._rebuild_next = "diverged"
        elif self.reuse and self.monolithic and self.rebuild_rule != "iterations":
            if self.rebuild_rule == "amortized":
                # Counted: the iterations, and the factorization's priced flops once.
                cost = float(record.iterations)
                if not self._cycle_costs and self.factor_cost is not None:
                    cost += self.factor_cost.in_iterations
            else:
                # The slowest rank's seconds, so that every rank takes the same decision.
                cost = self.comm.allreduce(record.setup_time + record.solve_time,
                                           op=MPI.MAX)
            self._cycle_costs.append(cost)
            if record.iterations > AMORTIZED_MAX_ITERATIONS:
                self._rebuild_next = "iterations"
            elif amortized_rebuild_due(self._cycle_costs, self.amortized_window):
                self._rebuild_next = "amortized"
        else:
            limit = self.rebuild_iterations
            if not self.monolithic:
                limit = max(limit, int(1.2 * self._first_iterations))
            if record.iterations > limit:
                self._rebuild_next = "iterations"
        return check(self.ksp, record)

    def _solve_reduced(self, b: PETSc.Vec, u: fem.Function, p: fem.Function) -> SolveRecord:
        """Fold b, solve the reduced system, expand into u and p (periodic sides)."""
        maps = self.periodic
        folded = [m.fold(part, m.create_vector())
                  for m, part in zip(maps, b.getNestSubVecs(), strict=True)]
        warm = self.ksp.getInitialGuessNonzero()
        guess = [m.create_vector() for m in maps]
        if warm:
            for m, f, g in zip(maps, (u, p), guess, strict=True):
                m.restrict(f.vector, g)
        if self.monolithic:
            b_hat, x_hat = self.A.createVecLeft(), self.A.createVecRight()
            n_u = folded[0].getLocalSize()
            b_hat.array[:n_u] = folded[0].array_r
            b_hat.array[n_u:] = folded[1].array_r
            x_hat.array[:n_u] = guess[0].array_r
            x_hat.array[n_u:] = guess[1].array_r
            for g in guess:
                g.destroy()
        else:
            b_hat = PETSc.Vec().createNest(folded, comm=self.comm)
            x_hat = PETSc.Vec().createNest(guess, comm=self.comm)
        solve_time = self._guess_and_solve(b_hat, x_hat)
        if self.monolithic:
            n_u = folded[0].getLocalSize()
            folded[0].array[:] = x_hat.array_r[:n_u]  # the folded vectors take the solution
            folded[1].array[:] = x_hat.array_r[n_u:]
            solution = folded
        else:
            solution = x_hat.getNestSubVecs()
        maps[0].expand(solution[0], u)
        maps[1].expand(solution[1], p)
        record = self._record(b_hat, x_hat, solve_time)
        for vec in (b_hat, x_hat, *folded):
            vec.destroy()
        return record

    def _record(self, b: PETSc.Vec, x: PETSc.Vec, solve_time: float) -> SolveRecord:
        true_residual = self._true_residual(b, x)
        b_norm = b.norm()
        residual = None if self.method != "mumps" else true_residual
        record = record_from_ksp(
            self.ksp,
            f"stokes-{self.method}",
            setup_time=self._setup_pending,
            solve_time=solve_time,
            dofs=self.dofs,
            residual_norm=residual,
            info={
                "ksp_type": self.ksp.getType(),
                "pc_type": self.ksp.getPC().getType(),
                "true_residual_norm": true_residual,
                "rhs_norm": b_norm,
                "true_relative_residual": true_residual / b_norm if b_norm > 0 else 0.0,
                "preconditioner_age": self.solves_since_setup,
                "guess_residual_reduction": self.guess_residual_reduction,
                "guess_seconds": self._guess_time,
            },
        )
        self._setup_pending = 0.0
        if self.method == "mumps" and record.converged and not (
            record.info["true_relative_residual"] <= self.direct_residual_tol
        ):
            record = dataclasses.replace(
                record, converged=False, reason=TRUE_RESIDUAL_TOO_LARGE,
                reason_name="TRUE_RESIDUAL_TOO_LARGE",
                rtol=self.direct_residual_tol,
            )
        return record

    def _true_residual(self, b: PETSc.Vec, x: PETSc.Vec) -> float:
        r = self._residual(b, x)
        norm = r.norm()
        r.destroy()
        return float(norm)

    @property
    def krylov_operator(self) -> PETSc.Mat | None:
        """The Krylov solve's operator: ``A``, or with ``velocity_matrix = "blocked"`` the
        nest of its blocks with the velocity block's BAIJ copy (the same values)."""
        return self._krylov_A if self._krylov_A is not None else self.A

    def matvec_time(self, repeats: int = 10) -> float:
        """Seconds of one product with the Krylov solve's operator (the cost unit of a
        solve; :attr:`krylov_operator`)."""
        return product_seconds(self.krylov_operator, self.comm, repeats)

    def destroy(self) -> None:
        """Free every PETSc object of the solver now (collective).  Python's collection
        does not reliably free them: petsc4py 3.18 queues objects on a communicator other
        than COMM_SELF for ``garbage_cleanup`` on that communicator (a dropped
        simulation left 12–94 MB behind, the refill's matrix among them: see
        :meth:`fullmodel.simulation.Simulation.close`)."""
        self._destroy()
        if self._blocked is not None:
            self._blocked.destroy()
            self._blocked = None
        if self._refill is not None:
            self._refill.destroy()
            self._refill = None
        if self._full is not None:
            for obj in [self._full["P"], self._full["nest"], self._full["aij"],
                        *[b for row in (self._full["blocks"] or []) for b in row]]:
                if obj is not None:
                    obj.destroy()
            self._full = None

    def _destroy(self) -> None:
        if self.ksp is not None:
            self.ksp.destroy()
            self.ksp = None
        if self._krylov_A is not None:
            self._krylov_A.destroy()  # the nest only: its blocks are A's and the copy's
            self._krylov_A = None
        kept = self._refill.matrix if self._refill is not None else None
        if self.P is not None and self.P is not self.A and self.P is not kept:
            self.P.destroy()
        if self.A is not None and self.A is not kept:
            self.A.destroy()
        self.A = self.P = None
        self._b = self._x = None
