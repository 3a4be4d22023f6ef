"""The column multigrid preconditioner (``velocity_amg = "columns"``,
``fullmodel/solvers/column_multigrid.py``): its blocks are the columns' exact factors,
its columns are the dofs at one (x, y) on any partition, and GMRES with it converges to
the direct solution in iterations bounded under refinement in depth, with cells wider
and narrower than the layer is deep, alone and inside the time loop, walls and periodic
sides, on 1 and 2 ranks."""

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from benchmarks.stokes_solver import chute_problem
from fullmodel.case import Case
from fullmodel.params import SOLVE_TO_RTOL
from fullmodel.simulation import Simulation
from fullmodel.solvers import StokesSolver
from fullmodel.solvers.column_multigrid import ColumnGrid, ColumnMultigrid, _aij, _factor_blocks
from fullmodel.solvers.petsc_library import PTAP_ALGORITHMS, galerkin_product


def _solve_with(order, factor, b):
    """The factored blocks' solution for ``b`` (in the rows' given order)."""
    rhs, x = factor.createVecRight(), factor.createVecLeft()
    rhs.array[:] = b[order]
    factor.solve(rhs, x)
    out = np.empty_like(b)
    out[order] = x.array_r
    return out


def test_column_blocks_are_factored_exactly_with_their_profiles():
    """Blocks of sizes 1-7, rows given in shuffled order with global ids and heights out of
    order, a Dirichlet row in one block and a block whose component 0 is Dirichlet
    throughout: the factors solve every block as numpy does, and the profiles are the
    block's solution for the unit load on the free rows of each component (on the
    Dirichlet rows too where a component has no free row), scaled to a peak of 1."""
    rng = np.random.default_rng(7)
    bs = 2
    sizes = [1, 3, 4, 7, 2, 4]
    gid, block, component, entries, dense = [], [], [], [], {}
    next_id = 100
    for b, size in enumerate(sizes):
        ids = next_id + np.arange(size) * 3
        next_id += 3 * size + 5
        m = rng.normal(size=(size, size))
        matrix = m @ m.T + size * np.eye(size)
        dense[b] = (ids, matrix)
        gid += list(ids)
        block += [1000 + 17 * b] * size
        component += [i % bs for i in range(size)]
        entries += [(ids[i], ids[j], matrix[i, j]) for i in range(size) for j in range(size)]
    gid, block, component = np.array(gid), np.array(block), np.array(component)
    height = rng.permutation(gid.size).astype(float)
    dirichlet = np.zeros(gid.size, bool)
    dirichlet[np.flatnonzero(block == 1000 + 17 * 2)[1]] = True  # one row of block 2
    dirichlet[(block == 1000 + 17 * 4) & (component == 0)] = True  # block 4: all of comp 0
    shuffle = rng.permutation(gid.size)
    ei, ej, ev = (np.array(v) for v in zip(*entries, strict=True))
    order = rng.permutation(ei.size)
    rows, factor, profiles = _factor_blocks(
        gid[shuffle], block[shuffle], component[shuffle], dirichlet[shuffle],
        height[shuffle], ei[order], ej[order], ev[order], bs)
    b = rng.normal(size=gid.size)
    x = _solve_with(rows, factor, b)
    factor.destroy()
    for ids, matrix in dense.values():
        mine = [int(np.flatnonzero(gid[shuffle] == i)[0]) for i in ids]
        np.testing.assert_allclose(x[mine], np.linalg.solve(matrix, b[mine]), rtol=1e-11,
                                   atol=1e-13)
        expected_profiles = np.zeros((len(ids), bs))
        comp = component[np.isin(gid, ids)]
        bc = dirichlet[np.isin(gid, ids)]
        for k in range(bs):
            free = ~bc & (comp == k)
            load = free if free.any() else comp == k
            expected_profiles[:, k] = np.linalg.solve(matrix, load.astype(float))
        peak = np.abs(expected_profiles).max(axis=0)
        expected_profiles /= np.where(peak > 0, peak, 1.0)
        np.testing.assert_allclose(profiles[mine], expected_profiles, rtol=1e-11,
                                   atol=1e-13)


