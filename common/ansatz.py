"""The ansatz ρ = 1 - A sin(πz/2h) (paper eq. 13) and its closed forms, for both models.

Every coefficient of the reduced equations (paper eqs. 14 and 16) is a definite integral of
the ansatz.  With ζ = z/h, s(ζ) = sin(πζ/2) and 1 - ρ = A s:

* downhill flux, from η ∂z vx = G (1 - ρ)(h - z) and vx(0) = 0 (paper eq. 10)::

      vx = (G/η) A h² f(ζ),   f(ζ) = ∫_0^ζ s(ζ')(1 - ζ') dζ',
      Jx = ∫_0^h vx dz = μ (G/η) h³ A,   μ = ∫_0^1 f dζ = 2(π² - 8)/π³

* lateral flux, from η ∂z vy = -∫_z^h αy ∂y ρ dz' with ∂y ρ = -s ∂y A + A s'(ζ) ζ ∂y h / h::

      Jy = -α1 (αy/η) h² A ∂y h + α2 (αy/η) h³ ∂y A,
      α2 = ∫_0^1 dζ ∫_0^ζ dζ'' ∫_ζ''^1 s dζ'               = 8/π³
      α1 = ∫_0^1 dζ ∫_0^ζ dζ'' ∫_ζ''^1 ζ' s'(ζ') dζ'        = (π³ + 8π - 48)/(2π³)

* amplitude equation, the projection of the order-parameter equation (paper eq. 4) on s,
  ⟨g⟩ = ∫_0^1 g s dζ / ∫_0^1 s² dζ::

      linear    = ⟨-s''⟩ = π²/4           (Λ = δ - 1 - linear/h²)
      quadratic = ⟨s²⟩   = 8/(3π)         (the A² coefficient is quadratic·(2 - δ))
      cubic     = ⟨s³⟩   = 3/4

* advection v·∇ρ with vx from above and vz = -∫_0^z ∂x vx dz' (incompressibility, h held
  fixed: the paper's μ̄ multiplies h² A ∂x A only)::

      vx ∂x(1-ρ) → (G/η) h² A ∂x A · mubar_horizontal,  mubar_horizontal = ⟨f s⟩
      vz ∂z(1-ρ) → -(G/η) h² A ∂x A · mubar_vertical,   mubar_vertical = ⟨F s'⟩,
                   F(ζ) = ∫_0^ζ f
      mubar = mubar_horizontal - mubar_vertical = (3π² - 16)/(3π³)

  (where the fluidization grows downhill, ∂x A > 0, the flow accelerates and the vertical
  velocity points into the bed, against ∂z(1-ρ) > 0: it reduces the net advection of the
  fluidized profile by 18%).

* the surface closure: the full model's ``traction_free`` closure keeps the surface term
  ∫_Γs ((1 - ρ) S n)·w ds that the ``paper`` closure (under which the fluxes above are
  derived) removes.  At z = h, 1 - ρ = A and n ∝ (-∂x h, -∂y h, 1); the static stress σ0
  vanishes there (it is proportional to the depth h - z), so (1 - ρ) S n has the lateral
  component -A αy (-∂y h) = A αy ∂y h: a surface shear stress τy.  A depth-uniform shear
  η ∂z vy = τy with vy(0) = 0 gives vy = τy z/η and Jy ⊃ ∫_0^h vy dz = τy h²/(2η) =
  +½ (αy/η) h² A ∂y h, i.e.::

      α1 (traction_free) = α1 + TRACTION_FREE_ALPHA1_SHIFT,   TRACTION_FREE_ALPHA1_SHIFT = -1/2

  (measured in ``benchmarks/fullmodel_coefficients.py`` and ``tests``).

* the local amplitude law F(A) = Λ A + q A² - c3 A³ (Λ = δ - 1 - linear/h²,
  q = quadratic·(2 - δ), c3 = cubic): its nonzero roots (``amplitude_roots``, the uniform
  states' amplitudes) and its slope σ = ∂F/∂A = Λ + 2 q A - 3 c3 A² (``amplitude_rate``,
  the relaxation rate of the amplitude).

The integrals are evaluated by nested adaptive quadrature (``scipy.integrate.quad``);
``closed_forms()`` gives the printed formulas for comparison (``MU``, ``ALPHA1``: the two
that the models also use as numbers).  ``thinlayer.coefficients`` turns them into the
reduced model's dimensional coefficients; the full model uses them for first guesses and
the time-step bound.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from scipy.integrate import quad

π = math.pi
#: μ = ∫_0^1 f dζ = 2(π² - 8)/π³: Jx = μ (G/η) h³ A.
MU = 2 * (π**2 - 8) / π**3
#: α1 = (π³ + 8π - 48)/(2π³): Jy ⊃ -α1 (αy/η) h² A ∂y h (``paper`` closure).
ALPHA1 = (π**3 + 8 * π - 48) / (2 * π**3)
#: α1 (traction_free) - α1 (paper): the surface shear stress A αy ∂y h (module docstring).
TRACTION_FREE_ALPHA1_SHIFT = -0.5
del π

_QUAD = {"epsabs": 1e-14, "epsrel": 1e-13, "limit": 200}


@dataclasses.dataclass(frozen=True)
class AnsatzIntegrals:
    """Dimensionless numbers of the ansatz (see the module docstring for each integral)."""

    mu: float                #: Jx = mu · (G/η) h³ A
    alpha1: float            #: Jy ⊃ -alpha1 · (αy/η) h² A ∂y h
    alpha2: float            #: Jy ⊃ +alpha2 · (αy/η) h³ ∂y A
    mubar: float             #: ∂t A ⊃ -mubar · (G/η) h² A ∂x A  (= horizontal - vertical)
    mubar_horizontal: float  #: part from vx ∂x ρ
    mubar_vertical: float    #: part from vz ∂z ρ (enters with a minus sign)
    linear: float            #: Λ = δ - 1 - linear / h²
    quadratic: float         #: A² coefficient = quadratic · (2 - δ)
    cubic: float             #: A³ coefficient = -cubic

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _q(fun, a, b) -> float:
    value, _ = quad(fun, a, b, **_QUAD)
    return value


def _s(ζ):
    return math.sin(math.pi * ζ / 2)


def _ds(ζ):
    return math.pi / 2 * math.cos(math.pi * ζ / 2)


def _d2s(ζ):
    return -(math.pi / 2) ** 2 * math.sin(math.pi * ζ / 2)


def _f(ζ):
    """vx / ((G/η) A h²): ∫_0^ζ s(ζ')(1 - ζ') dζ'."""
    return _q(lambda t: _s(t) * (1 - t), 0.0, ζ)


