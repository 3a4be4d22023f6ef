"""Solver layer of the full model: convergence records and the Stokes linear solvers."""

from fullmodel.solvers.records import SolveRecord, SolverError, check, record_from_ksp
from fullmodel.solvers.stokes_solver import (
    METHODS,
    StokesSolver,
    default_options,
    rigid_body_modes,
    stokes_block_forms,
)

__all__ = [
    "METHODS",
    "SolveRecord",
    "SolverError",
    "StokesSolver",
    "check",
    "default_options",
    "record_from_ksp",
    "rigid_body_modes",
    "stokes_block_forms",
]