def test_a_column_in_height_order_is_factored_without_fill():
    """A P2 column's coupling pattern (vertices at the layers' heights, midpoints between:
    each node to the nodes of the layers it touches), rows given out of order: ordered by
    height, its LU factors have exactly the operator's entries, and solve it."""
    rng = np.random.default_rng(3)
    layers, columns = 6, 5
    nodes = 2 * layers + 1
    z = np.arange(nodes) / 2.0  # vertices at integers, midpoints at halves
    near = np.abs(z[:, None] - z[None, :]) <= 1.0 + 1e-12
    near &= ~((z[:, None] % 1 == 0.5) & (z[None, :] % 1 == 0.5)
              & (np.abs(z[:, None] - z[None, :]) == 1.0))  # midpoints of two layers
    gid, block, ei, ej, ev, dense = [], [], [], [], [], []
    for c in range(columns):
        m = np.where(near, rng.normal(size=near.shape), 0.0)
        matrix = m + m.T + 4 * nodes * np.eye(nodes)  # diagonally dominant, the pattern's
        gid += list(c * nodes + rng.permutation(nodes))
        block += [c] * nodes
        i, j = np.nonzero(matrix)
        ei += list(c * nodes + i)
        ej += list(c * nodes + j)
        ev += list(matrix[i, j])
        dense.append(matrix)
    gid, block = np.array(gid), np.array(block)
    height = np.array([z[g % nodes] for g in gid])
    rows, factor, _ = _factor_blocks(gid, block, np.zeros(gid.size, dtype=np.int64),
                                     np.zeros(gid.size, bool), height, np.array(ei),
                                     np.array(ej), np.array(ev), 1)
    assert factor.getInfo()["nz_used"] == len(ev)
    b = rng.normal(size=gid.size)
    x = _solve_with(rows, factor, b)
    factor.destroy()
    where = np.argsort(gid)  # gid is a permutation of the rows
    for c, matrix in enumerate(dense):
        at = where[c * nodes + np.arange(nodes)]
        np.testing.assert_allclose(x[at], np.linalg.solve(matrix, b[at]), rtol=1e-11)


def test_column_keys_group_the_nodes_at_one_position():
    """Nodes whose (x, y) agree to round-off share a column; others do not."""
    xy = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.0 + 1e-13], [0.5 - 1e-13, 0.0],
                   [0.5, 0.25], [1e-6, 0.0]])
    grid = ColumnGrid(xy, MPI.COMM_SELF)
    column, owner = grid.column, grid.owner
    assert column[0] == column[2] and column[1] == column[3]
    assert len({column[0], column[1], column[4], column[5]}) == 4
    assert owner.size == 4 and np.all(owner == 0)


def _solve(comm, nz, aspect, velocity_amg, method="gmres", Lx=16.0, Ly=8.0,
           column_options=None):
    _, V, Q, a, L, bcs, eta, _ = chute_problem(comm, nz, Lx, Ly, 1.0, aspect, "chute")
    options = {} if method == "mumps" else {"ksp_rtol": 1e-10}
    solver = StokesSolver(V, Q, a, L, bcs, eta, method=method, options=options,
                          velocity_amg=velocity_amg, prefix=f"col_{velocity_amg}_{method}_",
                          column_options=column_options)
    u, p = fem.Function(V), fem.Function(Q)
    flops = PETSc.Log.getFlops()
    record = solver.solve(u, p)
    record.info["flops"] = comm.allreduce(PETSc.Log.getFlops() - flops, op=MPI.SUM)
    l2 = [comm.allreduce(fem.assemble_scalar(fem.form(ufl.inner(f, f) * ufl.dx)), op=MPI.SUM)
          for f in (u, p)]
    stats = dict(solver._columns.stats) if solver._columns is not None else {}
    solver.destroy()
    return record, u, p, np.sqrt(l2), stats


# (Lx, Ly, [(nz, aspect), (nz, aspect)]): cells 4/3 of the layer's depth wide, where
# the depth-integrated coarse space alone does (no horizontal coarsening); cells 1/2 and
# 1/4 of the depth wide, coarsened horizontally once and twice before it.
REGIMES = {"wide cells": (16.0, 8.0, [(3, 4.0), (6, 8.0)]),
           "narrow cells": (4.0, 2.0, [(4, 2.0), (8, 2.0)])}


