"""Linear stability of a uniform state of the thin-layer model (paper eqs. 12, 14-16).

The reduced system::

    ∂t A = Λ(h, δ) A + ∇²A + q(δ) A² - c3 A³ - μ̄ h² A ∂x A,
    ∂t h = -∂x(μ h³ A) - ∂y(-α1 h² A ∂y h + α2 h³ ∂y A),
    Λ = δ - 1 - L/h²,  q = Q (2 - δ),  δ = δ0 - β ∂x h,
    L = π²/4, Q = 8/(3π), c3 = 3/4.

Linearised about a uniform state (h0, A0) (F(A0, h0, δ0) = 0, F = ΛA + qA² - c3A³) with
(A, h) = (A0, h0) + (a, ξ) exp(λt + i kx x + i ky y), λ (a, ξ)ᵀ = M (a, ξ)ᵀ with::

    M11 = σ - k² - i kx μ̄ h0² A0,          σ  = ∂F/∂A = A0 (q - 2 c3 A0)
    M12 = F_h - i kx β F_δ,                 F_h = 2 L A0 / h0³,  F_δ = A0 - Q A0²
    M21 = -i kx μ h0³ + α2 h0³ ky²,
    M22 = -3 i kx μ h0² A0 - α1 h0² A0 ky²,

(k² = kx² + ky²; the β term enters through both Λ and q, F_δ = ∂F/∂δ).  At k = 0 the
eigenvalues are σ (amplitude relaxation) and 0 (mass).  Adiabatic elimination of a on
the stable branch (σ < 0) gives the slow (mass) mode::

    λ = -i c kx + B ky² + C kx² + O(k³),
    c = μ (3 h0² A0 - h0³ F_h/σ) = d(μ h³ A0(h))/dh  (kinematic wave speed),
    B = -α1 h0² A0 - α2 h0³ F_h/σ = π² α2 / (3 A0 - 16(2-δ)/3π) - α1 h0² A0,
    C = -s r/σ - s F_h (λ1 - e1)/σ²,  s = -i μ h0³, r = -i β F_δ, λ1 = -i c, e1 = -i μ̄ h0² A0.

Against the paper (eq. 17): its λ = +i kx μ h0² A0 has the wrong sign (with exp(i kx x) a
wave travelling downhill at speed c has λ = -i c kx) and the wrong size (the kinematic
speed has 3h0²A0 plus the dA0/dh part); its B has the bracket reversed: with
[16(2-δ)/3π - 3A0]⁻¹, B would be negative on the whole stable branch (3A0 > 2q there).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .coefficients import ModelCoefficients
from .params import ThinLayerParams


@dataclasses.dataclass(frozen=True)
class _Lin:
    """The numbers that build M for one (parameters, state)."""

    h0: float
    A0: float
    sigma: float
    F_h: float
    F_delta: float
    mu: float
    mubar: float
    alpha1: float
    alpha2: float
    beta: float


def _lin(p: ThinLayerParams, h0: float, A0: float, coeffs: ModelCoefficients | None = None):
    c = coeffs or ModelCoefficients.from_params(p)
    q = c.quadratic * (2.0 - p.delta0)
    Λ = p.delta0 - 1.0 - c.linear / h0**2
    σ = Λ + 2 * q * A0 - 3 * c.cubic * A0**2
    return _Lin(h0=h0, A0=A0, sigma=σ, F_h=2 * c.linear * A0 / h0**3,
                F_delta=A0 - c.quadratic * A0**2, mu=c.mu, mubar=c.mubar, alpha1=c.alpha1,
                alpha2=c.alpha2, beta=p.beta)


def _state(state):
    return float(state.h0), float(state.A0)


def _matrix(L: _Lin, kx, ky):
    kx = np.asarray(kx, dtype=complex)
    ky = np.asarray(ky, dtype=complex)
    kx, ky = np.broadcast_arrays(kx, ky)
    h, A = L.h0, L.A0
    M = np.empty(kx.shape + (2, 2), dtype=complex)
    M[..., 0, 0] = L.sigma - kx**2 - ky**2 - 1j * kx * L.mubar * h**2 * A
    M[..., 0, 1] = L.F_h - 1j * kx * L.beta * L.F_delta
    M[..., 1, 0] = -1j * kx * L.mu * h**3 + L.alpha2 * h**3 * ky**2
    M[..., 1, 1] = -3j * kx * L.mu * h**2 * A - L.alpha1 * h**2 * A * ky**2
    return M


def linear_matrix(p: ThinLayerParams, state, kx, ky) -> np.ndarray:
    """M(kx, ky), shape (..., 2, 2), acting on (a, ξ): λ (a, ξ) = M (a, ξ) (module docstring).

    kx, ky broadcast; they may be complex (spatial analysis).
    """
    return _matrix(_lin(p, *_state(state)), kx, ky)


def _eig_sorted(M):
    ev = np.linalg.eigvals(M)
    order = np.argsort(-ev.real, axis=-1)
    return np.take_along_axis(ev, order, axis=-1)


def growth_rates(p: ThinLayerParams, state, kx, ky) -> np.ndarray:
    """Both eigenvalues λ of M(kx, ky), shape (..., 2), largest real part first."""
    return _eig_sorted(linear_matrix(p, state, kx, ky))


def longwave(p: ThinLayerParams, h0: float, A0: float,
             coeffs: ModelCoefficients | None = None) -> dict:
    """Long-wave coefficients of the slow mode, λ = -i c kx + B ky² + C kx² + O(k³).

    Returns ``sigma`` (amplitude relaxation rate), ``advection_speed`` c, ``B``,
    ``kx2_coeff`` C (complex), and the paper's printed ``paper_B`` and
    ``paper_speed`` (its λ = +i kx μ h0² A0 means speed -μ h0² A0) for comparison.
    """
    L = _lin(p, h0, A0, coeffs)
    σ, h, A = L.sigma, h0, A0
    c = L.mu * (3 * h**2 * A - h**3 * L.F_h / σ)
    B = -L.alpha1 * h**2 * A - L.alpha2 * h**3 * L.F_h / σ
    s = -1j * L.mu * h**3
    r = -1j * L.beta * L.F_delta
    λ1 = -1j * c
    e1 = -1j * L.mubar * h**2 * A
    C = -s * r / σ - s * L.F_h * (λ1 - e1) / σ**2
    cf = coeffs or ModelCoefficients.from_params(p)
    q2 = 2 * cf.quadratic * (2.0 - p.delta0)  # 16(2-δ)/3π
    paper_B = np.pi**2 * L.alpha2 / (q2 - 3 * A) - L.alpha1 * h**2 * A
    return {"sigma": float(σ), "advection_speed": float(c), "B": float(B),
            "kx2_coeff": complex(C), "paper_B": float(paper_B),
            "paper_speed": float(-L.mu * h**2 * A)}
