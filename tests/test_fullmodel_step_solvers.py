"""The time step's reused factorizations (``solver.stokes = "factored"``, the chord Newton)
give the answers of fresh ones, on 1 to 4 ranks, with walls and with periodic sides."""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from common.memory import resident_mb
from fullmodel.case import Case
from fullmodel.inlet_response import InletResponses
from fullmodel.params import (
    BASELINE_SOLVER,
    FACTORED_BEFORE_AMORTIZED,
    SOLVE_TO_RTOL,
    STEP_RTOL,
    STOKES_STEP_RTOL,
)
from fullmodel.simulation import Simulation
from fullmodel.solvers.stokes_solver import (
    AMORTIZED_MAX_ITERATIONS,
    StokesSolver,
    amortized_rebuild_due,
    mumps_factor_cost,
)

FRESH = BASELINE_SOLVER | {"stokes": "direct"}  # a fresh factorization everywhere


def _case(solver, sides="walls", **tables):
    base = {"mesh": {"Lx": 16.0, "Ly": 8.0, "nx": 6, "ny": 3, "nz": 3, "sides": sides},
            "inlet": {"J0": 2.0, "eps": 0.05, "seed": 3, "column_cells": 48},
            "initial": {"amplitude": 0.05, "mode_y": 2},  # even: periodic sides too
            "time": {"t_end": 3.0, "dt_initial": 0.2},
            "solver": solver}
    for name, table in tables.items():
        base[name] = base.get(name, {}) | table
    return Case.from_dict(base)


def _agree(a: Simulation, b: Simulation, tol=1e-8):
    assert a.step_count == b.step_count
    assert np.max(np.abs(a.surface.h - b.surface.h)) < tol * a.h0
    assert np.max(np.abs(a.rho_by_key()[1] - b.rho_by_key()[1])) < tol


@pytest.mark.parametrize("sides", ["walls", "periodic"])
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_reused_factorizations_reproduce_fresh_ones(sides):
    fresh = Simulation(_case(FRESH, sides), comm=MPI.COMM_SELF)
    fresh.run()
    # the defaults (factored, chord Newton) at the fresh solves' tolerances: the step
    # tolerances stop a warm solve earlier by design (tests/test_stokes_solver.py,
    # tests/test_fullmodel_order_parameter.py)
    new = Simulation(_case(SOLVE_TO_RTOL, sides), comm=MPI.COMM_SELF)
    new.run()
    _agree(new, fresh)
    # ... and with it: 6.3e-7 h0 from the fresh solves (walls; 1.2e-7 with the Stokes step
    # tolerance of before 2026-12-18, 1e-4), by design; the report's chute moves by 1.2e-4
    # of its modulation (benchmarks/results/solver_tolerance_step_rtol1e-3.json)
    default = Simulation(_case({}, sides), comm=MPI.COMM_SELF)
    default.run()
    assert default.case.solver.step_rtol == STOKES_STEP_RTOL > 0
    assert default.case.solver.newton_step_rtol == STEP_RTOL > 0
    _agree(default, fresh, tol=0.1 * STEP_RTOL)
    assert sum(r.stokes_iterations for r in default.records) < sum(
        r.stokes_iterations for r in new.records)
    steps = new.step_count
    # Far fewer Jacobians than Newton iterations; refactorized only when a step cost the
    # mean or the surface had moved, and before the iterations reached the cap.
    assert max(r.stokes_iterations for r in new.records) <= AMORTIZED_MAX_ITERATIONS
    assert new.newton.jacobians < sum(r.newton_iterations for r in new.records) / 2
    assert fresh.stokes.factorizations == steps
    reasons = new.stokes.rebuild_reasons
    assert set(reasons) <= {"amortized", "surface"}
    assert new.stokes.factorizations == 1 + sum(reasons.values()) < steps
    # The rules before: one factorization, the surface moved less than 5 % of h0.
    counted = Simulation(_case(FACTORED_BEFORE_AMORTIZED, sides), comm=MPI.COMM_SELF)
    counted.run()
    _agree(counted, fresh)
    assert counted.stokes.factorizations < steps / 2
    assert max(r.stokes_iterations for r in counted.records) <= 6


