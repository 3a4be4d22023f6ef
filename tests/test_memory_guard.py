"""The memory guard of the Stokes factorization (``solver.memory_fraction``,
``memory_limit_mb``, ``blr_fallback``): MUMPS gets a work-space limit per rank
(ICNTL(23)) and refuses exact factors that do not fit before it allocates them; the run
then stops with its checkpoint and a message instead of being killed by the OOM killer.

Measured with the probes behind these tests (one rank, 2026-12-17): on a 34 700-DOF
chute exact factors were refused at limits of 250 and 300 MB and accepted at 350 MB,
where they used 325 MB (INFOG(21)); MUMPS's estimate with its pivoting margin was
551 MB.  Block low-rank factors (tolerance 1e-4) of that chute needed 450 MB and stopped
*during* the factorization at 300-400 MB, inside the limit.  On a 1.1e5-DOF chute exact
factors were refused at 1400 MB and block low-rank ones accepted there (1070 MB used):
the fallback pays only where compression does."""

import h5py
import numpy as np
import pytest
from mpi4py import MPI

from common.memory import resident_mb, return_freed_memory
from fullmodel.case import Case
from fullmodel.output import RunOutput
from fullmodel.simulation import Simulation
from fullmodel.solvers.stokes_solver import FactorizationMemoryError, StokesSolver
from fullmodel.time_step import SimulationError


def _case(solver, output=None, **mesh):
    data = {"mesh": {"Lx": 16.0, "Ly": 8.0, "nx": 6, "ny": 3, "nz": 3, "sides": "periodic"}
            | mesh,
            "inlet": {"J0": 2.0, "eps": 0.05, "seed": 3, "column_cells": 48},
            "initial": {"amplitude": 0.05, "mode_y": 2},
            "time": {"t_end": 2.0, "dt_initial": 0.2},
            "solver": solver}
    if output is not None:
        data["output"] = {"directory": str(output), "checkpoint_interval": 1,
                          "xdmf_interval": 0.0}
    return Case.from_dict(data)


def test_the_guard_is_on_by_default_and_leaves_the_answer_unchanged():
    # step_rtol = 0: the solves to rtol make this short run refactorize (checked below)
    guarded = Simulation(_case({"step_rtol": 0.0}), comm=MPI.COMM_SELF)
    guarded.run()
    free = Simulation(_case({"memory_fraction": 0.0, "step_rtol": 0.0}), comm=MPI.COMM_SELF)
    free.run()
    assert guarded.stokes.factor_memory_limit_mb > 0 and free.stokes.factor_memory_limit_mb is None
    assert guarded.stokes.factorizations == free.stokes.factorizations
    # The limit only bounds MUMPS's work space: the same pivots, the same arithmetic.
    assert np.array_equal(guarded.surface.h, free.surface.h)
    assert np.array_equal(guarded.u.x.array, free.u.x.array)
    assert guarded.summary()["stokes_memory_fallbacks"] == 0
    # MUMPS gives its work space most of a limit (the first factorization here: about half
    # of a 10 GB limit, virtual); from the second on, the cap is the last one's estimate,
    # so a refactorization allocates what it would without a guard.
    assert guarded.stokes.factorizations >= 2
    allocated = [sim.stokes.ksp.getPC().getFactorMatrix().getMumpsInfog(18)
                 for sim in (guarded, free)]
    assert allocated[0] == allocated[1], allocated


def test_exact_factors_that_do_not_fit_are_refused_before_they_are_allocated():
    # 15 912 DOFs: MUMPS's estimate is 188 MB, a fresh factorization took 150 MB more.
    # dolfinx's assembly, so that the growth measured is the matrix and the analysis: the
    # vectorized refill keeps 52 MB of its own here (its element values and PETSc's COO
    # maps), which is not the factorization's.
    sim = Simulation(_case({"memory_limit_mb": 5.0, "blr_fallback": 0.0,
                            "operator_assembly": "dolfinx"}, sides="walls",
                           nx=16, ny=8, nz=4), comm=MPI.COMM_SELF)
    return_freed_memory()
    before = resident_mb()
    with pytest.raises(FactorizationMemoryError) as refused:
        sim.solve_flow()
    error = refused.value
    assert not error.compressed and error.limit_mb == 5.0 and error.estimate_mb > 100
    assert error.allocated_mb == 0  # MUMPS's count; and the process grew by the matrix
    assert resident_mb() - before < 0.5 * error.estimate_mb  # and the analysis only
    assert "exact factors" in str(error) and "5 MB per rank" in str(error)
    assert "solver.blr_tolerance" in str(error)  # the advice that applies
    assert sim.stokes.ksp is None  # nothing half-made is kept
    sim.stokes.memory_limit_mb = 0.0  # the same solver factors once the limit allows it
    assert sim.solve_flow().converged


