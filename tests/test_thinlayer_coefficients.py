"""The ansatz integrals (thinlayer.coefficients) against closed forms and against the
fluxes and projections computed directly from the ansatz on a grid."""

import math

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid, trapezoid

from common.ansatz import ansatz_integrals, closed_forms
from thinlayer.coefficients import ModelCoefficients
from thinlayer.params import ThinLayerParams

π = math.pi


def test_quadrature_matches_closed_forms():
    num, ref = ansatz_integrals().to_dict(), closed_forms().to_dict()
    assert set(num) == set(ref)
    for key in num:
        assert num[key] == pytest.approx(ref[key], rel=1e-12, abs=1e-14), key


def test_printed_decimals():
    """The paper's rounded values: μ ≈ 0.12, α1 ≈ 0.13, α2 ≈ 0.26, μ̄ = 0.146."""
    c = ansatz_integrals()
    assert round(c.mu, 2) == 0.12
    assert round(c.alpha1, 2) == 0.13
    assert round(c.alpha2, 2) == 0.26
    assert round(c.mubar, 3) == 0.146
    assert c.mubar == pytest.approx(c.mubar_horizontal - c.mubar_vertical, rel=1e-14)
    assert c.mubar_vertical > 0


def _rate(errors, ns):
    return -np.polyfit(np.log(ns), np.log(errors), 1)[0]


def _fluxes_on_grid(n, h0=2.3, hy=0.17, A0=0.41, Ay=-0.05, G_over_eta=0.7, ay_over_eta=0.3):
    """Jx and Jy of paper eq. (11) at y = 0 for ρ = 1 - A(y) sin(πz/2h(y)) on an n-point z
    grid (trapezoid rule); ∂yρ by complex step, so exact."""
    z = np.linspace(0.0, h0, n)
    ε = 1e-30

    def ρ(y):
        return 1 - (A0 + Ay * y) * np.sin(π * z / (2 * (h0 + hy * y)))

    dρ_dy = np.imag(ρ(1j * ε)) / ε
    one_minus = 1 - np.real(ρ(0.0))
    # η ∂z vx = G (1 - ρ)(h - z), vx(0) = 0
    vx = G_over_eta * cumulative_trapezoid(one_minus * (h0 - z), z, initial=0.0)
    Jx = trapezoid(vx, z)
    # η ∂z vy = -αy ∫_z^h ∂yρ dz'
    tail = trapezoid(dρ_dy, z) - cumulative_trapezoid(dρ_dy, z, initial=0.0)
    vy = -ay_over_eta * cumulative_trapezoid(tail, z, initial=0.0)
    Jy = trapezoid(vy, z)
    c = closed_forms()
    Jx_ref = c.mu * G_over_eta * h0**3 * A0
    Jy_ref = ay_over_eta * (-c.alpha1 * h0**2 * A0 * hy + c.alpha2 * h0**3 * Ay)
    return Jx - Jx_ref, Jy - Jy_ref, Jy_ref


def test_fluxes_from_velocity_profiles_converge():
    """Jx = μ (G/η) h³ A and Jy = (αy/η)(-α1 h² A ∂y h + α2 h³ ∂y A), both terms of Jy
    switched on, from the velocity profiles themselves: second-order convergence."""
    ns = np.array([51, 101, 201, 401])
    ex, ey = np.array([[abs(v) for v in _fluxes_on_grid(n)[:2]] for n in ns]).T
    assert _rate(ex, ns) == pytest.approx(2.0, abs=0.05)
    assert _rate(ey, ns) == pytest.approx(2.0, abs=0.05)
    assert ey[-1] < 1e-5 * abs(_fluxes_on_grid(401)[2])
    # each α separately: with ∂yA = 0 only α1 remains, with ∂yh = 0 only α2
    for kw in ({"Ay": 0.0}, {"hy": 0.0}):
        errs = [abs(_fluxes_on_grid(n, **kw)[1]) for n in ns]
        assert _rate(errs, ns) == pytest.approx(2.0, abs=0.05)