@pytest.mark.parametrize("sides", ["walls", "periodic"])
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_the_extrapolated_warm_start_gives_the_same_run_in_fewer_iterations(sides):
    """``stokes_predictor = "linear"`` starts each Stokes solve from the flow the last two
    steps extrapolate to, ``"projection"`` from the last step's plus the best combination
    of the last steps' changes: every solve from the third on is predicted, the run is the
    one without the prediction to solver tolerance, and GMRES (block AMG, every solve to
    rtol) needs fewer iterations."""
    runs = {}
    for predictor in ("none", "linear", "projection"):
        sim = Simulation(_case(SOLVE_TO_RTOL | {"stokes": "iterative",
                                                "stokes_predictor": predictor}, sides),
                         comm=MPI.COMM_SELF)
        sim.run()
        runs[predictor] = sim
    plain = runs["none"]
    assert plain.flow_predictor is None
    for predicted in (runs["linear"], runs["projection"]):
        _agree(predicted, plain)
        assert predicted.flow_predictor.predictions == predicted.step_count - 2
    iterations = {k: sum(r.stokes_iterations for r in sim.records[2:])
                  for k, sim in runs.items()}
    assert iterations["linear"] < iterations["none"], iterations
    assert iterations["projection"] < iterations["none"], iterations


@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_the_inlet_modes_flows_superpose_and_take_the_noise_kinks_out_of_the_guess():
    """``stokes_inlet_responses``: the flows R_k of the inlet forcing's modes superpose to
    the flow of the inlet's whole forcing at any time, as the flow's linearity in its data
    demands (an independent solve, ρ ≡ 1 inside: the inlet's data alone); with them the
    extrapolated guess of GMRES (block AMG, every solve to rtol) needs fewer iterations at
    the steps whose extrapolation spans a knot of the noise, and the run is the one
    without them to solver tolerance."""
    runs = {}
    for responses in (False, True):
        sim = Simulation(_case(SOLVE_TO_RTOL | {"stokes": "iterative",
                                                "stokes_predictor": "linear",
                                                "stokes_inlet_responses": responses}),
                         comm=MPI.COMM_SELF)
        sim.run()
        runs[responses] = sim
    plain, split = runs[False], runs[True]
    assert plain.inlet_responses is None and split.inlet_responses.computations >= 1
    _agree(split, plain)
    tau = split.case.inlet.correlation_time
    times = [0.0] + [r.t for r in split.records]
    kinked = [i for i in range(2, len(split.records))  # the solve at times[i]
              if np.floor(times[i - 2] / tau) != np.floor(times[i] / tau)]
    assert kinked
    its = {k: sum(sim.records[i].stokes_iterations for i in kinked)
           for k, sim in runs.items()}
    assert its[True] < its[False], its
    # Superposition at the end's time: the inlet's forcing alone (its data minus the
    # column's) against Σ a_k(t) R_k on this operator.
    inlet, stokes, rho = split.inlet, split.stokes, split.rho
    # at the solves' rtol (the time loop's are at RESPONSE_RTOL: they only make a guess)
    responses = InletResponses(inlet, rho, stokes, rtol=stokes._rtol).compute()
    n_u, n_p = stokes.owned_sizes
    rho_saved = rho.x.array.copy()
    u, p = fem.Function(split.V), fem.Function(split.Q)
    flows, eps0 = [], inlet.eps
    for eps in (eps0, 0.0):  # the noisy inlet's data alone, and the column's
        inlet.eps = eps
        inlet.set_time(split.t)
        rho.x.array[:] = 1.0
        rho.x.array[inlet._rho_dofs] = inlet.rho_in.x.array[inlet._rho_dofs]
        u.x.array[:] = 0.0
        p.x.array[:] = 0.0
        stokes.solve_detached(u, p)
        flows.append((u.x.array[:n_u].copy(), p.x.array[:n_p].copy()))
    rho.x.array[:] = rho_saved
    inlet.eps = eps0
    a = inlet.forcing_coefficients(split.t)
    assert a.shape == (inlet.forcing_modes,) and np.max(np.abs(a)) > 0
    for part in (0, 1):
        forced = sum(a_k * r[part] for a_k, r in zip(a, responses, strict=True))
        difference = flows[0][part] - flows[1][part]
        assert np.max(np.abs(difference)) > 1e-3 * np.max(np.abs(flows[1][part]))
        np.testing.assert_allclose(forced, difference, rtol=0,
                                   atol=1e-7 * np.max(np.abs(difference)))