def _F(ζ):
    """-vz / ((G/η) h³ ∂x A): ∫_0^ζ f."""
    return _q(_f, 0.0, ζ)


def _lateral(kernel) -> float:
    """∫_0^1 dζ ∫_0^ζ dζ'' ∫_ζ''^1 kernel(ζ') dζ' (the triple integral of paper eq. 11)."""
    return _q(lambda ζ: _q(lambda z2: _q(kernel, z2, 1.0), 0.0, ζ), 0.0, 1.0)


@functools.lru_cache(maxsize=1)
def ansatz_integrals() -> AnsatzIntegrals:
    """Every coefficient of the reduced model from its defining integral, by quadrature."""
    norm = _q(lambda ζ: _s(ζ) ** 2, 0.0, 1.0)  # ∫ s² = 1/2

    def project(g):
        return _q(lambda ζ: g(ζ) * _s(ζ), 0.0, 1.0) / norm

    horizontal = project(lambda ζ: _f(ζ) * _s(ζ))
    vertical = project(lambda ζ: _F(ζ) * _ds(ζ))
    return AnsatzIntegrals(
        mu=_q(_f, 0.0, 1.0),
        alpha1=_lateral(lambda ζ: ζ * _ds(ζ)),
        alpha2=_lateral(_s),
        mubar=horizontal - vertical,
        mubar_horizontal=horizontal,
        mubar_vertical=vertical,
        linear=project(lambda ζ: -_d2s(ζ)),
        quadratic=project(lambda ζ: _s(ζ) ** 2),
        cubic=project(lambda ζ: _s(ζ) ** 3),
    )


def closed_forms() -> AnsatzIntegrals:
    """The same numbers from the printed formulas (paper eqs. 14, 16; MODEL.md).

    The paper prints no split of μ̄; derived by hand (integration by parts,
    f = (2/π)[1 - (1 - ζ) cos(πζ/2)] - (4/π²) sin(πζ/2)):
    mubar_horizontal = (18π² - 128)/(9π³), mubar_vertical = (9π² - 80)/(9π³).
    """
    π = math.pi
    return AnsatzIntegrals(
        mu=MU,
        alpha1=ALPHA1,
        alpha2=8 / π**3,
        mubar=(3 * π**2 - 16) / (3 * π**3),
        mubar_horizontal=(18 * π**2 - 128) / (9 * π**3),
        mubar_vertical=(9 * π**2 - 80) / (9 * π**3),
        linear=π**2 / 4,
        quadratic=8 / (3 * π),
        cubic=3 / 4,
    )


def linear_rate(h, delta):
    """Λ = δ - 1 - linear / h²: the amplitude's linear growth rate in a layer of depth h."""
    return delta - 1.0 - ansatz_integrals().linear / np.asarray(h, dtype=float) ** 2


def quadratic_coefficient(delta):
    """q = quadratic · (2 - δ): the A² coefficient of the amplitude law."""
    return ansatz_integrals().quadratic * (2.0 - delta)


def amplitude_roots(h: float, delta: float) -> list[float]:
    """All real roots A ≥ 0 of Λ A + (8(2-δ)/3π) A² - (3/4) A³ = 0, ascending (0 included)."""
    Λ = float(linear_rate(h, delta))
    q = quadratic_coefficient(delta)
    c3 = ansatz_integrals().cubic
    roots = [0.0]
    disc = q * q + 4 * c3 * Λ
    if disc >= 0:
        sq = math.sqrt(disc)
        for A in ((q - sq) / (2 * c3), (q + sq) / (2 * c3)):
            if A > 0 and all(abs(A - r) > 1e-14 for r in roots):
                roots.append(A)
    return sorted(roots)


def amplitude_rate(Λ, q, c3, A):
    """σ = ∂/∂A (Λ A + q A² - c3 A³) = Λ + 2 q A - 3 c3 A², at the amplitude A."""
    return Λ + 2 * q * A - 3 * c3 * A**2
