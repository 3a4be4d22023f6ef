"""MPI-safe test layer.

Every test runs serially; tests marked ``parallel`` run again under
``mpirun -n 2`` (see ``.ci/tests``).  PETSc objects are destroyed
collectively, so each test ends with ``gc.collect(); comm.Barrier()``.
"""

import gc
import os
import pathlib
import tempfile

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("CHUTEFLOW_SHORT", "1")


def _comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


# Slow tests of tests/test_stokes_solver.py, marked here rather than in the file while the
# Stokes tests are being reworked on another branch (move the marks there afterwards).
SLOW_ELSEWHERE = {"test_stokes_solver.py::test_manufactured_convergence_rates",
                  "test_stokes_solver.py::test_iterations_bounded_under_refinement"}


@pytest.hookimpl(tryfirst=True)  # the marks are in place before -m selects
def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.nodeid.split("/")[-1].split("[")[0] in SLOW_ELSEWHERE:
            item.add_marker(pytest.mark.slow)
    if _comm().size == 1:
        return
    skip = pytest.mark.skip(reason="serial-only test; run without mpirun")
    for item in items:
        if "serial" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(autouse=True)
def _collective_teardown():
    yield
    gc.collect()
    _comm().Barrier()


@pytest.fixture
def comm():
    return _comm()


@pytest.fixture
def shared_tmp(comm):
    """A temporary directory that every rank sees (created on rank 0, broadcast)."""
    path = tempfile.mkdtemp(prefix="chuteflow-") if comm.rank == 0 else None
    path = pathlib.Path(comm.bcast(path, root=0))
    yield path
    comm.Barrier()
    if comm.rank == 0:
        import shutil

        shutil.rmtree(path, ignore_errors=True)
