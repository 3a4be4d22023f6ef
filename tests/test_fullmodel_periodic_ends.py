"""Periodic ends (``mesh.ends = "periodic"``): x = Lx identified with x = 0 as well.

The prolongation against a manufactured solution periodic in x and y; the case's
refusals; the uniform flowing layer against its column state; and the temporal growth
of the box's transverse mode against the exact linear theory
(``fullmodel.stability.transverse_growth``), on one and two ranks.

Measured (serial; report point with Gn = 0.35, Ly = 19.76 = 2π/ky_max, Lx = 4, nx = 2,
nz = 4, a = 1e-3, λ fitted over 20 ≤ t ≤ 60): exact λ = 0.0182553; ny = 8: 0.0181773
(-4.3e-3), ny = 16: 0.0182559 (+3.5e-5), ny = 32: 0.0182597 (+2.4e-4: the other
errors, nz = 4 and the time step, below 1e-3 from ny = 16 on).
"""

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from common.records import ConfigError
from fullmodel import stability
from fullmodel.case import Case
from fullmodel.simulation import Simulation
from fullmodel.solvers.periodic import PeriodicMap
from fullmodel.surface import ColumnGrid
from geometry import Tags, build_chute


def _poisson_error(n, comm):
    """-∇²u = f with u = sin(2πy + 0.3) cos(πx + 0.7) sin(πz) on [0, 2] × [0, 1] × [0, 1]:
    Dirichlet on the bottom and the top, periodic in x and in y (P2)."""
    chute = build_chute(2.0, 1.0, 1.0, 2 * n, n, n, comm=comm)
    V = fem.FunctionSpace(chute.msh, ("Lagrange", 2))
    x = ufl.SpatialCoordinate(chute.msh)
    exact = (ufl.sin(2 * math.pi * x[1] + 0.3) * ufl.cos(math.pi * x[0] + 0.7)
             * ufl.sin(math.pi * x[2]))
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    a = fem.form(ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx)
    L = fem.form(-ufl.div(ufl.grad(exact)) * v * ufl.dx)
    facets = np.concatenate([chute.facets(t) for t in (Tags.BOTTOM, Tags.SURFACE)])
    bc = fem.dirichletbc(PETSc.ScalarType(0), fem.locate_dofs_topological(V, 2, facets), V)
    A = fem_petsc.assemble_matrix(a, bcs=[bc])
    A.assemble()
    b = fem_petsc.assemble_vector(L)
    fem_petsc.apply_lifting(b, [a], [[bc]])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    fem_petsc.set_bc(b, [bc])
    periodic = PeriodicMap(V, 1.0, Lx=2.0)
    A_hat = periodic.reduce(A)
    b_hat, x_hat = periodic.fold(b, periodic.create_vector()), periodic.create_vector()
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A_hat)
    ksp.setType("preonly")
    ksp.getPC().setType("lu")
    ksp.getPC().setFactorSolverType("mumps")
    ksp.solve(b_hat, x_hat)
    uh = fem.Function(V)
    periodic.expand(x_hat, uh)
    # P2 nodes on a (4n+1) × (2n+1) × (2n+1) lattice; the images are those on x = Lx or
    # y = Ly: (2n+1)[(4n+1)(2n+1) - 4n · 2n].
    lattice = (4 * n + 1) * (2 * n + 1)
    assert periodic.size_global == V.dofmap.index_map.size_global - (2 * n + 1) * (
        lattice - 4 * n * 2 * n)
    error = comm.allreduce(fem.assemble_scalar(fem.form((uh - exact) ** 2 * ufl.dx)),
                           op=MPI.SUM)
    for obj in (ksp, A, A_hat, b, b_hat, x_hat):
        obj.destroy()
    return math.sqrt(error), uh


