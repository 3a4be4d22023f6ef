"""Parameters of the full (layer-resolved) model, ``../shared/MODEL.md``.

Units are the paper's: lengths and times scaled so that the order-parameter
equation ∂t ρ + v·∇ρ = ∇²ρ + ρ(1-ρ)(ρ-δ) has unit diffusivity and unit rate;
density ρ0 = 1.  The records are parts of a run's case (``fullmodel.case.Case``, which adds
the mesh, inlet, time and output); every output file carries ``Case.flat()`` as attributes.
"""

from __future__ import annotations

import dataclasses

from common.records import ConfigError, Record, param

CLOSURES = ("paper", "traction_free")


# "amortized": the flop rate of one application of the factors (forward and backward
# substitution, memory-bound) relative to that of the factorization (dense BLAS-3
# fronts).  Measured 0.054 and 0.057 on 2 ranks of this project's machines, 2.25e5 DOFs,
# the nonlinear stage: a factorization of 5.3e11-5.6e11 flops in 22 s, an iteration on
# its 3.4e8 factor entries in 0.52-0.54 s, so a factorization costs about 42 iterations
# (benchmarks/results/fullmodel_step_cost_nonlinear_counted.json, "factor_cost_model").
# The rule's optimum is flat: a factor of 2 off moves the rebuild period by sqrt(2) and
# the mean cost by a few per cent.
SOLVE_TO_FACTOR_FLOP_RATE = 0.055
# ... and MUMPS's LDL^T factorization (solver.stokes_factorization = "ldlt") runs at this
# fraction of LU's flop rate, while a substitution on its factors runs at LU's: measured
# 0.64 (report's full chute, 1.5e5 DOFs: 6.5e10 flops in 4.02 s against LU's 1.24e11 in
# 4.88 s), 0.62 and 0.68 (a grown-stripe state, 8e4 DOFs, two runs) and 0.63 (the
# default chute, 1.3e9 flops), 2 ranks (benchmarks/results/fullmodel_step_cost_ldlt*.json);
# priced at LU's rate, the rule refactorized 5 times in 24 steps of the grown stripes
# against LU's 2 (..._ldlt_nonlinear_lu_rate.json), at this one 3.
LDLT_FACTOR_FLOP_RATE = 0.65
# "amortized": the share of a cycle's last solves whose mean cost is compared with the
# cycle's mean (fullmodel.solvers.stokes_solver.amortized_rebuild_due).  On costs that
# fluctuate around a constant (1, 1, 2 or 3 iterations at random, a factorization priced
# 42; 20 draws) 0.25 rebuilt after 112-810 solves or not within 1000, the last solve
# alone (0) after 29-52; on costs that grow linearly with age its cycles cost at most
# 0.3 % more per solve than the last solve's rule (tests/test_fullmodel_step_solvers.py).
# Warm solves from a projected guess (stokes_predictor "projection", 1-3 iterations) made
# the last solve's rule refactorize 4 times in the report's full chute run, to no gain.
AMORTIZED_WINDOW_FRACTION = 0.25
# Solver.newton_step_rtol, and Solver.step_rtol from 2026-12-17 to 2026-12-18: a warm
# Stokes solve stops at this fraction of the flow's change over the step (see the
# parameter).  On the report's full chute (t = 0-160, 2 ranks;
# benchmarks/results/solver_tolerance.json): GMRES 3.8 -> 2.1 iterations per step, 6 -> 3
# factorizations, 184-196 -> 159-176 s; the end state moves by 1.7e-5 of the modulation
# and the chute's numbers by <= 1.3e-5, against the time step's own error (all limits
# halved): 1.5e-2 of the modulation, -1.0 % in the far-end rms, -0.5 % in the rate.
# Solver.newton_step_rtol takes the same fraction for ρ's Newton: 4.5 -> 3.4 chord
# iterations per step on that chute, the end state 1.5e-4 of the modulation from the run
# at rtol, against the time step's 1.45e-2 (solver_tolerance_newton_predictor.json).
STEP_RTOL = 1e-4
# Solver.step_rtol since 2026-12-18: ten times STEP_RTOL.  Alone (every Newton solve to
# rtol; solver_tolerance.json, step_rtol1e-3) it moves the report chute's end state by
# 1.7e-4 of the modulation (1.7e-5 at 1e-4) and its rate by 6.4e-5: 85 times less than
# the time step's own error.  With the defaults (solver_tolerance_step_rtol1e-3.json,
# the reference every solve to rtol): 1.95 -> 1.39 GMRES iterations per step on the kept
# factors, 93.0 -> 78.0 s; the end state 1.39e-4 -> 1.16e-4 of the modulation from the
# reference (Newton's step tolerance dominates), the far-end rms -2.1e-4 -> -1.8e-4.
STOKES_STEP_RTOL = 1e-3
# Every step's solves to their own rtol (no step tolerances, as before 2026-12-17): the
# setting of a test or study that compares runs at solver tolerance.
SOLVE_TO_RTOL = {"step_rtol": 0.0, "newton_step_rtol": 0.0}
# The time loop's solves before 2026-12-17: each to its rtol, from the last step's state.
SOLVES_BEFORE_STEP_TOLERANCES = SOLVE_TO_RTOL | {"stokes_predictor": "none"}

