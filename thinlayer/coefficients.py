"""Dimensional coefficients of the thin-layer model for one parameter set.

The dimensionless integrals of the ansatz ρ = 1 - A sin(πz/2h) (paper eq. 13), their
derivation and closed forms live in :mod:`common.ansatz` (both models use them); here
they become the reduced model's coefficients (paper eqs. 14 and 16).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from common.ansatz import AnsatzIntegrals, ansatz_integrals, closed_forms

from .params import ThinLayerParams

__all__ = ["AnsatzIntegrals", "ModelCoefficients", "ansatz_integrals", "closed_forms",
           "comparison"]


@dataclasses.dataclass(frozen=True)
class ModelCoefficients:
    """Dimensional coefficients of the reduced model for one parameter set.

    ``mu`` is the flux coefficient (Jx = μ h³ A) itself; G/η follows from it through
    the ansatz integral, and μ̄, α1, α2 from G/η and αy/η.
    """

    G_over_eta: float
    mu: float
    mubar: float
    alpha1: float
    alpha2: float
    linear: float
    quadratic: float
    cubic: float

    @classmethod
    def from_params(cls, p: ThinLayerParams) -> "ModelCoefficients":
        c = ansatz_integrals()
        G_over_eta = p.flux_coeff / c.mu
        ay = p.alpha_y / p.eta
        return cls(G_over_eta=G_over_eta, mu=p.flux_coeff, mubar=c.mubar * G_over_eta,
                   alpha1=c.alpha1 * ay, alpha2=c.alpha2 * ay, linear=c.linear,
                   quadratic=c.quadratic, cubic=c.cubic)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def comparison() -> dict:
    """Quadrature against closed forms, for the ``coefficients`` subcommand."""
    num, ref = ansatz_integrals().to_dict(), closed_forms().to_dict()
    return {k: {"quadrature": num[k], "closed_form": ref[k],
                "abs_diff": float(np.abs(num[k] - ref[k]))} for k in num}