@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_the_factorization_is_rebuilt_by_its_rules():
    # at the fresh solves' tolerances (no step tolerances), so that the answers agree to 1e-8
    moved = Simulation(_case(SOLVE_TO_RTOL | {"rebuild_surface_change": 1e-9}),
                       comm=MPI.COMM_SELF)
    moved.run(1.0)
    assert moved.stokes.factorizations == moved.step_count  # every step: the surface moved
    slow = Simulation(_case(SOLVE_TO_RTOL | {"rebuild_rule": "iterations",
                                             "rebuild_iterations": 1}), comm=MPI.COMM_SELF)
    slow.run(1.0)
    # A solve with the kept factorization needs 2+ iterations: the next one refactorizes.
    assert slow.stokes.factorizations >= 2
    for before, after in zip(slow.records[:-1], slow.records[1:], strict=True):
        if before.stokes_iterations > 1:
            assert after.stokes_setup_time > 0 and after.stokes_iterations == 1
    fresh = Simulation(_case(FRESH), comm=MPI.COMM_SELF)
    fresh.run(1.0)
    _agree(moved, fresh)
    _agree(slow, fresh)


def _cycle_means(first: float, step: float, growth: float, n: int) -> np.ndarray:
    """Mean cost per solve of cycles of 1..n solves: the factorization plus a solve, then
    solves that cost ``growth`` more per solve of the factors' age."""
    costs = np.array([first] + [step + growth * k for k in range(1, n)])
    return np.cumsum(costs) / np.arange(1, n + 1), costs


@pytest.mark.parametrize("first, step, growth", [(30.0, 6.0, 0.5), (30.0, 6.0, 3.0),
                                                 (10.0, 1.0, 0.01), (2.0, 1.0, 0.2)])
def test_amortized_rule_stops_near_the_least_mean_cost(first, step, growth):
    """On costs that grow linearly with the factors' age: the last solve's rule
    (window_fraction 0) stops one solve past the least mean cost, found by enumeration;
    the default's window of the last quarter of the cycle no earlier, at a mean cost at
    most 0.5 % of the least above the last solve's rule's (measured: 0-0.3 %)."""
    means, costs = _cycle_means(first, step, growth, 2000)
    best = int(np.argmin(means))  # cycle of best + 1 solves
    last_only = next(n for n in range(1, 2001) if amortized_rebuild_due(costs[:n], 0.0))
    assert last_only == best + 2
    chosen = next(n for n in range(1, 2001) if amortized_rebuild_due(costs[:n]))
    assert chosen >= best + 2
    assert means[chosen - 1] <= means[last_only - 1] + 5e-3 * means[best]
    # Constant costs after the first: each further solve lowers the mean, never due.
    assert not any(amortized_rebuild_due([first] + [step] * k) for k in range(1, 50)
                   if step < first)


def test_amortized_rule_is_not_triggered_by_a_single_dear_solve():
    """Costs that fluctuate around a constant (1-3 iterations, a factorization priced 42):
    no cycle is worth ending, since fresh factors would cost the same.  The last solve's
    rule rebuilds within 60 solves on each of 20 draws; the default's window of the last
    quarter not within 100 on any."""
    for seed in range(20):
        costs = [42.0] + list(np.random.default_rng(seed).choice([1.0, 1.0, 2.0, 3.0], 100))
        assert any(amortized_rebuild_due(costs[:n], 0.0) for n in range(2, 61))
        assert not any(amortized_rebuild_due(costs[:n]) for n in range(2, 101))


def test_amortized_rule_is_chosen_by_name_and_unknown_rules_are_refused():
    sim = Simulation(_case({"rebuild_rule": "amortized"}), comm=MPI.COMM_SELF)
    assert sim.stokes.rebuild_rule == "amortized"
    with pytest.raises(ValueError, match="rebuild rule"):
        StokesSolver(sim.V, sim.Q, sim.stokes.a, sim.stokes.L, sim.stokes.bcs,
                     sim.constants.eta, method="factored", rebuild_rule="sometimes")