@dataclasses.dataclass(frozen=True)
class Physics(Record):
    G: float = param(1.0, "downhill gravity g sin φ", units="length/time²", range=(0.0, None))
    Gn: float = param(0.0, "normal gravity g cos φ in the static stress; 0 is the paper's "
                      "closure (surface-slope terms dropped)", units="length/time²",
                      range=(0.0, None))
    eta: float = param(1.0, "viscosity η of the fluidized part", units="stress·time",
                       range=(0.0, None), open_low=True)
    alpha_x: float = param(0.0, "αx: response of σxx to fluidization", units="stress")
    alpha_y: float = param(0.0, "αy: response of σyy to fluidization (the paper's αy is "
                           "this model's αy - αz)", units="stress")
    alpha_z: float = param(0.0, "αz: response of σzz to fluidization", units="stress")
    delta0: float = param(1.5, "control parameter δ0 of a flat layer", range=(0.0, 2.0))
    beta: float = param(0.0, "slope coupling β in δ = δ0 - β ∂x h", range=(0.0, None))
    closure: str = param("paper", "free-surface closure: 'paper' (only the viscous traction "
                         "vanishes; driving is the body force -∇·((1-ρ)S)) or 'traction_free' "
                         "(the whole dynamic traction vanishes)", choices=CLOSURES)

    def validate(self) -> None:
        if self.delta0 >= 2.0:
            raise ConfigError("delta0 must be < 2 (the quadratic coefficient 8(2-δ)/3π changes "
                              "sign)")


