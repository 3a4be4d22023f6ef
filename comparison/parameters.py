"""The thin-layer model's parameters for a full-model chute: the bridge between the two.

The reduced model's flux coefficient is the ansatz's μ = 2(π² - 8)/π³ (``common.ansatz.MU``)
times G/η; δ0, β, αy, η and J0 are the same numbers in both models.
"""

from __future__ import annotations

from common.ansatz import MU
from thinlayer.params import ThinLayerParams


def thin_layer_params(*, delta0: float, beta: float, G: float, eta: float, alpha_y: float,
                      J0: float) -> ThinLayerParams:
    """The reduced model's parameters at a full-model operating point: μ = MU · G/η.

    A report's operating point converts with ``thin_layer_params(**point.to_dict())``.
    """
    return ThinLayerParams(delta0=delta0, beta=beta, flux_coeff=MU * G / eta,
                           alpha_y=alpha_y, eta=eta, J0=J0)
