"""Starting a run from another run's checkpoint, on another mesh of the same chute
(``fullmodel/remesh.py``): exact for what the old spaces hold, second (h) and third (ρ)
order otherwise, and refused with a clear message when the chutes differ."""

import json

import numpy as np
import pytest
from mpi4py import MPI

from fullmodel.case import Case
from fullmodel.cli import main
from fullmodel.remesh import (
    RemeshError,
    lattice_points,
    read_checkpoint_onto,
    start_from_checkpoint,
)
from fullmodel.simulation import Simulation

pytestmark = pytest.mark.slow  # several small 3D simulations set up (no steps but one run)

LX, LY = 12.0, 6.0


def case_of(nx, ny, nz, *, sides="periodic", ends="inflow", **mesh):
    table = {"mesh": {"Lx": LX, "Ly": LY, "nx": nx, "ny": ny, "nz": nz, "sides": sides,
                      "ends": ends, **mesh},
             "inlet": {"J0": 2.0, "eps": 0.05, "seed": 5},
             "time": {"t_end": 1.0, "dt_initial": 0.2},
             "solver": {"stokes": "direct"}}
    if ends == "walls":
        table["initial"] = {"h0": 2.5}
        del table["inlet"]
    return Case.from_dict(table)


def flat_points(sim):
    c = sim.chute
    return lattice_points(sim.rho_keys, c.nx, c.ny, c.Lx, c.Ly, c.levels, sim.h0)


def set_state(sim, h_of, rho_of):
    """h/h0 and ρ of analytic functions of (x, y) and (x, y, ζ); the inlet columns h0."""
    g = sim.grid
    h = sim.h0 * h_of(g.x, g.y)
    h[sim.surface.fixed] = sim.h0
    sim.surface.h = h
    sim.move_mesh(h)
    p = flat_points(sim)
    sim.rho.x.array[:] = rho_of(p[:, 0], p[:, 1], p[:, 2] / sim.h0)
    sim.rho.x.scatter_forward()


def transfer_errors(old_case, new_case, h_of, rho_of, path, comm):
    """Max errors of h and ρ on the new mesh after a transfer from the old one."""
    old = Simulation(old_case, comm=comm)
    set_state(old, h_of, rho_of)
    old.t, old.step_count = 7.5, 11
    old.write_checkpoint(path)
    new = Simulation(new_case, comm=comm)
    report = read_checkpoint_onto(new, path)
    g = new.grid
    h_exact = new.h0 * h_of(g.x, g.y)
    h_exact[new.surface.fixed] = new.h0
    p = flat_points(new)
    n_owned = new.Vrho.dofmap.index_map.size_local
    rho_exact = rho_of(p[:, 0], p[:, 1], p[:, 2] / new.h0)
    e_rho = np.max(np.abs(new.rho.x.array[:n_owned] - rho_exact[:n_owned]), initial=0.0)
    e_rho = comm.allreduce(e_rho, op=MPI.MAX)
    return float(np.max(np.abs(new.surface.h - h_exact))), e_rho, new, report


@pytest.mark.parallel
def test_transfer_is_exact_for_linear_h_and_quadratic_rho(shared_tmp, comm):
    """h linear in (x, y) and ρ quadratic in (x, y, ζ) are held exactly by the old P1 and
    P2 spaces: on another mesh (every mesh key changed) they come out to round-off."""
    def h_of(x, y):
        return 1 + 0.05 * x / LX - 0.04 * y / LY

    def rho_of(x, y, zeta):
        return (0.2 + 0.1 * x / LX + 0.05 * (y / LY) ** 2 + 0.3 * zeta ** 2
                - 0.1 * (x / LX) * zeta + 0.07 * (x / LX) * (y / LY))

    old = case_of(3, 2, 2, sides="walls", ends="walls")
    new = case_of(5, 3, 3, sides="walls", ends="walls", grading=1.5, diagonal="left")
    e_h, e_rho, sim, report = transfer_errors(old, new, h_of, rho_of,
                                              shared_tmp / "exact.h5", comm)
    assert e_h < 1e-12 and e_rho < 1e-12
    assert (sim.t, sim.step_count) == (7.5, 11)
    assert sim.ab2.previous is None  # the old grid's history is dropped
    # a linear h: the P1 integral is exact on both meshes
    assert abs(report["mass_change_relative"]) < 1e-13
    assert report["old_mesh"]["nx"] == 3 and report["new_mesh"]["diagonal"] == "left"