@dataclasses.dataclass(frozen=True)
class Solver(Record):
    """How each step's linear and nonlinear problems are solved.

    Today's (2026-12) configuration, kept as the baseline of
    ``benchmarks/fullmodel_step_cost.py``: ``stokes = "iterative"``, ``warm_start = false``,
    ``reuse_preconditioner = false``, ``newton_jacobian = "every"`` (see
    :data:`BASELINE_SOLVER`).
    """

    stokes: str = param("factored", "Stokes solver: 'factored' (GMRES preconditioned by a "
                        "MUMPS factorization kept across steps and rebuilt by the rules "
                        "below), 'iterative' (GMRES + block AMG preconditioner, for meshes "
                        "whose factorization does not fit) or 'direct' (a fresh MUMPS "
                        "factorization every step)", choices=("factored", "iterative", "direct"))
    rtol: float = param(1e-10, "relative tolerance of the Stokes Krylov solve (true residual "
                        "against the right-hand side)", range=(1e-16, 1e-2))
    step_rtol: float = param(STOKES_STEP_RTOL, "with warm_start: a step's Stokes solve may "
                             "also stop once its residual is this fraction of its initial "
                             "residual, the flow's change since the last step (the time "
                             "step's error is a fraction Δt·rate of that change; never "
                             "below rtol·‖b‖); 1e-4 from 2026-12-17 to 2026-12-18; 0 = "
                             "rtol alone, as before", range=(0.0, 0.1))
    stokes_velocity_amg: str = param("components", "'iterative': the velocity block's AMG: "
                                     "'components' (a scalar BoomerAMG V-cycle on each "
                                     "velocity component's diagonal block: a third of the "
                                     "cost per V-cycle, 2.2x faster solves at 5.9e5 DOFs) or "
                                     "'nodal' (one systems-AMG V-cycle on the whole block; "
                                     "the default before 2026-12-17) or 'columns' (exact "
                                     "column solves, horizontal coarsening and a "
                                     "depth-integrated coarse space; opt-in since "
                                     "2026-12-18: a quarter fewer iterations, 30-45 % fewer "
                                     "SpMV-equivalents from zero, README; with flat cells "
                                     "together with mesh.partition = 'columns')",
                                     choices=("components", "nodal", "columns"))
    stokes_column_pre_smoothing: str = param(
        "multiplicative", "'columns': the finest level's smoothing before the coarse "
        "correction: 'multiplicative' (the correction of the smoothed residual) or "
        "'additive' (of the residual itself: one product with the fine operator less a "
        "cycle, 2-3 more iterations; from zero 13-16 % fewer flops, in the time loop no "
        "gain; README)", choices=("multiplicative", "additive"))
    stokes_velocity_matrix: str = param(
        "aij", "'iterative': the velocity block in the Krylov solve's products: 'aij' (the "
        "assembled matrix) or 'blocked' (a BAIJ copy with 3 × 3 blocks refilled from it "
        "after every assembly, since 2026-12-18: its product 1.5-1.7x faster, the column "
        "multigrid's solve from zero 1.3x, no gain in the time loop's warm solves; about 1 "
        "kB more per DOF; not with periodic sides or ends; README)", choices=("aij", "blocked"))
    stokes_block_preconditioner: str = param("upper", "'iterative': GMRES's block "
                                             "preconditioner: 'upper' (block upper-"
                                             "triangular, since the night of 2026-12-17) or "
                                             "'diagonal' (block-diagonal: what 'upper' "
                                             "amounted to before, as PETSc took its "
                                             "off-diagonal block from the preconditioning "
                                             "matrix, which has none; 1.6-1.9x the "
                                             "iterations)", choices=("upper", "diagonal"))
    stokes_krylov: str = param("fgmres", "'factored', 'iterative': the Krylov method: "
                               "'fgmres' (flexible GMRES: it keeps the preconditioned "
                               "vectors and builds the solution from them, since "
                               "2026-12-18) or 'gmres' (right-preconditioned GMRES, which "
                               "spends one more application of the preconditioner on "
                               "building the solution: a third of a warm solve on kept "
                               "factors); the same iterates to round-off",
                               choices=("fgmres", "gmres"))
    stokes_factorization: str = param("lu", "'factored', 'direct': MUMPS's factorization of "
                                      "the monolithic Stokes matrix: 'lu' or 'ldlt' (LDL^T "
                                      "of the symmetric indefinite matrix, MUMPS SYM = 2, "
                                      "with two-by-two pivots: about half the factor "
                                      "memory and flops of LU)", choices=("lu", "ldlt"))
    blr_tolerance: float = param(0.0, "'factored': MUMPS block low-rank compression of the "
                                 "factors with this dropping tolerance (ICNTL(35), "
                                 "CNTL(7)); the factors are only GMRES's preconditioner, "
                                 "so the tolerance of the solve is unchanged; 0 = exact "
                                 "factors", range=(0.0, 0.1))
    memory_fraction: float = param(0.9, "'factored', 'direct': the memory guard: a Stokes "
                                   "factorization may use at most this fraction of its "
                                   "rank's even share of the memory available on the node "
                                   "(or in the job's control group) when it starts; MUMPS "
                                   "refuses one that cannot fit (ICNTL(23); exact factors "
                                   "before allocating them), and the run stops with a "
                                   "checkpoint and a message instead of being killed; "
                                   "0 = no guard",
                                   range=(0.0, 1.0))
    memory_limit_mb: float = param(0.0, "the memory guard's limit per rank in MB, in place "
                                   "of memory_fraction (a batch job's memory per rank); "
                                   "0 = use memory_fraction", range=(0.0, None))
    blr_fallback: float = param(1e-4, "'factored': when the memory guard refuses exact "
                                "factors, use block low-rank factors with this tolerance "
                                "for the rest of the run (they only precondition GMRES: "
                                "the solve's tolerance is unchanged); 0 = stop instead",
                                range=(0.0, 0.1))
    warm_start: bool = param(True, "start the Stokes Krylov solve from the previous step's "
                             "(v, p) (same tolerance, fewer iterations)")
    stokes_predictor: str = param("linear", "with warm_start: the Stokes solve starts from "
                                  "the flow extrapolated linearly in time from the last "
                                  "two steps' ('linear', since the evening of 2026-12-17; "
                                  "the step tolerance stays relative to the change since "
                                  "the last step), from the last step's plus the "
                                  "combination of the last stokes_predictor_depth steps' "
                                  "changes that minimizes the residual ('projection': "
                                  "with stokes = 'iterative' and stokes_inlet_responses "
                                  "13 -> 10.7 GMRES iterations a step over the report's "
                                  "full chute run at step_rtol 1e-4), or from the last "
                                  "step's ('none')",
                                  choices=("linear", "projection", "none"))
    stokes_predictor_depth: int = param(3, "'projection': the number of last steps' flows "
                                        "whose changes the guess is projected on (one "
                                        "operator product per change; 4 until 2026-12-18: "
                                        "with stokes_inlet_responses 3 takes the same "
                                        "iterations)", range=(2, 20))
    stokes_inlet_responses: bool = param(False, "with stokes_predictor and a noisy inlet: "
                                         "the guess adds the exact change of the inlet "
                                         "forcing's part of the flow (each forcing mode's "
                                         "flow solved once per preconditioner set-up, "
                                         "fullmodel.inlet_response), so the noise's kinks "
                                         "in time cost no iterations; the history "
                                         "predicts the rest.  Opt-in: over the report's "
                                         "chute run (step_rtol 1e-4) it saved 1.5 % (kept "
                                         "factors) and 9 % (iterative) of the GMRES "
                                         "iterations, about what the responses cost once")
    reuse_preconditioner: bool = param(True, "'iterative': keep the AMG set-up of an "
                                       "earlier mesh across steps, rebuilt by the rules "
                                       "below ('factored' always keeps its factorization)")
    rebuild_rule: str = param("amortized", "'factored': when to refactorize: 'amortized' "
                              "(once the recent steps' Stokes cost reaches the mean per step since "
                              "the factorization, which keeps that mean near its least; "
                              "costs counted from Krylov iterations and MUMPS's flops, the "
                              "same decisions on every run), 'amortized_seconds' (the same "
                              "on measured seconds: decisions change from run to run) or "
                              "'iterations' (after a solve that needed more than "
                              "rebuild_iterations; the rule until 2026-12-16)",
                              choices=("amortized", "amortized_seconds", "iterations"))
    amortized_window: float = param(AMORTIZED_WINDOW_FRACTION, "rebuild_rule 'amortized' "
                                    "and 'amortized_seconds': the share of the last solves "
                                    "since the factorization whose mean cost is compared "
                                    "with the mean since then (0: the last solve alone, the "
                                    "rule until the night of 2026-12-17; a single dear "
                                    "solve then triggers a rebuild)", range=(0.0, 0.99))
    solve_to_factor_flop_rate: float = param(
        SOLVE_TO_FACTOR_FLOP_RATE, "rebuild_rule 'amortized': a substitution's flop rate "
        "relative to the factorization's, which prices a factorization in Krylov "
        "iterations (measured on 2 cores: benchmarks/fullmodel_step_cost.py)",
        range=(1e-4, 1.0))
    rebuild_iterations: int = param(5, "'factored' with rebuild_rule 'iterations': "
                                    "refactorize after a solve that needed more Krylov "
                                    "iterations than this ('iterative' with "
                                    "reuse_preconditioner: than this or 20 % more than the "
                                    "first solve after the set-up)", range=(1, 1000))
    rebuild_surface_change: float = param(1.0, "'factored': refactorize once the surface "
                                          "has moved by more than this fraction of h0 "
                                          "since the factorization (a safety net: the "
                                          "rebuild rule watches the solves themselves; 0.05 "
                                          "until 2026-12-16, which the fronts of grown "
                                          "stripes reach every 2-3 steps)",
                                          range=(0.0, None), open_low=True)
    operator_assembly: str = param("vectorized", "'factored', 'direct', and 'iterative' "
                                   "with walls (since 2026-12-17): how the "
                                   "Stokes operator is reassembled on the moved mesh: "
                                   "'vectorized' (numpy element matrices through PETSc's "
                                   "COO assembly, checked against dolfinx's at the first "
                                   "assembly; 4x faster on the report's full chute, "
                                   "2-4 kB more per Stokes DOF at the peak) or 'dolfinx'",
                                   choices=("vectorized", "dolfinx"))
    supg: bool = param(False, "order parameter: SUPG stabilization of the advection "
                       "(off by default: in the thin-layer regime the cell Péclet number "
                       "is small; the run's summary reports it as cell_peclet)")
    newton_rtol: float = param(1e-10, "relative residual tolerance of Newton solves",
                               range=(1e-16, 1e-2))
    newton_step_rtol: float = param(STEP_RTOL, "a time step's Newton solve of ρ may also "
                                    "stop once its residual is this fraction of its "
                                    "initial residual, that of ρⁿ (the rate of change of ρ "
                                    "over the step: the error left is this fraction of the "
                                    "step's change, far below the θ-step's own); 0 = "
                                    "newton_rtol alone, as before the evening of 2026-12-17",
                                    range=(0.0, 0.1))
    newton_max_it: int = param(50, "maximum Newton iterations", range=(1, 1000))
    newton_jacobian: str = param("reuse", "order-parameter Newton: 'reuse' (the factorized "
                                 "Jacobian of an earlier iteration or step is kept while "
                                 "the iteration converges fast: a chord method) or 'every' "
                                 "(a fresh Jacobian and factorization every iteration)",
                                 choices=("reuse", "every"))
    newton_reuse_iterations: int = param(6, "'reuse': a fresh Jacobian for the next step "
                                         "after a solve that needed more iterations than "
                                         "this", range=(1, 1000))


# The configuration before the reused factorizations (2026-12; the step-cost benchmark's
# baseline), selectable in a case file with these keys (dolfinx's assembly of the
# operator: the vectorized refill came on 2026-12-17; the systems AMG of the velocity
# block: the component AMG came later that day; GMRES's block-diagonal preconditioner in
# effect: the upper-triangular one came on the night of 2026-12-17; GMRES, not the
# flexible GMRES of 2026-12-18).
BASELINE_SOLVER = {"stokes": "iterative", "warm_start": False, "reuse_preconditioner": False,
                   "newton_jacobian": "every", "operator_assembly": "dolfinx",
                   **SOLVES_BEFORE_STEP_TOLERANCES, "stokes_velocity_amg": "nodal",
                   "stokes_block_preconditioner": "diagonal", "stokes_krylov": "gmres"}
# The reused factorization's rules before 2026-12-16 (refactorized every 2-3 steps once
# the stripes had grown; benchmarks/results/saturation/report_point_dx1.5/README.md).
FACTORED_BEFORE_AMORTIZED = {"stokes": "factored", "rebuild_rule": "iterations",
                             "rebuild_iterations": 5, "rebuild_surface_change": 0.05,
                             **SOLVES_BEFORE_STEP_TOLERANCES}