def test_the_counted_rule_takes_the_same_decisions_on_every_run():
    """The default rule prices a solve by its iterations and the factorization by MUMPS's
    flops: two runs of one case refactorize at the same steps and, on one rank, give
    bit-identical states."""
    runs = []
    for _ in range(2):
        sim = Simulation(_case({"rebuild_surface_change": 1.0}, time={"t_end": 2.0}),
                         comm=MPI.COMM_SELF)
        sim.run()
        runs.append(sim)
    a, b = runs
    assert a.stokes.rebuild_rule == "amortized" and a.stokes.factor_cost is not None
    assert [r.stokes_iterations for r in a.records] == [r.stokes_iterations
                                                        for r in b.records]
    assert a.stokes.factorizations == b.stokes.factorizations
    assert np.array_equal(a.surface.h, b.surface.h)
    assert np.array_equal(a.rho.x.array, b.rho.x.array)
    cost = a.stokes.factor_cost
    # the cycle's first cost: the factorization priced in iterations, plus its solve
    assert a.stokes._cycle_costs[0] >= cost.in_iterations
    assert cost.in_iterations == pytest.approx(
        cost.solve_to_factor_flop_rate * cost.flops / (2 * cost.entries + 2 * cost.nnz))


def _dense_mumps_factorization(M: np.ndarray, pc_type: str):
    """(A, KSP): the AIJ matrix of a dense square array and its MUMPS factorization, set
    up ("lu", or "cholesky" for a symmetric M)."""
    n = M.shape[0]
    A = PETSc.Mat().createAIJ((n, n), nnz=n, comm=MPI.COMM_SELF)
    A.setValues(range(n), range(n), M.ravel())
    A.assemble()
    if pc_type == "cholesky":
        A.setOption(PETSc.Mat.Option.SYMMETRIC, True)
    ksp = PETSc.KSP().create(MPI.COMM_SELF)
    ksp.setOperators(A)
    ksp.setType("preonly")
    ksp.getPC().setType(pc_type)
    ksp.getPC().setFactorSolverType("mumps")
    ksp.getPC().setUp()
    return A, ksp


def test_factor_cost_counts_a_dense_factorization_exactly():
    """A dense n × n matrix has n² entries in its LU factors, whatever the ordering, and
    its elimination costs 2n³/3 flops to leading order: MUMPS's counts, as read (the
    analysis estimates the space of the factors, at least their entries)."""
    n = 60
    rng = np.random.default_rng(1)
    A, ksp = _dense_mumps_factorization(rng.random((n, n)) + n * np.eye(n), "lu")
    cost = mumps_factor_cost(ksp.getPC().getFactorMatrix(), A)
    assert cost.nnz == n * n
    assert cost.effective_entries == n * n and cost.entries >= n * n  # the estimate: space
    for flops in (cost.flops, cost.effective_flops):  # estimated, effective
        assert flops == pytest.approx(2 * n ** 3 / 3, rel=0.05)
    ksp.destroy()
    A.destroy()


def test_factor_cost_counts_a_dense_symmetric_factorization_exactly():
    """LDLᵀ of a dense symmetric indefinite n × n matrix: one triangle, n(n + 1)/2
    entries, and n³/3 flops to leading order (half of LU's); an application of the factors
    reads each entry twice (L, then Lᵀ), so an iteration costs 4 flops per entry."""
    n = 60
    rng = np.random.default_rng(2)
    M = rng.random((n, n))
    signs = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)  # indefinite, as a saddle point is
    M = M + M.T + n * np.diag(signs)
    A, ksp = _dense_mumps_factorization(M, "cholesky")
    cost = mumps_factor_cost(ksp.getPC().getFactorMatrix(), A, symmetric=True)
    assert cost.nnz == n * n
    assert cost.effective_entries == n * (n + 1) // 2 and cost.entries >= n * (n + 1) // 2
    for flops in (cost.flops, cost.effective_flops):
        assert flops == pytest.approx(n ** 3 / 3, rel=0.1)
    assert cost.iteration_flops == 4 * cost.entries + 2 * cost.nnz
    b, x = A.createVecs()
    b.setArray(rng.random(n))
    ksp.solve(b, x)
    assert np.allclose(M @ x.array, b.array, rtol=0, atol=1e-12 * np.abs(b.array).max())
    ksp.destroy()
    A.destroy()


