"""Convergence records of linear and nonlinear solves.

Every solve returns a :class:`SolveRecord` (what was solved, whether and why it
stopped, how many iterations, the final residual, the tolerance and the time it
took) and raises :class:`SolverError`, carrying the record, when it did not
converge.  Nothing generic here depends on the Stokes problem: the Newton solves
of the nonlinear problems use the same record with ``solver="newton"`` and
their own reason codes (see :func:`record_from_ksp` and :func:`check`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from petsc4py import PETSc

__all__ = [
    "SolveRecord",
    "SolverError",
    "check",
    "ksp_reason_name",
    "record_from_ksp",
    "snes_reason_name",
]


def _reason_names(enum) -> dict[int, str]:
    return {
        int(value): name
        for name, value in vars(enum).items()
        if not name.startswith("_") and isinstance(value, int)
    }


_KSP_REASONS = _reason_names(PETSc.KSP.ConvergedReason)
_SNES_REASONS = _reason_names(PETSc.SNES.ConvergedReason)


def ksp_reason_name(reason: int) -> str:
    """The name of a PETSc KSP converged reason (``CONVERGED_RTOL``, ``DIVERGED_ITS``, ...)."""
    return _KSP_REASONS.get(int(reason), f"UNKNOWN_{int(reason)}")


def snes_reason_name(reason: int) -> str:
    """The name of a PETSc SNES converged reason."""
    return _SNES_REASONS.get(int(reason), f"UNKNOWN_{int(reason)}")


@dataclasses.dataclass(frozen=True)
class SolveRecord:
    """What one solve did.

    ``reason`` is the solver's own code (PETSc's converged reason: > 0 converged,
    < 0 diverged) and ``reason_name`` its name.  ``residual_norm`` is the norm the
    solver tested against ``rtol`` (for a direct solve: the true residual
    ``‖b − A x‖``, computed afterwards).  Times in seconds: ``setup_time`` is the
    operator/preconditioner set-up charged to this solve (0 when it was reused),
    ``solve_time`` the solve itself.  ``info`` holds solver-specific extras
    (e.g. the true relative residual).
    """

    solver: str
    converged: bool
    reason: int
    reason_name: str
    iterations: int
    residual_norm: float
    rtol: float
    setup_time: float
    solve_time: float
    dofs: int
    info: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["info"] = dict(self.info)
        return d

    def summary(self) -> str:
        state = "converged" if self.converged else "FAILED"
        return (
            f"{self.solver}: {state} ({self.reason_name}, {self.reason}) after "
            f"{self.iterations} iterations, residual {self.residual_norm:.3e} "
            f"(rtol {self.rtol:.1e}), "
            f"setup {self.setup_time:.3g} s, solve {self.solve_time:.3g} s, {self.dofs} DOFs"
        )


class SolverError(RuntimeError):
    """A solve that did not converge; ``.record`` is its :class:`SolveRecord`."""

    def __init__(self, record: SolveRecord, message: str | None = None):
        self.record = record
        super().__init__(message or record.summary())


def record_from_ksp(
    ksp: PETSc.KSP,
    solver: str,
    *,
    setup_time: float,
    solve_time: float,
    dofs: int,
    residual_norm: float | None = None,
    info: Mapping[str, Any] | None = None,
) -> SolveRecord:
    """The record of a finished ``ksp.solve``."""
    reason = int(ksp.getConvergedReason())
    return SolveRecord(
        solver=solver,
        converged=reason > 0,
        reason=reason,
        reason_name=ksp_reason_name(reason),
        iterations=int(ksp.getIterationNumber()),
        residual_norm=float(ksp.getResidualNorm() if residual_norm is None else residual_norm),
        rtol=float(ksp.getTolerances()[0]),
        setup_time=float(setup_time),
        solve_time=float(solve_time),
        dofs=int(dofs),
        info=dict(info or {}),
    )


def check(ksp: PETSc.KSP | None, record: SolveRecord) -> SolveRecord:
    """Return ``record`` if the solve converged, else raise :class:`SolverError`.

    ``ksp`` (may be ``None``, e.g. for a Newton record) is only used to name
    the solver's type in the message.
    """
    if not record.converged:
        kind = f" [{ksp.getType()}/{ksp.getPC().getType()}]" if ksp is not None else ""
        raise SolverError(record, record.summary() + kind)
    return record
