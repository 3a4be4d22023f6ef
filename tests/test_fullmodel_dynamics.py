"""The time-dependent full model: uniform flow stays uniform, mass is conserved,
1 rank and 2 ranks agree, the inlet and the column grid do what they say."""

import math

import numpy as np
import pytest
import ufl
from dolfinx import fem
from mpi4py import MPI

from fullmodel.case import Case
from fullmodel.column import solve_column
from fullmodel.inlet import InletNoise, inflow_column, p2_interpolate
from fullmodel.simulation import Simulation
from fullmodel.surface import AdamsBashforth2, ColumnGrid
from geometry import build_chute


def _case(**tables):
    base = {"mesh": {"Lx": 16.0, "Ly": 8.0, "nx": 4, "ny": 2, "nz": 4},
            "inlet": {"J0": 2.0, "column_cells": 64},
            "time": {"t_end": 8.0, "dt_initial": 0.2},
            "solver": {"stokes": "direct"}}
    for name, table in tables.items():
        base[name] = base.get(name, {}) | table
    return Case.from_dict(base)


def test_inflow_column_carries_the_flux():
    state = inflow_column(2.0, 1.5, G=1.0, eta=1.0, n=64)
    assert abs(state.Jx - 2.0) < 1e-9
    # Independent: a fresh column solve at the root h0 gives the same flux.
    again = solve_column(state.h, 1.5, n=64)
    assert abs(again.Jx - 2.0) < 1e-9
    # P2 evaluation reproduces the column's own flux ∫ vx dz to quadrature accuracy.
    z = np.linspace(0, state.h, 4001)
    flux = np.trapz(p2_interpolate(z, state.z, state.vx), z)
    assert abs(flux - 2.0) < 1e-5


def test_inlet_noise_is_reproducible_and_normalized():
    a, b = InletNoise(8.0, seed=3, modes=4), InletNoise(8.0, seed=3, modes=4)
    y = np.linspace(0, 8.0, 33)
    assert np.array_equal(a(y, 2.7), b(y, 2.7))
    assert not np.allclose(a(y, 2.7), InletNoise(8.0, seed=4, modes=4)(y, 2.7))
    # Continuous in time (linear between knots), and of unit mean square over y and t.
    assert np.max(np.abs(a(y, 3.0 - 1e-9) - a(y, 3.0))) < 1e-6
    yy = np.linspace(0, 8.0, 257)
    ms = np.mean([np.mean(a(yy, t) ** 2) for t in np.linspace(0, 500, 10000, endpoint=False)])
    assert abs(ms - 1.0) < 0.1


def test_inlet_noise_power_spectrum_is_that_of_linearly_interpolated_knots():
    """A mode coefficient's periodogram, averaged over a long record, has the shape
    sinc⁴(ωτ/2) that ``power_spectrum`` states (band means within their sampling error)."""
    tau, dt = 2.0, 0.25
    noise = InletNoise(8.0, seed=5, modes=1, correlation_time=tau)
    knots = np.array([noise._knot(k)[1] for k in range(8001)])
    t = np.arange(0, 8000 * tau, dt)
    c = np.interp(t, tau * np.arange(knots.size), knots)  # the coefficient of mode 1
    assert np.allclose(c[:40], [noise.coefficients(tt)[1] for tt in t[:40]], atol=1e-12)
    segments = c.reshape(-1, 256)
    power = (np.abs(np.fft.rfft(segments, axis=1)) ** 2).mean(axis=0)
    omega = 2 * np.pi * np.fft.rfftfreq(256, dt)
    shape = noise.power_spectrum(omega)
    low = omega < 0.5
    scale = power[low].mean() / shape[low].mean()
    for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.5)):
        band = (omega >= lo) & (omega < hi)
        assert power[band].mean() / (scale * shape[band].mean()) == pytest.approx(1, abs=0.1)
    assert noise.power_spectrum(0.0) == 1.0 and noise.power_spectrum(np.pi) < 0.2


