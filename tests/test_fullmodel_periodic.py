"""Periodic sides (fullmodel.solvers.periodic): the prolongation u = P û against a
manufactured solution (periodic in y, and in x and y for periodic ends), and the chute
with periodic sides against the column state, the mass balance, one rank and the reduced
dispersion relation.

Measured (serial; λ fitted over the second half of t ≤ 60, δ0 = 1.5, h0 = 2.33, ky = 0.2,
nz = 4): walls λ = 0.023228, 0.023100 at 8, 16 cells per half wavelength (first order in
Δy); periodic 0.0229675, 0.0229688 (a mode twice as wide); the walls' extrapolation
0.022972 meets the periodic value.
"""

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from dolfinx.fem import petsc as fem_petsc
from mpi4py import MPI
from petsc4py import PETSc

from common.ansatz import amplitude_roots
from common.records import ConfigError
from comparison.growth import reduced_transverse_growth, transverse_growth
from fullmodel.case import Case
from fullmodel.simulation import Simulation
from fullmodel.solvers.periodic import PeriodicMap
from geometry import Tags, build_chute


def _poisson_error(n, comm, periodic_ends=False):
    """-∇²u = f on [0, 2] × [0, 1] × [0, 1] (P2), periodic in y, with
    u = sin(2πy + 0.3) sin(πx/2) sin(πz) and Dirichlet on the ends, bottom and top; or
    (``periodic_ends``) u = sin(2πy + 0.3) cos(πx + 0.7) sin(πz), periodic in x too and
    Dirichlet on the bottom and top only."""
    chute = build_chute(2.0, 1.0, 1.0, 2 * n, n, n, comm=comm)
    msh = chute.msh
    V = fem.FunctionSpace(msh, ("Lagrange", 2))
    x = ufl.SpatialCoordinate(msh)
    along_x = ufl.cos(math.pi * x[0] + 0.7) if periodic_ends else ufl.sin(math.pi * x[0] / 2)
    exact = ufl.sin(2 * math.pi * x[1] + 0.3) * along_x * ufl.sin(math.pi * x[2])
    u, v = ufl.TrialFunction(V), ufl.TestFunction(V)
    a = fem.form(ufl.inner(ufl.grad(u), ufl.grad(v)) * ufl.dx)
    L = fem.form(-ufl.div(ufl.grad(exact)) * v * ufl.dx)
    tags = (Tags.BOTTOM, Tags.SURFACE) + (() if periodic_ends else (Tags.INLET, Tags.OUTLET))
    facets = np.concatenate([chute.facets(t) for t in tags])
    bc = fem.dirichletbc(PETSc.ScalarType(0), fem.locate_dofs_topological(V, 2, facets), V)
    A = fem_petsc.assemble_matrix(a, bcs=[bc])
    A.assemble()
    b = fem_petsc.assemble_vector(L)
    fem_petsc.apply_lifting(b, [a], [[bc]])
    b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
    fem_petsc.set_bc(b, [bc])
    periodic = PeriodicMap(V, 1.0, Lx=2.0 if periodic_ends else None)
    A_hat = periodic.reduce(A)
    b_hat, x_hat = periodic.fold(b, periodic.create_vector()), periodic.create_vector()
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A_hat)
    ksp.setType("cg")
    ksp.getPC().setType("hypre")
    ksp.setTolerances(rtol=1e-12)
    ksp.solve(b_hat, x_hat)
    assert ksp.getConvergedReason() > 0
    uh = fem.Function(V)
    periodic.expand(x_hat, uh)
    # P2 nodes on a (4n+1) × (2n+1) × (2n+1) lattice.  The images: the (4n+1)(2n+1) nodes
    # of y = Ly; with periodic ends those on x = Lx or y = Ly, (2n+1)[(4n+1)(2n+1) - 4n 2n].
    side = (4 * n + 1) * (2 * n + 1)
    images = (2 * n + 1) * (side - 4 * n * 2 * n) if periodic_ends else side
    assert periodic.size_global == V.dofmap.index_map.size_global - images
    error = comm.allreduce(fem.assemble_scalar(fem.form((uh - exact) ** 2 * ufl.dx)),
                           op=MPI.SUM)
    for obj in (ksp, A, A_hat, b, b_hat, x_hat):
        obj.destroy()
    return math.sqrt(error), uh