def _advection_projection(n, h=1.7, A0=0.3, Ax=0.02, G_over_eta=0.9):
    """⟨v·∇(1-ρ)⟩ at x = 0 for A = A0 + Ax x, h fixed, with vz from ∇·v = 0, on a grid."""
    z = np.linspace(0.0, h, n)
    s = np.sin(π * z / (2 * h))
    ε = 1e-30

    def vx(x):
        u = (A0 + Ax * x) * s
        return G_over_eta * cumulative_trapezoid(u * (h - z), z, initial=0.0)

    dvx_dx = np.imag(vx(1j * ε)) / ε
    vz = -cumulative_trapezoid(dvx_dx, z, initial=0.0)
    horizontal = np.real(vx(0.0)) * Ax * s
    vertical = vz * A0 * (π / (2 * h)) * np.cos(π * z / (2 * h))
    norm = trapezoid(s * s, z)
    scale = G_over_eta * h**2 * A0 * Ax
    return (trapezoid(horizontal * s, z) / norm / scale,
            -trapezoid(vertical * s, z) / norm / scale)


def test_mubar_from_projected_advection():
    """μ̄ = horizontal - vertical from v·∇ρ projected on the ansatz, vz from incompressibility."""
    c = closed_forms()
    ns = np.array([101, 201, 401, 801])
    vals = np.array([_advection_projection(n) for n in ns])
    eh = abs(vals[:, 0] - c.mubar_horizontal)
    ev = abs(vals[:, 1] - c.mubar_vertical)
    et = abs(vals[:, 0] - vals[:, 1] - c.mubar)
    for e in (eh, ev, et):
        assert _rate(e, ns) == pytest.approx(2.0, abs=0.1)
    assert et[-1] < 1e-6


@pytest.mark.parametrize("A, h, δ", [(0.3, 2.0, 1.5), (1.1, 4.0, 0.7), (0.05, 1.3, 1.95)])
def test_amplitude_equation_is_the_projection(A, h, δ):
    """A_t = -⟨∂zzρ + ρ(1-ρ)(ρ-δ)⟩ for ρ = 1 - A sin(πz/2h) equals
    (δ - 1 - linear/h²) A + quadratic (2-δ) A² - cubic A³ (Gauss-Legendre, 40 points)."""
    x, w = np.polynomial.legendre.leggauss(40)
    z = (x + 1) * h / 2
    w = w * h / 2
    s = np.sin(π * z / (2 * h))
    ρ = 1 - A * s
    ρ_zz = A * (π / (2 * h)) ** 2 * s
    rhs = ρ_zz + ρ * (1 - ρ) * (ρ - δ)
    projected = -np.sum(w * rhs * s) / np.sum(w * s * s)
    c = ansatz_integrals()
    model = (δ - 1 - c.linear / h**2) * A + c.quadratic * (2 - δ) * A**2 - c.cubic * A**3
    assert projected == pytest.approx(model, rel=1e-12, abs=1e-14)


def test_model_coefficients_scale_with_parameters():
    p = ThinLayerParams(flux_coeff=0.03, alpha_y=0.2, eta=2.0)
    m = ModelCoefficients.from_params(p)
    c = ansatz_integrals()
    assert m.mu == 0.03
    assert m.G_over_eta * c.mu == pytest.approx(0.03, rel=1e-15)
    assert m.mubar == pytest.approx(c.mubar / c.mu * 0.03, rel=1e-14)
    assert m.alpha1 == pytest.approx(c.alpha1 * 0.1, rel=1e-14)
    assert m.alpha2 == pytest.approx(c.alpha2 * 0.1, rel=1e-14)
    assert (m.linear, m.quadratic, m.cubic) == (c.linear, c.quadratic, c.cubic)
