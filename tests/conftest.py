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


def pytest_collection_modifyitems(config, items):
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