@pytest.mark.parallel
def test_prolongation_periodic_in_x_and_y_converges_at_third_order_for_p2(comm):
    errors = [_poisson_error(n, comm)[0] for n in (2, 4, 8)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Measured: 2.92, 2.87 (errors 1.6e-1, 2.1e-2, 2.9e-3).
    assert rates.min() > 2.75 and errors[-1] < 4e-3


@pytest.mark.parallel
def test_the_corner_takes_the_value_of_the_origin(comm):
    _, uh = _poisson_error(2, comm)
    V = uh.function_space
    n = V.dofmap.index_map.size_local
    x, u = V.tabulate_dof_coordinates()[:n], uh.x.array[:n]
    values = {}
    for corner, name in (((0.0, 0.0), "origin"), ((2.0, 1.0), "far"), ((2.0, 0.0), "x seam"),
                         ((0.0, 1.0), "y seam")):
        at = (np.abs(x[:, 0] - corner[0]) < 1e-12) & (np.abs(x[:, 1] - corner[1]) < 1e-12)
        pairs = np.concatenate(comm.allgather(np.column_stack([x[at, 2], u[at]])))
        values[name] = pairs[np.argsort(pairs[:, 0])]
    assert np.ptp(values["origin"][:, 1]) > 0.1  # u varies along the edge: not vacuous
    for name in ("far", "x seam", "y seam"):
        assert np.max(np.abs(values[name] - values["origin"])) < 1e-14


def test_ends_that_do_not_match_are_refused():
    chute = build_chute(2.0, 1.0, 1.0, 2, 2, 1, comm=MPI.COMM_SELF)
    V = fem.FunctionSpace(chute.msh, ("Lagrange", 1))
    with pytest.raises(ValueError, match="periodic ends do not match"):
        PeriodicMap(V, None, Lx=1.5)
    with pytest.raises(ValueError, match="needs Ly, Lx or both"):
        PeriodicMap(V, None)


def test_periodic_ends_refuse_odd_x_modes_and_one_cell_in_one_message():
    with pytest.raises(ConfigError) as err:
        Case.from_dict({"mesh": {"ends": "periodic", "nx": 1},
                        "initial": {"amplitude": 0.1, "mode_x": 1}})
    message = str(err.value)
    assert "initial.mode_x = 1" in message and "mesh.nx ≥ 2" in message


REPORT_POINT_GN = {"G": 0.2, "eta": 1.0, "alpha_y": 0.5, "delta0": 1.5, "beta": 3.14,
                   "Gn": 0.35}
LY = 19.76  # 2π/ky_max at this point


def _temporal_case(ny, **tables):
    base = {"mesh": {"Lx": 4.0, "Ly": LY, "nx": 2, "ny": ny, "nz": 4, "ends": "periodic",
                     "sides": "periodic"},
            "physics": REPORT_POINT_GN, "inlet": {"J0": 0.2},
            "initial": {"amplitude": 1e-3, "mode_y": 2},
            "time": {"t_end": 60.0, "dt_initial": 0.2, "dt_max": 2.0},
            "solver": {"stokes": "factored"}}
    for name, table in tables.items():
        base[name] = base.get(name, {}) | table
    return Case.from_dict(base)


def _mode_history(sim, t_end):
    ts, amplitudes = [], []
    g = sim.grid
    while sim.t < t_end - 1e-9:
        sim.advance()
        line = g.as_grid(sim.surface.h)[:-1, 0]  # y = Ly is y = 0
        ts.append(sim.t)
        amplitudes.append(2 * abs(np.fft.rfft(line)[1]) / g.ny)
    return np.array(ts), np.array(amplitudes)


@pytest.mark.parallel
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_uniform_periodic_layer_keeps_its_column_state_and_its_mass(comm):
    """No perturbation: the layer stays the column state up to the tetrahedra's cut (not
    mirror-symmetric), which drives fluxes at discretization level, of second order in
    the layers."""
    deviations = []
    for nz in (4, 8):
        sim = Simulation(_temporal_case(8, mesh={"nz": nz}, initial={"amplitude": 0.0},
                                        time={"t_end": 20.0}), comm=comm)
        sim.run()
        f = sim.column_fields()
        J0 = sim.column.Jx
        assert abs(J0 / 0.2 - 1) < 1e-9
        deviations.append([np.abs(f["h"] / sim.h0 - 1).max(), np.abs(f["Jx"] / J0 - 1).max(),
                           np.abs(f["Jy"]).max() / J0])
        assert sim.mass_error_max < 1e-12
        rec = sim.records[-1]
        assert rec.Q_in == 0.0 and rec.Q_out == 0.0  # a seam, not an outlet
    coarse, fine = np.array(deviations)
    # Measured: nz = 4: h 8.0e-6, Jx 1.3e-4, |Jy|/J0 5.4e-5; nz = 8: 1.2e-6, 1.5e-5, 1.3e-5.
    assert np.all(coarse < 5e-4) and np.all(fine < coarse / 3)


@pytest.mark.slow
@pytest.mark.serial
def test_temporal_growth_rate_against_the_exact_linear_theory():
    case = _temporal_case(16)
    layer = stability.layer_for(case.physics, J0=case.inlet.J0)
    exact = float(stability.transverse_growth(layer, [2 * np.pi / LY])[0])
    sim = Simulation(case, comm=MPI.COMM_SELF)
    t, a = _mode_history(sim, 60.0)
    late = t >= 20.0
    rate = np.polyfit(t[late], np.log(a[late]), 1)[0]
    assert abs(rate / exact - 1) < 1e-3  # measured 3.5e-5
    assert sim.mass_error_max < 1e-12
    # x-uniform to the tetrahedra's asymmetry: far below the mode.
    h = sim.grid.as_grid(sim.surface.h)
    assert np.abs(h - h[:, :1]).max() < 1e-2 * a[-1]


@pytest.mark.parallel
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_periodic_ends_agree_on_one_and_two_ranks(comm):
    case = _temporal_case(8, initial={"amplitude": 0.05, "mode_x": 2, "mode_y": 2},
                          time={"t_end": 6.0})
    world = Simulation(case, comm=comm)
    world.run()
    h = world.grid.as_grid(world.surface.h)
    assert np.array_equal(h[:, 0], h[:, -1]) and np.array_equal(h[0], h[-1])
    assert np.ptp(h[1:-1, 1]) > 1e-3
    alone = Simulation(case, comm=MPI.COMM_SELF)
    alone.run()
    assert world.step_count == alone.step_count
    assert np.max(np.abs(world.surface.h - alone.surface.h)) < 1e-10 * world.h0
    assert world.mass_error_max < 1e-12


@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_transverse_hyperdiffusion_conserves_mass_and_has_the_discrete_rates(sides):
    """``time.hyperdiffusion_y``: Σ of the term is 0; on an interior line the weak-form term
    of cos(k y) is -ξ c/(16 Δy) (2 - 2 cos kΔy)² cos(k y) times the cell area (the 2Δy mode:
    -ξ c/Δy); a linear h across is untouched away from walls."""
    from fullmodel.surface import FreeSurface

    Ly, ny = 8.0, 8
    chute = build_chute(4.0, Ly, 1.0, 2, ny, 1, comm=MPI.COMM_SELF)
    grid = ColumnGrid(chute, periodic=sides == "periodic", periodic_x=True)
    surface = FreeSurface(grid, np.ones(grid.ncol), np.zeros(grid.ncol, bool))
    rng = np.random.default_rng(1)
    h = grid.expand(1 + 0.1 * rng.standard_normal(grid.ncol))
    term = surface.hyperdiffusion_y(h, speed=0.5, xi=0.5)
    assert abs(grid.fold(term).sum()) < 1e-14 * np.abs(term).sum()
    interior = (grid.j >= 2) & (grid.j <= ny - 2) & (grid.i < grid.nx)
    for m in (1, 2, ny // 2):
        k = 2 * np.pi * m / Ly
        mode = np.cos(k * grid.y)
        rate = -0.5 * 0.5 / (16 * grid.dy) * (2 - 2 * np.cos(k * grid.dy)) ** 2
        got = surface.hyperdiffusion_y(mode, speed=0.5, xi=0.5)
        assert np.allclose(got[interior] / (grid.dx * grid.dy), rate * mode[interior],
                           rtol=1e-12, atol=1e-15)
    assert rate == pytest.approx(-0.5 * 0.5 / grid.dy)  # the 2Δy mode
    if sides == "walls":
        line = surface.hyperdiffusion_y(grid.y, 0.5, 0.5)
        assert np.allclose(line[interior], 0.0, atol=1e-13)
    assert not surface.hyperdiffusion_y(h, speed=0.5, xi=0.0).any()