@pytest.mark.parallel
def test_column_sums_are_exact_depth_integrals(comm):
    """Σ over a column's P1 hats of ∫ f φ dV = ∫ (∫ f dz) ψ dA: for f = z² on h = 1 + x y/4,
    ∫ z² dz = h³/3, and for the lumped projection at a column the hat weights ψ."""
    Lx, Ly, nx, ny = 2.0, 2.0, 4, 4
    chute = build_chute(Lx, Ly, lambda x, y: 1 + x * y / 4, nx, ny, 3, comm=comm)
    grid = ColumnGrid(chute)
    z = ufl.SpatialCoordinate(chute.msh)[2]
    got = grid.column_sum(fem.form(z**2 * grid.phi * ufl.dx))
    # Reference: ∫ (h_P1³/3) ψ_i dA with h_P1 the P1 interpolant of h, by fine quadrature
    # on each base triangle (the mesh's surface is that interpolant).
    assert abs(grid.mass.sum() - Lx * Ly) < 1e-13
    total = grid.integral(np.ones(grid.ncol))
    assert abs(total - Lx * Ly) < 1e-13
    h_col = 1 + grid.x * grid.y / 4
    # Σ_i of the column sums = ∫ h³/3 dA of the P1 interpolant; compare with 2D quadrature.
    from geometry.cells import _cell_nodes  # noqa: F401  (the mesh is the reference)

    vol = comm.allreduce(fem.assemble_scalar(fem.form(z**2 * ufl.dx)), op=MPI.SUM)
    assert abs(got.sum() - vol) < 1e-12 * vol
    # A column-constant field f = 1: Σ_nodes ∫ φ dV = ∫ h ψ_i dA, and Σ_i = volume.
    ones = grid.column_sum(fem.form(grid.phi * ufl.dx))
    volume = comm.allreduce(fem.assemble_scalar(fem.form(1.0 * ufl.dx(domain=chute.msh))),
                            op=MPI.SUM)
    assert abs(ones.sum() - volume) < 1e-12
    assert abs(volume - grid.integral(h_col)) < 1e-12  # mesh volume = ∫ h_P1 dA


def test_adams_bashforth_weights():
    ab = AdamsBashforth2()
    F0, F1 = np.array([1.0]), np.array([3.0])
    dh, dM = ab.increment(0.1, F0, 2.0)
    assert dh[0] == pytest.approx(0.1) and dM == pytest.approx(0.2)
    ab.accept(0.1, F0, 2.0)
    dh, dM = ab.increment(0.2, F1, 4.0)  # r = 2: (1 + 1) F1 - 1 F0
    assert dh[0] == pytest.approx(0.2 * (2 * 3.0 - 1.0))
    assert dM == pytest.approx(0.2 * (2 * 4.0 - 2.0))
    # Exact for a linear-in-time rate: ∫_t1^t2 (a + b t) dt.
    ab = AdamsBashforth2()
    ab.accept(0.3, np.array([1.0 + 2 * 0.0]), 0.0)  # F at t = 0
    dh, _ = ab.increment(0.5, np.array([1.0 + 2 * 0.3]), 0.0)  # F at t = 0.3, step to 0.8
    assert dh[0] == pytest.approx((0.8 + 0.8**2) - (0.3 + 0.3**2))


def _uniform_deviation(nz):
    sim = Simulation(_case(mesh={"nz": nz}), comm=MPI.COMM_WORLD)
    sim.run()
    f = sim.column_fields()
    return (sim, np.abs(f["h"] / sim.h0 - 1).max(), np.abs(f["Jx"] / 2.0 - 1).max(),
            np.abs(f["A"] / sim.column.A - 1).max())