@pytest.mark.parallel
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_periodic_prolongation_converges_at_third_order_for_p2(comm):
    errors = [_poisson_error(n, comm)[0] for n in (3, 6, 12)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Measured: 2.84, 2.93 (errors 2.9e-2, 4.0e-3, 5.2e-4).
    assert rates.min() > 2.75 and errors[-1] < 1e-3


@pytest.mark.parallel
def test_periodic_values_match_across_the_sides(comm):
    _, uh = _poisson_error(3, comm)
    V = uh.function_space
    x = V.tabulate_dof_coordinates()
    n = V.dofmap.index_map.size_local
    # Gather (x, z, u) of the dofs on both sides, pair them by (x, z).
    sides = [np.concatenate(comm.allgather(np.column_stack([x[:n][s][:, [0, 2]],
                                                            uh.x.array[:n][s]])))
             for s in (np.abs(x[:n, 1]) < 1e-12, np.abs(x[:n, 1] - 1.0) < 1e-12)]
    order = [np.lexsort(np.round(s[:, 1::-1].T, 9)) for s in sides]
    y0, y1 = sides[0][order[0]], sides[1][order[1]]
    assert np.allclose(y0[:, :2], y1[:, :2], atol=1e-12)
    assert np.max(np.abs(y0[:, 2] - y1[:, 2])) < 1e-14
    assert np.ptp(y0[:, 2]) > 0.1  # not vacuous


def test_sides_that_do_not_match_are_refused():
    chute = build_chute(2.0, 1.0, 1.0, 2, 2, 1, comm=MPI.COMM_SELF)
    V = fem.FunctionSpace(chute.msh, ("Lagrange", 1))
    with pytest.raises(ValueError, match="periodic sides do not match"):
        PeriodicMap(V, 0.75)


@pytest.mark.parallel
def test_prolongation_periodic_in_x_and_y_converges_at_third_order_for_p2(comm):
    errors = [_poisson_error(n, comm, periodic_ends=True)[0] for n in (2, 4, 8)]
    rates = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Measured: 2.92, 2.87 (errors 1.6e-1, 2.1e-2, 2.9e-3).
    assert rates.min() > 2.75 and errors[-1] < 4e-3


@pytest.mark.parallel
def test_with_periodic_ends_the_corner_takes_the_value_of_the_origin(comm):
    _, uh = _poisson_error(2, comm, periodic_ends=True)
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


def test_periodic_case_refuses_odd_modes_in_one_message():
    with pytest.raises(ConfigError) as err:
        Case.from_dict({"mesh": {"sides": "periodic"},
                        "initial": {"amplitude": 0.1, "mode_y": 1},
                        "inlet": {"forcing": "mode", "forcing_mode": 3}})
    message = str(err.value)
    assert "initial.mode_y = 1" in message and "inlet.forcing_mode = 3" in message


def _case(**tables):
    base = {"mesh": {"Lx": 16.0, "Ly": 8.0, "nx": 4, "ny": 4, "nz": 4, "sides": "periodic"},
            "inlet": {"J0": 2.0, "column_cells": 64},
            "time": {"t_end": 8.0, "dt_initial": 0.2},
            "solver": {"stokes": "direct"}}
    for name, table in tables.items():
        base[name] = base.get(name, {}) | table
    return Case.from_dict(base)


@pytest.mark.parallel
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_periodic_uniform_layer_stays_uniform_and_carries_the_column_flux(comm):
    """ε = 0.  Walls forbid a transverse flux; periodic sides let the tetrahedra's cut
    (not mirror-symmetric in y) drive one at discretization level, of second order."""
    deviations = []
    for nz in (4, 8):
        sim = Simulation(_case(mesh={"nz": nz}), comm=comm)
        sim.run()
        f = sim.column_fields()
        deviations.append([np.abs(f["h"] / sim.h0 - 1).max(), np.abs(f["Jx"] / 2.0 - 1).max(),
                           np.abs(f["Jy"]).max() / 2.0])
        rec = sim.records[-1]
        assert abs(rec.Q_in / (2.0 * 8.0) - 1) < 1e-3
        assert abs(rec.Q_out / (2.0 * 8.0) - 1) < 1e-3
        assert sim.mass_error_max < 1e-12
    coarse, fine = np.array(deviations)
    # Measured: nz = 4: h 2.5e-4, Jx 4.6e-4, |Jy|/J0 5.4e-5; nz = 8: 6.8e-5, 1.3e-4, 1.2e-5.
    assert np.all(coarse < 1.5e-3) and np.all(fine < coarse / 3)


@pytest.mark.parallel
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_periodic_chute_conserves_mass_and_agrees_on_one_and_two_ranks(comm):
    case = _case(inlet={"eps": 0.05, "seed": 2, "correlation_time": 0.5},
                 initial={"amplitude": 0.05, "mode_x": 1, "mode_y": 2}, time={"t_end": 4.0})
    world = Simulation(case, comm=comm)
    world.run()
    assert world.mass_error_max < 1e-12 and world.step_count >= 8
    g = world.grid
    h = g.as_grid(world.surface.h)
    assert np.array_equal(h[0], h[-1])  # the image line carries its source's values
    assert np.ptp(h[:, 1:]) > 1e-3  # and h does vary across the chute
    alone = Simulation(case, comm=MPI.COMM_SELF)
    alone.run()
    assert world.step_count == alone.step_count
    assert np.max(np.abs(world.surface.h - alone.surface.h)) < 1e-10 * world.h0
    fw, fa = world.column_fields(), alone.column_fields()
    assert np.max(np.abs(fw["A"] - fa["A"])) < 1e-9


@pytest.mark.slow
@pytest.mark.serial
def test_periodic_transverse_growth_rate_against_the_reduced_dispersion_relation():
    """δ0 = 1.7, h0 = 1.9, αy = 0.5 (the walls test's state): the periodic chute one
    wavelength wide."""
    h0, delta, alpha_y = 1.9, 1.7, 0.5
    A0 = max(amplitude_roots(h0, delta))
    reduced = reduced_transverse_growth(0.1, h0=h0, A0=A0, delta0=delta, alpha_y=alpha_y)
    full = transverse_growth(0.1, "paper", h0=h0, delta0=delta, alpha_y=alpha_y, nz=4, ny=6,
                             amplitude=1e-3, t_end=60.0, dt_max=2.0, sides="periodic")
    assert full["sign_kept"] and full["lambda_change"] < 0.01 * full["lambda"]
    # Measured 0.014243 against 0.014934 (4.6 % below; walls, nz = 6, 12 cells per half
    # wavelength: 0.01431, 4.2 %).
    assert abs(full["lambda"] / reduced - 1) < 0.08


@pytest.mark.parallel
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_periodic_iterative_stokes_matches_the_direct_solve(comm):
    """The block preconditioner on the reduced nest: the MUMPS answer, in as many
    iterations as between walls (measured 58 periodic, 60 walls; 63 and 66 on a mesh
    twice as fine)."""
    fluxes, iterations = {}, {}
    for sides in ("walls", "periodic"):
        for solver in ("direct", "iterative"):
            case = _case(mesh={"sides": sides, "nx": 8}, inlet={"eps": 0.05, "seed": 2},
                         initial={"amplitude": 0.05, "mode_x": 1, "mode_y": 2},
                         solver={"stokes": solver, "rtol": 1e-10})
            sim = Simulation(case, comm=comm)
            iterations[sides, solver] = sim.solve_flow().iterations
            # Replicated column integrals of v: independent of the mesh partition, which
            # differs between two meshes built on several ranks.
            fluxes[sides, solver] = np.concatenate([sim.fluxes.Jx, sim.fluxes.Jy,
                                                    sim.fluxes.residual])
    for sides in ("walls", "periodic"):
        direct = fluxes[sides, "direct"]
        assert np.abs(fluxes[sides, "iterative"] - direct).max() < 1e-8 * np.abs(direct).max()
    assert iterations["periodic", "iterative"] <= 1.1 * iterations["walls", "iterative"]
    # The sides differ: the periodic flow crosses y = 0, where walls hold vy = 0.
    assert np.abs(fluxes["periodic", "direct"] - fluxes["walls", "direct"]).max() > 1e-4


def test_periodic_inlet_noise_is_periodic_and_normalized():
    from fullmodel.inlet import InletNoise

    noise = InletNoise(8.0, seed=3, modes=4, periodic=True)
    y = np.linspace(0, 8.0, 257)
    samples = np.array([noise(y, t) for t in np.linspace(0, 500, 5000, endpoint=False)])
    assert np.max(np.abs(samples[:, 0] - samples[:, -1])) < 1e-12
    assert abs(np.mean(samples[:, :-1] ** 2) - 1.0) < 0.1
    # The sines are in it: the signal is not even about y = Ly/2, as walls' modes are.
    assert np.max(np.abs(samples - samples[:, ::-1])) > 0.5