def test_the_fallback_tries_compressed_factors_before_it_gives_up():
    sim = Simulation(_case({"memory_limit_mb": 5.0}), comm=MPI.COMM_SELF)  # fallback 1e-4
    with pytest.raises(FactorizationMemoryError) as refused:
        sim.solve_flow()
    assert sim.stokes.memory_fallbacks == 1
    assert sim.stokes.options["mat_mumps_icntl_35"] == 1
    assert sim.stokes.options["mat_mumps_cntl_7"] == 1e-4
    assert refused.value.compressed and "block low-rank factors" in str(refused.value)
    assert "solver.blr_tolerance" not in str(refused.value)


def test_a_refactorization_that_does_not_fit_stops_the_run_with_its_checkpoint(tmp_path):
    class Squeeze:
        """After step 3, leave the next factorization 5 MB (a node that filled up)."""

        def start(self, sim):
            pass

        def step(self, sim, record):
            if record.step == 3:
                sim.stokes.memory_limit_mb = 5.0

        def end(self, sim):
            pass

    out = tmp_path / "out"
    # Refactorize every step (the surface moves more than 1e-9 h0), no fallback.
    case = _case({"rebuild_surface_change": 1e-9, "blr_fallback": 0.0}, output=out)
    sim = Simulation(case, comm=MPI.COMM_SELF, observers=[RunOutput(out), Squeeze()])
    with pytest.raises(SimulationError) as stopped:
        sim.run()
    message = str(stopped.value)
    assert "factorization refused" in message and "memory guard" in message
    assert "step 3" in message and "checkpoint" in message
    assert sim.step_count == 3
    with h5py.File(out / "checkpoint.h5", "r") as f:
        assert f.attrs["step"] == 3 and f.attrs["complete"]
        assert np.allclose(f["h"][:].max(), sim.surface.h.max())


def test_a_final_flow_that_does_not_fit_stops_the_run_cleanly(tmp_path):
    """The run's last flow (solved for the observers after the last step) is guarded too:
    the same clean stop, not an exception from the output's end."""

    class SqueezeAtTheEnd:
        def start(self, sim):
            pass

        def step(self, sim, record):
            if sim.t >= sim.case.time.t_end * (1 - 1e-12):
                sim.stokes.memory_limit_mb = 5.0
                sim.stokes._rebuild_next = "requested"  # the final flow refactorizes

        def end(self, sim):
            pass

    out = tmp_path / "out"
    case = _case({"blr_fallback": 0.0}, output=out)
    sim = Simulation(case, comm=MPI.COMM_SELF, observers=[RunOutput(out), SqueezeAtTheEnd()])
    with pytest.raises(SimulationError, match="Stokes failed at the end") as stopped:
        sim.run()
    assert "memory guard" in str(stopped.value)
    with h5py.File(out / "checkpoint.h5", "r") as f:
        assert f.attrs["step"] == sim.step_count and f.attrs["complete"]


def test_bad_guard_settings_are_refused():
    sim = Simulation(_case({}), comm=MPI.COMM_SELF)
    for kwargs in ({"memory_fraction": 1.5}, {"memory_limit_mb": -1.0}, {"blr_fallback": -1}):
        with pytest.raises(ValueError):
            StokesSolver(sim.V, sim.Q, sim.stokes.a, sim.stokes.L, sim.stokes.bcs,
                         sim.constants.eta, method="factored", **kwargs)
    with pytest.raises(Exception, match="memory_fraction"):
        _case({"memory_fraction": 2.0})


@pytest.mark.parallel
def test_the_guard_decides_alike_on_every_rank(comm):
    sim = Simulation(_case({"memory_limit_mb": 5.0, "blr_fallback": 0.0}), comm=comm)
    with pytest.raises(FactorizationMemoryError):
        sim.solve_flow()
    guarded = Simulation(_case({}), comm=comm)
    guarded.solve_flow()
    limits = comm.allgather(guarded.stokes.factor_memory_limit_mb)
    assert limits[0] > 0 and all(limit == limits[0] for limit in limits)


@pytest.mark.parametrize("sides", ["walls", "periodic"])
def test_a_closed_simulation_gives_its_solvers_memory_back(sides):
    """Simulation.close() frees the PETSc objects of both solvers: dropping the object
    alone left 12 MB (dolfinx's assembly) and 43 MB (the vectorized refill) per
    simulation behind on the default case, measured 2026-12-17 (one rank)."""
    def one():
        sim = Simulation(_case({}, sides=sides, nx=12, ny=6, nz=4), comm=MPI.COMM_SELF)
        sim.advance(1e30)
        assert sim.stokes.operator_assembly == "vectorized"
        sim.close()
        return_freed_memory()
        return resident_mb()

    one()  # the JIT and the first allocations
    start = one()
    for _ in range(3):
        end = one()
    assert (end - start) / 3 < 3.0, (start, end)