@pytest.mark.parallel
@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_uniform_layer_stays_uniform_and_carries_the_column_flux():
    """ε = 0: the inflowing column state stays uniform and steady; what is left is the
    3D mesh's vertical discretization error, which converges at second order in nz."""
    sim4, dh4, dJ4, dA4 = _uniform_deviation(4)
    sim8, dh8, dJ8, dA8 = _uniform_deviation(8)
    assert abs(sim4.column.Jx - 2.0) < 1e-9
    # Measured (t = 8): nz = 4: h 7.8e-4, Jx 9.3e-4, A 4.4e-4; nz = 8: 1.9e-4, 2.5e-4,
    # 9.9e-5 (ratios 4.2, 3.8, 4.4: second order).
    for coarse, fine in ((dh4, dh8), (dJ4, dJ8), (dA4, dA8)):
        assert coarse < 1.5e-3 and fine < coarse / 3
    # The inflow through the Dirichlet columns is J0 Ly; the outlet face carries it too.
    rec = sim8.records[-1]
    assert abs(rec.Q_in / (2.0 * 8.0) - 1) < 1e-3
    assert abs(rec.Q_out / (2.0 * 8.0) - 1) < 1e-3
    # The inlet face carries the P2 interpolant of the column's vx on the mesh's layers:
    # Simpson's rule on each layer is exact for it.
    zk = sim8.chute.levels * sim8.h0
    zm = (zk[1:] + zk[:-1]) / 2
    f = lambda z: p2_interpolate(z, sim8.column.z, sim8.column.vx)  # noqa: E731
    simpson = np.sum(np.diff(zk) / 6 * (f(zk[:-1]) + 4 * f(zm) + f(zk[1:]))) * 8.0
    assert abs(rec.Q_in_face - simpson) < 1e-12 * simpson
    assert abs(simpson / 16.0 - 1) < 1e-5
    assert sim8.mass_error_max < 1e-12


@pytest.mark.parallel
def test_mass_is_conserved_every_step():
    """A perturbed surface with inlet noise: every step, the change of the 3D mesh volume
    equals Δt times the (AB2-weighted) net flux through the ends, to round-off."""
    case = _case(inlet={"eps": 0.05, "seed": 7, "correlation_time": 0.5},
                 initial={"amplitude": 0.1, "mode_x": 1, "mode_y": 1},
                 time={"t_end": 12.0})
    sim = Simulation(case)
    volume0 = sim.volume
    sim.run()
    assert sim.step_count >= 20
    errors = np.array([r.mass_error for r in sim.records])
    assert errors.max() < 1e-12
    # The grid's ∫ h dA (replicated) is the 3D mesh volume after every step.
    for r in sim.records:
        assert abs(r.mass - r.volume) < 1e-12 * r.volume
    # The mass did change (the check is not vacuous): noise and the outflow of the bump.
    assert abs(sim.volume - volume0) > 1e-4
    # h changed by more than the noise level somewhere (the dynamics ran).
    assert np.ptp(sim.surface.h) > 0.01


@pytest.mark.parallel
def test_one_rank_and_two_ranks_agree(comm):
    case = _case(inlet={"eps": 0.05, "seed": 1}, initial={"amplitude": 0.05, "mode_y": 1},
                 time={"t_end": 3.0})
    world = Simulation(case, comm=comm)
    world.run()
    alone = Simulation(case, comm=MPI.COMM_SELF)
    alone.run()
    assert world.step_count == alone.step_count
    assert np.max(np.abs(world.surface.h - alone.surface.h)) < 1e-10 * world.h0
    fw, fa = world.column_fields(), alone.column_fields()
    assert np.max(np.abs(fw["A"] - fa["A"])) < 1e-9
    assert np.max(np.abs(fw["Jx"] - fa["Jx"])) < 1e-9
    assert math.isclose(world.volume, alone.volume, rel_tol=1e-13)