def test_factored_solve_on_a_moved_mesh_meets_its_tolerance():
    sim = Simulation(_case({}), comm=MPI.COMM_SELF)
    sim.advance()
    solver = sim.stokes
    assert solver.factorizations == 1
    h = sim.surface.h * (1 + 0.03 * np.cos(np.pi * sim.grid.y / 8.0))  # 3 % of h0
    sim.move_mesh(h)
    solver.update_operator()
    assert solver.factorizations == 1  # kept
    u, p = fem.Function(sim.V), fem.Function(sim.Q)
    record = solver.solve(u, p)
    assert record.converged and record.info["true_relative_residual"] < 1e-9
    # From a zero guess: the kept factors are the inverse of an operator 3 % off, so
    # each iteration gains a factor of about 0.03: 1e-10 in log(1e-10)/log(0.03) ≈ 7.
    assert 2 <= record.iterations <= 8
    exact = StokesSolver(sim.V, sim.Q, solver.a, solver.L, solver.bcs, sim.constants.eta,
                         method="mumps", prefix="exact_")
    ue, pe = fem.Function(sim.V), fem.Function(sim.Q)
    exact.solve(ue, pe)
    assert np.max(np.abs(u.x.array - ue.x.array)) < 1e-8 * np.max(np.abs(ue.x.array))


@pytest.mark.parallel
@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_reused_factorizations_agree_on_one_and_two_ranks(comm, sides):
    """Every solve to its rtol: the kept factors give the one-rank run on all ranks to
    1e-9.  With the step tolerances (the defaults) the solves stop at a fraction of a
    step's change, and where they stop depends on the factors' age: the amortized rule
    prices a factorization from MUMPS's flop estimate, which depends on the rank count
    (6.5e7 on 2 ranks against 8.4e7 on 1 for the periodic chute), so the two runs may
    refactorize at different steps; they agree to the step tolerance's share (1.9e-8
    h0 measured, periodic).  The same with the inlet forcing split off the projected guess
    (``stokes_inlet_responses``: responses solved on each rank count's operator)."""
    split = {"stokes_inlet_responses": True, "stokes_predictor": "projection"}
    for solver, tol in ((SOLVE_TO_RTOL, 1e-9), ({}, 0.1 * STEP_RTOL),
                        (split, 0.1 * STEP_RTOL)):
        world = Simulation(_case(solver, sides, time={"t_end": 2.0}), comm=comm)
        world.run()
        alone = Simulation(_case(solver, sides, time={"t_end": 2.0}), comm=MPI.COMM_SELF)
        alone.run()
        _agree(world, alone, tol=tol)


@pytest.mark.parallel
@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_ldlt_factors_give_the_lu_run_in_half_the_factor_entries(comm, sides):
    """MUMPS's LDLᵀ of the symmetric indefinite Stokes matrix (walls: the operator with
    its Dirichlet rows and columns eliminated; periodic: Pᵀ A P) in place of LU: every
    solve to its rtol gives LU's run to 1e-9 on 1 and 2 ranks (each run on its own rank
    count), in about half LU's factor entries and flops (one triangle; the two-by-two
    pivots' fill is MUMPS's own)."""
    runs = {}
    for factorization in ("lu", "ldlt"):
        sim = Simulation(_case(SOLVE_TO_RTOL | {"stokes_factorization": factorization},
                               sides, time={"t_end": 2.0}), comm=comm)
        sim.run()
        runs[factorization] = sim
    lu, ldlt = runs["lu"], runs["ldlt"]
    assert ldlt.stokes.ksp.getPC().getType() == "cholesky"
    assert lu.stokes.ksp.getPC().getType() == "lu"
    _agree(ldlt, lu, tol=1e-9)
    # (the amortized rule prices the two factorizations differently, so they may be
    # refactorized at different steps; on fresh factors both solve in one iteration)
    assert ldlt.records[0].stokes_iterations == lu.records[0].stokes_iterations == 1
    a, b = ldlt.stokes.factor_cost, lu.stokes.factor_cost
    assert a.symmetric and not b.symmetric
    assert 0.4 < a.entries / b.entries < 0.65
    assert 0.35 < a.flops / b.flops < 0.65


