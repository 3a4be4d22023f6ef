"""Parameters of the full (layer-resolved) model, ``../shared/MODEL.md``.

Units are the paper's: lengths and times scaled so that the order-parameter
equation ∂t ρ + v·∇ρ = ∇²ρ + ρ(1-ρ)(ρ-δ) has unit diffusivity and unit rate;
density ρ0 = 1.  The records are parts of a run's case (``fullmodel.case.Case``, which adds
the mesh, inlet, time and output); every output file carries ``Case.flat()`` as attributes.
"""

from __future__ import annotations

import dataclasses

from common.records import ConfigError, Record, param

CLOSURES = ("paper", "traction_free")


@dataclasses.dataclass(frozen=True)
class Physics(Record):
    G: float = param(1.0, "downhill gravity g sin φ", units="length/time²", range=(0.0, None))
    Gn: float = param(0.0, "normal gravity g cos φ in the static stress; 0 is the paper's "
                      "closure (surface-slope terms dropped)", units="length/time²",
                      range=(0.0, None))
    eta: float = param(1.0, "viscosity η of the fluidized part", units="stress·time",
                       range=(0.0, None), open_low=True)
    alpha_x: float = param(0.0, "αx: response of σxx to fluidization", units="stress")
    alpha_y: float = param(0.0, "αy: response of σyy to fluidization (the paper's αy is "
                           "this model's αy - αz)", units="stress")
    alpha_z: float = param(0.0, "αz: response of σzz to fluidization", units="stress")
    delta0: float = param(1.5, "control parameter δ0 of a flat layer", range=(0.0, 2.0))
    beta: float = param(0.0, "slope coupling β in δ = δ0 - β ∂x h", range=(0.0, None))
    closure: str = param("paper", "free-surface closure: 'paper' (only the viscous traction "
                         "vanishes; driving is the body force -∇·((1-ρ)S)) or 'traction_free' "
                         "(the whole dynamic traction vanishes)", choices=CLOSURES)

    def validate(self) -> None:
        if self.delta0 >= 2.0:
            raise ConfigError("delta0 must be < 2 (the quadratic coefficient 8(2-δ)/3π changes "
                              "sign)")


@dataclasses.dataclass(frozen=True)
class Solver(Record):
    stokes: str = param("iterative", "Stokes solver: 'iterative' (Krylov + block AMG "
                        "preconditioner) or 'direct' (MUMPS)", choices=("iterative", "direct"))
    rtol: float = param(1e-10, "relative tolerance of the Stokes Krylov solve",
                        range=(1e-16, 1e-2))
    newton_rtol: float = param(1e-10, "relative residual tolerance of Newton solves",
                               range=(1e-16, 1e-2))
    newton_max_it: int = param(50, "maximum Newton iterations", range=(1, 1000))
