"""Parameters of the thin-layer (reduced) model, paper eqs. (12), (14)-(16).

Units are the paper's: lengths and times scaled so that the order-parameter
equation has unit diffusivity and unit rate; density 1.

Interpretation (stated because the paper's Fig. 3 caption leaves it open):
``flux_coeff`` is μ, the coefficient of h³A in the downhill flux Jx = μ h³ A.
Through the ansatz integrals it fixes G/η = μ / (2(π²-8)/π³) and hence
μ̄ = (3π²-16)/(3π³) · G/η.  ``alpha_y`` and ``eta`` enter only as αy/η
(α1 = c1 αy/η, α2 = c2 αy/η).
"""

from __future__ import annotations

import dataclasses

from common.records import ConfigError, Record, param


@dataclasses.dataclass(frozen=True)
class ThinLayerParams(Record):
    delta0: float = param(1.5, "control parameter δ0 of a flat layer (eq. 12)", range=(0.0, 2.0))
    beta: float = param(3.14, "slope coupling β in δ = δ0 - β ∂x h (eq. 12)", range=(0.0, None))
    flux_coeff: float = param(0.025, "μ: coefficient of h³A in Jx = μ h³ A (eq. 16)",
                              units="length/time per length³", range=(0.0, None), open_low=True)
    alpha_y: float = param(0.04, "αy: lateral normal-stress response to fluidization (eq. 3)",
                           units="stress", range=(0.0, None))
    eta: float = param(1.0, "η: viscosity; only αy/η enters", units="stress·time",
                       range=(0.0, None), open_low=True)
    J0: float = param(1.75, "downhill flux fixed at the inlet x = 0", units="length²/time",
                      range=(0.0, None), open_low=True)

    def validate(self) -> None:
        if self.delta0 >= 2.0:
            raise ConfigError("delta0 must be < 2 (the quadratic coefficient 8(2-δ)/3π changes "
                              "sign)")