@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_a_direct_ldlt_solve_is_the_lu_solve(sides):
    """``stokes = "direct"`` with LDLᵀ: its true residual is checked like LU's (the solve
    would fail on a matrix that is not symmetric), and the flows agree to round-off."""
    flows = []
    for factorization in ("lu", "ldlt"):
        sim = Simulation(_case(FRESH | {"stokes_factorization": factorization}, sides),
                         comm=MPI.COMM_SELF)
        record = sim.solve_flow()
        assert record.converged and record.info["true_relative_residual"] < 1e-10
        flows.append(sim.u.x.array.copy())
    assert np.max(np.abs(flows[1] - flows[0])) < 1e-10 * np.max(np.abs(flows[0]))


@pytest.mark.parallel
@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_two_runs_of_one_case_decide_alike_and_agree_to_round_off(comm, sides):
    """The same mesh partition on every build (``geometry.chute``) and a rebuild rule that
    counts instead of timing: two runs of one case take the same iterations, refactorize
    at the same steps with the same MUMPS flop count, and agree bit for bit on one rank;
    on several, to round-off (measured 1e-15: MUMPS's parallel factorization is not
    bitwise repeatable; before the partition was fixed the two runs of a case could be
    partitioned differently, and MUMPS's flop count for one matrix varied by 10 %)."""
    runs = []
    for _ in range(2):
        sim = Simulation(_case({}, sides, time={"t_end": 2.0}), comm=comm)
        sim.run()
        runs.append(sim)
    a, b = runs
    assert [r.stokes_iterations for r in a.records] == [r.stokes_iterations
                                                        for r in b.records]
    assert a.stokes.factorizations == b.stokes.factorizations
    assert a.stokes.factor_cost.flops == b.stokes.factor_cost.flops
    dh = comm.allreduce(float(np.max(np.abs(a.surface.h - b.surface.h))), op=MPI.MAX)
    drho = comm.allreduce(float(np.max(np.abs(a.rho.x.array - b.rho.x.array))), op=MPI.MAX)
    if comm.size == 1:
        assert dh == 0.0 and drho == 0.0
    else:
        assert dh < 1e-12 * a.h0 and drho < 1e-12


@pytest.mark.parallel
@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_steps_on_a_kept_factorization_do_not_grow_memory(comm, sides):
    """petsc4py 3.18 defers freeing what Python drops on a parallel communicator: until
    2026-12-16 every periodic step left its reduced blocks behind (2 ranks, 2.3e5 DOFs:
    about 0.5 GB per step, until the OOM killer ended the run).  The default rule counts
    its costs: the rule on measured seconds refactorized once on timing noise in these
    identical solves in a CI run (2026-12-16), the counted one cannot."""
    sim = Simulation(_case({}, sides, mesh={"nx": 16, "ny": 6}), comm=comm)
    for _ in range(3):  # warm-up: the factorization, allocator pools
        sim.solve_flow()
    before = resident_mb()
    for _ in range(10):
        sim.solve_flow()
    per_step = (resident_mb() - before) / 10
    assert sim.stokes.factorizations == 1
    assert per_step < 0.2, f"{per_step:.2f} MB kept per step"


@pytest.mark.parallel
def test_a_refactorization_starts_from_the_memory_the_old_one_gave_back(comm, monkeypatch):
    """The allocator kept a destroyed factorization's pages: the 4.5e5-DOF quench grew
    from 11.9 to 16.3 GB in use at its first refactorization (2026-12-17).  Now, when the
    new factorization starts, the old one's memory is back with the system, and the
    later factorizations peak where the first one did.  The chute is big enough that the
    allocator's noise stays well inside the bound: at 1.6e4 DOFs (the chute until
    2026-12-18) a factorization's footprint was 53-61 MB and the later peaks moved by up to
    6.5 MB inside the parallel suite, above its 10 % (two failures in about twelve runs);
    at 3.6e4 DOFs, 164-247 MB and -29 to +7 MB in isolation (2 ranks, 1 rank)."""
    sim = Simulation(_case({}, "periodic", mesh={"nx": 24, "ny": 10, "nz": 5}), comm=comm)
    at_factorization = []
    make_ksp = StokesSolver._make_ksp

    def recording(self):
        at_factorization.append(resident_mb())
        make_ksp(self)

    monkeypatch.setattr(StokesSolver, "_make_ksp", recording)
    after = []
    for _ in range(4):
        sim.stokes.update_operator(rebuild=True)
        sim.stokes.solve(sim.u, sim.p)
        after.append(resident_mb())
    footprint = after[0] - at_factorization[0]  # the factorization and its solve
    assert footprint > 20, footprint
    for start in at_factorization[1:]:
        assert start - at_factorization[0] < 0.2 * footprint, (at_factorization, after)
    assert max(after[1:]) - after[0] < 0.1 * footprint, (at_factorization, after)


_SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    from mpi4py import MPI
    from fullmodel.case import Case
    from fullmodel.simulation import Simulation
    case = Case.from_dict(json.loads(sys.argv[1]))
    sim = Simulation(case, comm=MPI.COMM_WORLD)
    sim.run()
    keys, rho = sim.rho_by_key()
    if MPI.COMM_WORLD.rank == 0:
        np.savez(sys.argv[2], h=sim.surface.h, keys=keys, rho=rho, steps=sim.step_count)
""")


COLUMNS = {"stokes": "iterative", "stokes_velocity_amg": "columns"} | SOLVE_TO_RTOL


@pytest.mark.serial  # launches its own mpirun
# The defaults (factored, with the step tolerances: kept factors give the same iterates on
# every rank count while they are refactorized at the same steps, which this short run's
# are; see test_reused_factorizations_agree_on_one_and_two_ranks) and the iterative solver
# at rtol alone (AMG differs with the rank count,
# so with the step tolerance its solves stop at different iterates: 3e-7 of h apart).
# The iterative solver with the column multigrid too (the owner ranks' column blocks and
# the coarse levels' owners change with the rank count), also on the column partition.
@pytest.mark.parametrize("solver, mesh", [({}, {}),
                                          ({"stokes": "iterative"} | SOLVE_TO_RTOL, {}),
                                          (COLUMNS, {}), (COLUMNS, {"partition": "columns"})],
                         ids=["factored", "iterative", "columns", "columns-partition"])
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_three_and_four_ranks_give_the_one_rank_results(tmp_path, solver, mesh):
    case = _case(solver, time={"t_end": 1.5}, mesh=mesh).to_dict()
    script = tmp_path / "run.py"
    script.write_text(_SCRIPT)
    # Oversubscribed on 2 cores: idle ranks yield instead of busy-polling.
    env = os.environ | {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
                        "OMPI_MCA_mpi_yield_when_idle": "1",
                        "OMPI_MCA_rmaps_base_oversubscribe": "1", "OPENBLAS_NUM_THREADS": "1"}
    results = {}
    for n in (1, 3, 4):
        out = tmp_path / f"np{n}.npz"
        res = subprocess.run(["mpirun", "-n", str(n), sys.executable, str(script),
                              json.dumps(case), str(out)], capture_output=True, text=True,
                             timeout=600, env=env, cwd=pathlib.Path(__file__).parents[1])
        assert res.returncode == 0, res.stderr[-3000:]
        results[n] = np.load(out)
    one = results[1]
    for n in (3, 4):
        r = results[n]
        assert int(r["steps"]) == int(one["steps"])
        assert np.array_equal(r["keys"], one["keys"])
        assert np.max(np.abs(r["h"] - one["h"])) < 1e-9 * np.max(one["h"])
        assert np.max(np.abs(r["rho"] - one["rho"])) < 1e-8


@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_block_low_rank_factors_precondition_to_the_same_answer():
    """Compressed (BLR) MUMPS factors are an inexact preconditioner: GMRES needs more
    iterations, and the answer is the exact factors' to the solver's tolerance."""
    mesh = {"nx": 16, "ny": 8, "nz": 4}  # fronts large enough for MUMPS to compress
    exact = Simulation(_case({}, mesh=mesh), comm=MPI.COMM_SELF)
    blr = Simulation(_case({"blr_tolerance": 1e-3}, mesh=mesh), comm=MPI.COMM_SELF)
    records = [sim.solve_flow() for sim in (exact, blr)]
    assert blr.stokes.options["mat_mumps_icntl_35"] == 1
    assert records[1].iterations > records[0].iterations
    assert records[1].info["true_relative_residual"] < 1e-9
    scale = np.max(np.abs(exact.u.x.array))
    assert np.max(np.abs(blr.u.x.array - exact.u.x.array)) < 1e-8 * scale
