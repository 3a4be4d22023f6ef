"""Tendencies of the thin-layer model, one small function per term group.

The reduced model (paper eqs. 12, 14-16; MODEL.md) for the amplitude A(x, y, t) of the
fluidized profile and the layer thickness h(x, y, t)::

    ∂t A = Λ A + ∇²A + q(δ) A² - c3 A³ - μ̄ h² A ∂x A,
           Λ = δ - 1 - c_lin / h²,  q(δ) = c_quad (2 - δ),  δ = δ0 - β ∂x h,
    ∂t h = -∂x Jx - ∂y Jy,   Jx = μ h³ A,   Jy = -α1 h² A ∂y h + α2 h³ ∂y A,

with c_lin = π²/4, c_quad = 8/3π, c3 = 3/4 and μ, μ̄, α1, α2 from
``thinlayer.coefficients.ModelCoefficients``.

The functions here are pointwise: derivatives come in as arrays, computed by whatever
discretization calls them (``thinlayer.solver2d`` supplies finite volumes in x and Fourier
modes in y; the tests also use Fourier modes in both directions).  ``tendencies`` assembles
the full right-hand side from an object ``ops`` with the discrete derivatives; the IMEX
solver uses the same term groups, minus the linear parts about the uniform state
(``*_linearized``) that it treats implicitly.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from common.ansatz import amplitude_rate


class Derivatives(Protocol):
    """The discrete operators a discretization supplies to ``tendencies``."""

    def dx_h(self, h: np.ndarray) -> np.ndarray: ...           # ∂x h at the cells
    def dx_A(self, A: np.ndarray) -> np.ndarray: ...           # ∂x A at the cells
    def dy(self, f: np.ndarray) -> np.ndarray: ...             # ∂y f (periodic)
    def laplacian_A(self, A: np.ndarray) -> np.ndarray: ...    # ∇²A with A's boundary data
    def div_x(self, Jx: np.ndarray) -> np.ndarray: ...         # ∂x Jx (conservative)
    def div_y(self, Jy: np.ndarray) -> np.ndarray: ...         # ∂y Jy (conservative)


def control_parameter_of_slope(hx, p):
    """δ = δ0 - β ∂x h (paper eq. 12)."""
    return p.delta0 - p.beta * hx


def amplitude_reaction(A, h, hx, p, c):
    """Local part of the amplitude equation: Λ(h, δ) A + c_quad (2 - δ) A² - c3 A³."""
    δ = control_parameter_of_slope(hx, p)
    Λ = δ - 1.0 - c.linear / (h * h)
    return A * (Λ + A * (c.quadratic * (2.0 - δ) - c.cubic * A))


def amplitude_self_advection(A, h, Ax, c):
    """Advection of the fluidized profile by the flow: -μ̄ h² A ∂x A."""
    return -c.mubar * h * h * A * Ax


def downhill_flux(h, A, c):
    """Jx = μ h³ A (paper eq. 16)."""
    return c.mu * (h * h * h) * A  # h*h*h: 2.5x faster than h**3 in numpy


def transverse_flux(h, A, hy, Ay, c):
    """Jy = -α1 h² A ∂y h + α2 h³ ∂y A (paper eq. 16)."""
    return h * h * (c.alpha2 * h * Ay - c.alpha1 * A * hy)


def tendencies(A, h, ops: Derivatives, p, c):
    """(∂t A, ∂t h) of the full model with the discrete derivatives of ``ops``."""
    hx = ops.dx_h(h)
    dA = (amplitude_reaction(A, h, hx, p, c) + ops.laplacian_A(A)
          + amplitude_self_advection(A, h, ops.dx_A(A), c))
    dh = -ops.div_x(downhill_flux(h, A, c)) - ops.div_y(
        transverse_flux(h, A, ops.dy(h), ops.dy(A), c))
    return dA, dh


# --- Linear parts about the uniform state (h0, A0), treated implicitly by the solver -------

def relaxation_rate(h0, A0, p, c):
    """σ = ∂/∂A of the local amplitude law at (h0, A0), δ = δ0: Λ0 + 2 q0 A0 - 3 c3 A0²."""
    Λ0 = p.delta0 - 1.0 - c.linear / h0**2
    return amplitude_rate(Λ0, c.quadratic * (2.0 - p.delta0), c.cubic, A0)


def amplitude_reaction_linearized(A, h0, A0, p, c):
    """σ (A - A0): the part of ``amplitude_reaction`` linear in A at fixed h = h0, ∂x h = 0."""
    return relaxation_rate(h0, A0, p, c) * (A - A0)


def downhill_flux_linearized(h, A, h0, A0, c):
    """μ (h0³A0 + 3 h0² A0 (h - h0) + h0³ (A - A0)): Jx to first order about (h0, A0)."""
    return c.mu * (h0**3 * A0 + 3.0 * h0**2 * A0 * (h - h0) + h0**3 * (A - A0))


def transverse_flux_linearized(hy, Ay, h0, A0, c):
    """-α1 h0² A0 ∂y h + α2 h0³ ∂y A: Jy to first order about (h0, A0)."""
    return h0**2 * (c.alpha2 * h0 * Ay - c.alpha1 * A0 * hy)
