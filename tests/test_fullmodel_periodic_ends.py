"""Periodic ends (``mesh.ends = "periodic"``): x = Lx identified with x = 0 as well.

The case's refusals; the uniform flowing layer against its column state; the transverse
damping's rates; and the temporal growth of the box's transverse mode against the exact
linear theory (``fullmodel.stability.transverse_growth``), on one and two ranks.  The
prolongation periodic in x and y against a manufactured solution:
``tests/test_fullmodel_periodic.py``.

Measured (serial; report point with Gn = 0.35, Ly = 19.76 = 2π/ky_max, Lx = 4, nx = 2,
nz = 4, a = 1e-3, λ fitted over 20 ≤ t ≤ 60): exact λ = 0.0182553; ny = 8: 0.0181773
(-4.3e-3), ny = 16: 0.0182559 (+3.5e-5), ny = 32: 0.0182597 (+2.4e-4: the other
errors, nz = 4 and the time step, below 1e-3 from ny = 16 on).
"""

import numpy as np
import pytest
from mpi4py import MPI

from common.records import ConfigError
from fullmodel import stability
from fullmodel.case import Case
from fullmodel.simulation import Simulation
from fullmodel.surface import ColumnGrid
from geometry import build_chute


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