@pytest.mark.parallel
@pytest.mark.parametrize("regime", REGIMES)
def test_columns_converge_to_the_direct_solution_in_bounded_iterations(comm, regime):
    """At two refinements in depth (the cells' width fixed): the direct solution to 1e-8,
    in fewer GMRES iterations than the component AMG, the same number at both within 3; a
    block is a column's 2 nz + 1 nodes, one component; the column grid is coarsened while
    its spacing (half a cell) is below half the depth; on one rank and on all, the same
    solution to 1e-8 and iterations within 2."""
    Lx, Ly, sizes = REGIMES[regime]
    iterations = {}
    for nz, aspect in sizes:
        record, u, p, norms, stats = _solve(comm, nz, aspect, "columns", Lx=Lx, Ly=Ly)
        assert record.converged and record.info["true_relative_residual"] < 1e-10
        _, u_ref, p_ref, _, _ = _solve(comm, nz, aspect, "components", "mumps", Lx=Lx, Ly=Ly)
        assert (u.vector - u_ref.vector).norm() < 1e-8 * u_ref.vector.norm()
        assert (p.vector - p_ref.vector).norm() < 1e-8 * p_ref.vector.norm()
        components, *_ = _solve(comm, nz, aspect, "components", Lx=Lx, Ly=Ly)
        assert record.iterations < components.iterations, (record.iterations,
                                                           components.iterations)
        assert stats["block_size_max"] == 2 * nz + 1  # a P2 column's nodes, one component
        spacing = [level["column_spacing"] for level in stats["levels"]]
        assert all(s < 0.5 for s in spacing[:-1]) and spacing[-1] >= 0.5 - 1e-6, spacing
        expected, width = 1, aspect / nz / 2  # the P2 columns: half a cell apart
        while width < 0.5 - 1e-9:
            expected, width = expected + 1, 2 * width
        assert len(spacing) == expected and (regime == "wide cells") == (expected == 1)
        iterations[nz] = record.iterations
        one, *_, norms_one, _ = _solve(MPI.COMM_SELF, nz, aspect, "columns", Lx=Lx, Ly=Ly)
        assert abs(one.iterations - record.iterations) <= 2
        np.testing.assert_allclose(norms, norms_one, rtol=1e-8)
    assert max(iterations.values()) - min(iterations.values()) <= 3, iterations


@pytest.mark.parametrize("regime", REGIMES)
def test_additive_pre_smoothing_costs_less_where_the_grid_is_coarsened(regime):
    """The finest level's additive pre-smoothing (its coarse correction of the residual
    itself): the direct solution to 1e-8 and at most 3 more iterations than the
    multiplicative cycle; with horizontal coarsening fewer PETSc flops (one product with
    the fine operator less a cycle), without it (the depth integration alone, never
    additive) the same solve."""
    Lx, Ly, sizes = REGIMES[regime]
    nz, aspect = sizes[-1]
    runs = {mode: _solve(MPI.COMM_SELF, nz, aspect, "columns", Lx=Lx, Ly=Ly,
                         column_options={"pre_smoothing": mode})
            for mode in ("multiplicative", "additive")}
    (mult, u_m, p_m, _, _), (add, u_a, p_a, _, stats) = runs.values()
    assert stats["pre_smoothing"] == "additive" and add.converged
    assert (u_a.vector - u_m.vector).norm() < 1e-8 * u_m.vector.norm()
    assert (p_a.vector - p_m.vector).norm() < 1e-8 * p_m.vector.norm()
    if regime == "wide cells":
        assert add.iterations == mult.iterations and len(stats["levels"]) == 1
    else:
        assert mult.iterations <= add.iterations <= mult.iterations + 3
        assert add.info["flops"] < mult.info["flops"], (add.info["flops"], mult.info["flops"])
    with pytest.raises(ValueError, match="pre_smoothing"):
        ColumnMultigrid(np.zeros((1, 3)), MPI.COMM_SELF, pre_smoothing="both")


def test_columns_are_refused_by_minres_and_moot_for_a_factorization():
    """MINRES needs a symmetric cycle: refused; a factorization has no velocity
    preconditioner, so a case's "columns" with ``stokes = "factored"`` runs as before."""
    _, V, Q, a, L, bcs, eta, _ = chute_problem(MPI.COMM_SELF, 2, 8.0, 4.0, 1.0, 4.0, "chute")
    with pytest.raises(ValueError, match="columns"):
        StokesSolver(V, Q, a, L, bcs, eta, method="minres", velocity_amg="columns")
    solver = StokesSolver(V, Q, a, L, bcs, eta, method="mumps", velocity_amg="columns",
                          prefix="col_moot_")
    record = solver.solve(fem.Function(V), fem.Function(Q))
    assert record.converged and solver._columns is None
    solver.destroy()


def _case(amg, sides, mesh, t_end):
    return Case.from_dict({
        "mesh": mesh | {"sides": sides},
        "inlet": {"J0": 2.0, "eps": 0.05, "seed": 3, "column_cells": 48},
        "initial": {"amplitude": 0.05, "mode_y": 2},
        "time": {"t_end": t_end, "dt_initial": 0.2},
        "solver": SOLVE_TO_RTOL | {"stokes": "iterative", "stokes_velocity_amg": amg}})