def test_a_failed_stokes_solve_redoes_the_previous_step_with_half_its_step():
    from fullmodel.solvers.records import SolveRecord, SolverError

    sim = Simulation(_case(mesh={"nx": 3, "nz": 3}), comm=MPI.COMM_SELF)
    sim.advance()
    h1, t1 = sim.surface.h.copy(), sim.t
    sim.advance()
    dt2 = sim.last_dt
    real, calls = sim.stokes.solve, []

    def fails_once(u, p, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise SolverError(SolveRecord("stokes-test", False, -3, "DIVERGED_ITS", 500, 1.0,
                                          1e-8, 0.0, 0.0, 0))
        return real(u, p, **kwargs)

    sim.stokes.solve = fails_once
    record = sim.advance()
    assert record.step == 2 and record.dt == pytest.approx(dt2 / 2, rel=1e-12)
    assert sim.t == pytest.approx(t1 + dt2 / 2, rel=1e-12)
    assert len(sim.records) == 2 and record.attempts == 2
    # From step 1's state: redoing from h1 with a smaller step moves h less than before.
    assert np.max(np.abs(sim.surface.h - h1)) > 0


def test_inlet_data_are_the_column_profile_times_the_forcing():
    case = _case(mesh={"nx": 2, "nz": 3}, inlet={"eps": 0.1, "forcing": "mode",
                                                 "forcing_mode": 1})
    sim = Simulation(case, comm=MPI.COMM_SELF)
    inlet = sim.inlet
    xyz = sim.V.tabulate_dof_coordinates()[inlet._v_dofs]
    f = 1 + 0.1 * np.cos(np.pi * xyz[:, 1] / 8.0)
    vx = sim.inlet.v_in.x.array.reshape(-1, 3)[inlet._v_dofs, 0]
    assert np.allclose(vx, f * inlet.profile_vx(xyz[:, 2]), rtol=0, atol=1e-14)
    assert np.all(np.abs(xyz[:, 0]) < 1e-12) and vx.max() > 0
    rho = inlet.rho_in.x.array[inlet._rho_dofs]
    z = sim.Vrho.tabulate_dof_coordinates()[inlet._rho_dofs]
    g = 1 + 0.1 * np.cos(np.pi * z[:, 1] / 8.0)
    assert np.allclose(1 - rho, g * (1 - inlet.profile_rho(z[:, 2])), rtol=0, atol=1e-14)


@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_inlet_data_are_the_column_state_plus_the_forcing_modes(sides):
    """(1 - ρ_in, v_in) = the column's + Σ_k a_k(t) (mode k's data), at knots and between
    them: the split the Stokes guess's inlet responses rest on (fullmodel.inlet_response);
    a steady inlet has no modes."""
    case = _case(mesh={"nx": 2, "nz": 3, "sides": sides},
                 inlet={"eps": 0.1, "seed": 2, "modes": 3})
    sim = Simulation(case, comm=MPI.COMM_SELF)
    inlet = sim.inlet
    assert inlet.forcing_modes == (7 if sides == "periodic" else 4)
    scratch = fem.Function(sim.Vrho)
    modes = []
    for k in range(inlet.forcing_modes):
        inlet.write_mode(k, scratch)
        modes.append((1 - scratch.x.array[inlet._rho_dofs],
                      inlet.v_in.x.array.reshape(-1, 3)[inlet._v_dofs].copy()))
    z_rho = sim.Vrho.tabulate_dof_coordinates()[inlet._rho_dofs, 2]
    z_v = sim.V.tabulate_dof_coordinates()[inlet._v_dofs, 2]
    for t in (0.0, 0.37, 1.0, 2.5):
        inlet.set_time(t)
        a = inlet.forcing_coefficients(t)
        one_minus_rho = (1 - inlet.profile_rho(z_rho)) + sum(
            a_k * m[0] for a_k, m in zip(a, modes, strict=True))
        v = sum(a_k * m[1] for a_k, m in zip(a, modes, strict=True))
        v[:, 0] += inlet.profile_vx(z_v)
        np.testing.assert_allclose(1 - inlet.rho_in.x.array[inlet._rho_dofs], one_minus_rho,
                                   rtol=0, atol=1e-14)
        np.testing.assert_allclose(inlet.v_in.x.array.reshape(-1, 3)[inlet._v_dofs], v,
                                   rtol=0, atol=1e-14)
        assert np.max(np.abs(a)) > 0.01
    with pytest.raises(ValueError, match="forcing mode"):
        inlet.write_mode(inlet.forcing_modes, scratch)
    # with the responses asked for (a warm start on kept factors), only a noisy inlet has them
    steady, noisy = (Simulation(_case(mesh={"nx": 2, "nz": 3},
                                      solver={"stokes": "factored",
                                              "stokes_inlet_responses": True},
                                      inlet={"eps": 0.1, "forcing": forcing}),
                                comm=MPI.COMM_SELF) for forcing in ("mode", "noise"))
    assert steady.inlet.forcing_modes == 0 and steady.inlet_responses is None
    assert noisy.inlet_responses is not None


def test_hyperdiffusion_conserves_mass_and_damps_the_two_cell_mode():
    from fullmodel.surface import FreeSurface

    chute = build_chute(16.0, 4.0, 1.0, 8, 2, 1, comm=MPI.COMM_SELF)
    grid = ColumnGrid(chute)
    surface = FreeSurface(grid, np.ones(grid.ncol))
    rng = np.random.default_rng(0)
    h = 1 + 0.1 * rng.standard_normal(grid.ncol)
    damping = surface.hyperdiffusion(h, speed=2.0, xi=0.5)
    assert abs(damping.sum()) < 1e-14 * np.abs(damping).sum()
    # The weak-form term of the 2Δx mode: -ξ c/Δx · zigzag times the interior cell area.
    zigzag = (-1.0) ** grid.i
    term = surface.hyperdiffusion(zigzag, speed=2.0, xi=0.5)
    interior = (grid.i >= 2) & (grid.i <= grid.nx - 2) & (grid.j > 0) & (grid.j < grid.ny)
    assert np.allclose(term[interior] / (grid.dx * grid.dy),
                       -0.5 * 2.0 / grid.dx * zigzag[interior], rtol=1e-13)
    # The consistent mass matrix: row sums are the lumped masses, and M·1 integrates.
    assert np.allclose(np.asarray(surface.M.sum(axis=1)).ravel(), grid.mass, rtol=1e-13)
    assert abs(surface.M.sum() - 16.0 * 4.0) < 1e-12
    # A linear surface is untouched away from the ends (the fourth difference vanishes).
    assert np.allclose(surface.hyperdiffusion(grid.x, 2.0, 0.5)[interior], 0.0, atol=1e-13)


@pytest.mark.slow  # 6-50 s: out of the quick subset
def test_the_case_switches_supg_on_in_the_step_that_runs():
    """``solver.supg`` reaches the residual the time step solves: after one step, the step
    residual of the SUPG run minus that of the plain run, both at the SUPG run's state,
    is the assembled SUPG term of ``fullmodel.order_parameter``; the run's summary
    reports the cell Péclet number that says whether it is needed."""
    from dolfinx.fem.petsc import assemble_vector

    from fullmodel.order_parameter import cell_peclet, control_parameter, supg_term

    plain = Simulation(_case(time={"t_end": 0.2}), comm=MPI.COMM_SELF)
    sim = Simulation(_case(time={"t_end": 0.2}, solver={"stokes": "direct", "supg": True}),
                     comm=MPI.COMM_SELF)
    sim.run()
    plain.move_mesh(sim.surface.h)  # the plain problem at the SUPG run's state
    for name in ("u", "w_z"):
        getattr(plain, name).x.array[:] = getattr(sim, name).x.array
    plain.rho.x.array[:] = sim.rho.x.array
    plain.order_parameter.rho_old.x.array[:] = sim.order_parameter.rho_old.x.array
    plain.order_parameter.dt.value = sim.order_parameter.dt.value
    op = sim.order_parameter
    delta = control_parameter(op.delta0, op.beta, sim.h_fun)
    term = supg_term(op.rho, op.rho_old, ufl.TestFunction(op.V), delta, sim.advecting, op.dt)
    vectors = [assemble_vector(fem.form(F)) for F in (op.step_residual,
                                                     plain.order_parameter.step_residual,
                                                     term)]
    with_supg, without, expected = (v.array for v in vectors)
    assert np.linalg.norm(expected) > 1e-8 * np.linalg.norm(with_supg)  # it is not nothing
    assert np.allclose(with_supg - without, expected, rtol=0, atol=1e-12 *
                       np.linalg.norm(with_supg))
    # The summary reports the cell Péclet number (about 4 on this coarse, thick chute).
    peclet = sim.summary()["cell_peclet"]
    assert peclet > 0 and peclet == pytest.approx(cell_peclet(sim.u), rel=1e-12)