@pytest.mark.parallel
def test_transfer_converges_at_the_interpolation_orders(shared_tmp, comm):
    """Smooth periodic fields from two coarse meshes onto one finer mesh: the max errors
    fall as Δ² for h (P1) and Δ³ for ρ (P2)."""
    def h_of(x, y):
        return 1 + 0.1 * np.sin(2 * np.pi * y / LY) * np.sin(np.pi * x / LX)

    def rho_of(x, y, zeta):
        return 0.3 + 0.1 * np.sin(2 * np.pi * y / LY + 1.0) * np.cos(x / 3) * np.exp(zeta)

    target = case_of(15, 15, 5)
    errors = []
    for n in (4, 8):
        e_h, e_rho, _, _ = transfer_errors(case_of(n, n, n // 2), target, h_of, rho_of,
                                           shared_tmp / f"rate_{n}.h5", comm)
        errors.append((e_h, e_rho))
    rate_h = np.log2(errors[0][0] / errors[1][0])
    rate_rho = np.log2(errors[0][1] / errors[1][1])
    assert rate_h > 1.7, errors
    assert rate_rho > 2.6, errors


def test_start_from_the_same_mesh_reads_the_checkpoint_as_it_is(tmp_path):
    case = case_of(3, 2, 2)
    ref = Simulation(case, comm=MPI.COMM_SELF)
    for _ in range(2):
        ref.advance()
    ref.write_checkpoint(tmp_path / "checkpoint.h5")
    again = Simulation(case, comm=MPI.COMM_SELF)
    report = start_from_checkpoint(again, tmp_path / "checkpoint.h5")
    assert report["interpolated"] is False
    assert np.array_equal(again.surface.h, ref.surface.h)
    assert np.array_equal(again.rho.x.array, ref.rho.x.array)
    assert again.ab2.previous is not None  # the same grid: the history is kept
    assert again.last_checkpoint is None  # the new run's checkpoints are its own
    # forced through the interpolation, the same mesh gives the same state to round-off
    forced = Simulation(case, comm=MPI.COMM_SELF)
    read_checkpoint_onto(forced, tmp_path / "checkpoint.h5")
    assert np.max(np.abs(forced.surface.h - ref.surface.h)) < 1e-12
    assert np.max(np.abs(forced.rho.x.array - ref.rho.x.array)) < 1e-12


def test_another_chute_is_refused_with_the_key_that_differs(tmp_path):
    sim = Simulation(case_of(3, 2, 2), comm=MPI.COMM_SELF)
    sim.write_checkpoint(tmp_path / "checkpoint.h5")
    other = Simulation(Case.from_dict(case_of(3, 2, 2).to_dict()
                                      | {"mesh": case_of(3, 2, 2, Ly=8.0).mesh.to_dict()}),
                       comm=MPI.COMM_SELF)
    with pytest.raises(RemeshError, match="mesh.Ly = 6.0"):
        read_checkpoint_onto(other, tmp_path / "checkpoint.h5")


def test_run_start_from_onto_a_finer_mesh(tmp_path, capsys):
    """The command line: a coarse run's checkpoint starts a run on a mesh twice as fine
    in y; the summary says where it started; --restart with --start-from is refused."""
    coarse = tmp_path / "coarse.toml"
    fine = tmp_path / "fine.toml"
    text = ('[mesh]\nLx = 12.0\nLy = 6.0\nnx = 3\nny = {ny}\nnz = 2\nsides = "periodic"\n'
            '[inlet]\nJ0 = 2.0\neps = 0.05\nseed = 2\n[time]\nt_end = {t_end}\n'
            'dt_initial = 0.2\n[solver]\nstokes = "direct"\n[output]\ndirectory = "{d}"\n'
            'xdmf_interval = 0.0\n')
    coarse.write_text(text.format(ny=2, t_end=0.6, d=tmp_path / "coarse"))
    fine.write_text(text.format(ny=4, t_end=1.2, d=tmp_path / "fine"))
    assert main(["run", str(coarse)]) == 0
    capsys.readouterr()
    ckpt = tmp_path / "coarse" / "checkpoint.h5"
    assert main(["run", str(fine), "--start-from", str(ckpt)]) == 0
    summary = json.loads(capsys.readouterr().out)
    start = summary["started_from"]
    assert start["interpolated"] is True and start["t"] == pytest.approx(0.6)
    assert start["old_mesh"]["ny"] == 2 and start["new_mesh"]["ny"] == 4
    assert summary["t"] == pytest.approx(1.2) and summary["mass_error_max"] < 1e-10
    assert main(["run", str(fine), "--start-from", str(ckpt), "--restart"]) == 2
    assert "give one of them" in capsys.readouterr().err
    assert main(["run", str(fine), "--start-from", str(tmp_path / "none.h5"),
                 "--overwrite"]) == 2