# Cells 1.5 and 0.19 times as wide as the layer is deep (h0 = 2.67), and the run's end
# (the narrow cells' CFL limit takes 15 steps per time unit).
MESHES = {"wide cells": ({"Lx": 24.0, "Ly": 12.0, "nx": 6, "ny": 3, "nz": 3}, 3.0),
          "narrow cells": ({"Lx": 6.0, "Ly": 3.0, "nx": 12, "ny": 6, "nz": 3}, 1.0)}


@pytest.mark.parametrize("sides", ["walls", "periodic"])
@pytest.mark.parametrize("mesh", MESHES)
def test_the_time_loop_with_columns_is_the_run_with_the_component_amg(sides, mesh):
    """The iterative time loop (kept preconditioner, warm starts) gives the component
    AMG's run to solver tolerance with the column preconditioner, walls and periodic
    sides (whose reduced dofs are the rows), with and without horizontal coarsening, in
    fewer Stokes iterations."""
    runs = {}
    for amg in ("components", "columns"):
        sim = Simulation(_case(amg, sides, *MESHES[mesh]), comm=MPI.COMM_SELF)
        sim.run()
        runs[amg] = sim
    a, b = runs["components"], runs["columns"]
    assert a.step_count == b.step_count
    assert np.max(np.abs(a.surface.h - b.surface.h)) < 1e-8 * a.h0
    assert np.max(np.abs(a.rho_by_key()[1] - b.rho_by_key()[1])) < 1e-8
    its = {k: sum(r.stokes_iterations for r in sim.records) for k, sim in runs.items()}
    assert its["columns"] < its["components"], its
    levels = len(b.stokes._columns.stats["levels"])
    assert (levels > 1) == (mesh == "narrow cells"), levels


@pytest.mark.parallel
def test_the_column_partition_is_the_same_run_with_whole_columns(comm):
    """The iterative time loop with the column preconditioner on the graph partition and
    on the column partition (``mesh.partition = "columns"``): the same run to solver
    tolerance; on the column partition only the columns on the blocks' common line have
    nodes on two ranks, and each rank solves its block's columns."""
    mesh = MESHES["wide cells"][0]
    runs = {}
    for partition in ("graph", "columns"):
        sim = Simulation(_case("columns", "walls", mesh | {"partition": partition}, 1.5),
                         comm=comm)
        sim.run()
        runs[partition] = sim
    a, b = runs["graph"], runs["columns"]
    assert a.step_count == b.step_count
    assert np.max(np.abs(a.surface.h - b.surface.h)) < 1e-8 * a.h0
    ka, ra = a.rho_by_key()
    kb, rb = b.rho_by_key()
    np.testing.assert_array_equal(ka, kb)
    assert np.max(np.abs(ra - rb)) < 1e-8
    stats = b.stokes._columns.stats
    columns = (2 * mesh["nx"] + 1) * (2 * mesh["ny"] + 1)  # P2 nodes' columns
    assert stats["columns"] == columns
    # 2 ranks: the blocks meet on one grid line, across the longer side
    shared_line = {1: 0, 2: 2 * min(mesh["nx"], mesh["ny"]) + 1}.get(comm.size, columns)
    assert round(stats["split_columns"] * columns) <= shared_line
    rows = stats["finest_rows_solved_per_rank"]
    assert len(rows) == comm.size and min(rows) > 0


@pytest.mark.parallel
def test_the_galerkin_product_is_the_triple_product_by_every_algorithm(comm):
    """PᵀAP by each of PETSc's algorithms, with the product's kept data freed, is the
    dense triple product of the same matrices (a random sparse A and P, split by rows)."""
    rng = np.random.default_rng(11)
    n, m = 40, 13
    dense_A = np.where(rng.random((n, n)) < 0.15, rng.normal(size=(n, n)), 0.0)
    dense_P = np.where(rng.random((n, m)) < 0.2, rng.random((n, m)), 0.0)

    def distributed(dense):
        rows = np.array_split(np.arange(dense.shape[0]), comm.size)[comm.rank]
        columns = np.array_split(np.arange(dense.shape[1]), comm.size)[comm.rank]
        i, j = np.nonzero(dense[rows])
        return _aij(comm, rows.size, columns.size, i, j, dense[rows][i, j])

    A, P = distributed(dense_A), distributed(dense_P)
    expected = dense_P.T @ dense_A @ dense_P
    for algorithm in PTAP_ALGORITHMS:
        C = galerkin_product(A, P, algorithm)
        r0, r1 = C.getOwnershipRange()
        got = np.array([[C.getValue(i, j) for j in range(m)] for i in range(r0, r1)])
        np.testing.assert_allclose(got, expected[r0:r1], rtol=1e-12, atol=1e-12)
        C.destroy()
    with pytest.raises(ValueError, match="unknown PtAP algorithm"):
        galerkin_product(A, P, "fastest")
