"""The linearised thin-layer model (thinlayer.stability) against independent references:
a pseudo-spectral nonlinear tendency differentiated numerically, the long-wave expansion
(fitted residual power laws), the steady branch's flux curve, direct root solves, and a
finite-domain discretisation of the forced (signalling) problem."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar, newton

from thinlayer import stability, steady
from thinlayer.coefficients import ModelCoefficients
from thinlayer.params import ThinLayerParams

π = math.pi
BAND = ThinLayerParams(J0=0.2)        # inside the transverse band (phase.RECOMMENDED)
CAPTION = ThinLayerParams()           # the paper's Fig. 3 caption, μ read as flux_coeff
NEAR_FOLD = ThinLayerParams(J0=0.094)  # band, longitudinally unstable too (C > 0)


def _state(p):
    return steady.stable_uniform_state(p)


# --- the matrix from an independently written nonlinear tendency ------------------------


def _tendency(p, A, h, dx, dy):
    """Right-hand sides of paper eqs. (14)-(16) with δ = δ0 - β ∂x h, spectral derivatives
    on a periodic grid; complex fields allowed (everything is analytic)."""
    c = ModelCoefficients.from_params(p)
    ny, nx = A.shape
    KX = 2 * π * np.fft.fftfreq(nx, dx)[None, :]
    KY = 2 * π * np.fft.fftfreq(ny, dy)[:, None]

    def d(f, K):
        return np.fft.ifft2(1j * K * np.fft.fft2(f))

    δ = p.delta0 - p.beta * d(h, KX)
    Λ = δ - 1 - (π**2 / 4) / h**2
    lapA = d(d(A, KX), KX) + d(d(A, KY), KY)
    A_t = (Λ * A + lapA + 8 * (2 - δ) / (3 * π) * A**2 - 0.75 * A**3
           - c.mubar * h**2 * A * d(A, KX))
    Jx = c.mu * h**3 * A
    Jy = -c.alpha1 * h**2 * A * d(h, KY) + c.alpha2 * h**3 * d(A, KY)
    h_t = -d(Jx, KX) - d(Jy, KY)
    return A_t, h_t


def _numerical_matrix(p, s, kx, ky, ε=1e-5, n=8):
    Lx = 2 * π / abs(kx) if kx else 1.0
    Ly = 2 * π / abs(ky) if ky else 1.0
    x = np.arange(n) * Lx / n
    y = np.arange(n) * Ly / n
    mode = np.exp(1j * (kx * x[None, :] + ky * y[:, None]))
    M = np.empty((2, 2), dtype=complex)
    for col, (a, ξ) in enumerate(((1.0, 0.0), (0.0, 1.0))):
        plus = _tendency(p, s.A0 + ε * a * mode, s.h0 + ε * ξ * mode, Lx / n, Ly / n)
        minus = _tendency(p, s.A0 - ε * a * mode, s.h0 - ε * ξ * mode, Lx / n, Ly / n)
        for row in range(2):
            response = (plus[row] - minus[row]) / (2 * ε) / mode
            assert np.ptp(response.real) + np.ptp(response.imag) < 1e-6  # a single mode
            M[row, col] = response.mean()
    return M


@pytest.mark.parametrize("p", [BAND, CAPTION, NEAR_FOLD])
@pytest.mark.parametrize("kx, ky", [(0.3, 0.5), (0.0, 0.7), (1.2, 0.0), (-0.4, 2.0)])
def test_matrix_is_the_jacobian_of_the_tendency(p, kx, ky):
    s = _state(p)
    A_t, h_t = _tendency(p, np.full((4, 4), s.A0 + 0j), np.full((4, 4), s.h0 + 0j), 1.0, 1.0)
    assert abs(A_t).max() < 1e-12 and abs(h_t).max() < 1e-14  # a steady state
    M = stability.linear_matrix(p, s, kx, ky)
    M_num = _numerical_matrix(p, s, kx, ky)
    assert np.allclose(M, M_num, rtol=1e-8, atol=1e-10)


def test_growth_rates_vectorised_and_sorted():
    s = _state(BAND)
    kx = np.linspace(-1, 1, 3)[:, None]
    ky = np.linspace(0, 1.5, 4)[None, :]
    λ = stability.growth_rates(BAND, s, kx, ky)
    assert λ.shape == (3, 4, 2)
    assert np.all(λ[..., 0].real >= λ[..., 1].real)
    for i in range(3):
        for j in range(4):
            ev = np.linalg.eigvals(stability.linear_matrix(BAND, s, kx[i, 0], ky[0, j]))
            assert np.allclose(sorted(ev, key=lambda z: -z.real), λ[i, j])


# --- long waves ---------------------------------------------------------------------------


def _slope(k, r):
    return np.polyfit(np.log(k), np.log(r), 1)[0]


def _slow(p, s, kx, ky):
    λ = stability.growth_rates(p, s, kx, ky)
    return np.take_along_axis(λ, np.argmin(abs(λ), axis=-1)[..., None], axis=-1)[..., 0]


@pytest.mark.parametrize("p", [BAND, CAPTION, NEAR_FOLD])
def test_longwave_expansion_against_exact_eigenvalues(p):
    s = _state(p)
    lw = stability.longwave(p, s.h0, s.A0)
    c, B, C = lw["advection_speed"], lw["B"], lw["kx2_coeff"]
    k = np.geomspace(2e-4, 2e-3, 6)
    r_x = abs(_slow(p, s, k, 0.0) - (-1j * c * k + C * k**2))
    r_y = abs(_slow(p, s, 0.0, k * 10) - B * (k * 10) ** 2)
    r_xy = abs(_slow(p, s, k, k) - (-1j * c * k + C * k**2 + B * k**2))
    assert _slope(k, r_x) == pytest.approx(3.0, abs=0.05)
    assert _slope(k, r_y) == pytest.approx(4.0, abs=0.05)
    assert _slope(k, r_xy) == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("p", [BAND, CAPTION, NEAR_FOLD, ThinLayerParams(delta0=0.9, J0=2.0)])
def test_B_and_speed_against_formulas(p):
    """B = π²α2/(3A0 - 16(2-δ)/3π) - α1 h0² A0 (the paper's bracket reversed), and
    c = d(μ h³ A0(h))/dh along the stable branch (finite differences of the flux curve)."""
    s = _state(p)
    m = ModelCoefficients.from_params(p)
    lw = stability.longwave(p, s.h0, s.A0)
    q2 = 16 * (2 - p.delta0) / (3 * π)
    assert lw["B"] == pytest.approx(π**2 * m.alpha2 / (3 * s.A0 - q2)
                                    - m.alpha1 * s.h0**2 * s.A0, rel=1e-12)
    assert lw["paper_B"] == pytest.approx(π**2 * m.alpha2 / (q2 - 3 * s.A0)
                                          - m.alpha1 * s.h0**2 * s.A0, rel=1e-12)
    assert lw["paper_B"] < 0  # the printed formula is negative on the whole stable branch

    def flux(h):
        return p.flux_coeff * h**3 * steady.amplitude_roots(h, p.delta0)[-1]

    dh = 1e-4 * s.h0  # fourth-order central differences
    fd = (8 * (flux(s.h0 + dh) - flux(s.h0 - dh)) - (flux(s.h0 + 2 * dh) - flux(s.h0 - 2 * dh)))
    assert lw["advection_speed"] == pytest.approx(fd / (12 * dh), rel=1e-8)
    assert lw["advection_speed"] > 0 > lw["paper_speed"]


def test_transverse_band():
    s = _state(BAND)
    band = stability.ky_band(BAND, s)
    kmax, gmax = stability.ky_max(BAND, s), stability.growth_max(BAND, s)
    ky = np.linspace(0, 2 * band, 20001)
    g = stability.growth_rates(BAND, s, 0.0, ky)[..., 0].real
    assert gmax == pytest.approx(g.max(), rel=1e-6)
    assert kmax == pytest.approx(ky[np.argmax(g)], abs=2 * (ky[1] - ky[0]))
    edge = brentq(lambda k: stability.growth_rates(BAND, s, 0.0, k)[0].real, kmax, 2 * band,
                  xtol=1e-14)
    assert band == pytest.approx(edge, rel=1e-10)
    assert np.all(stability.growth_rates(BAND, s, 0.0, ky).imag == 0)  # aperiodic at kx = 0
    # outside the band: none
    sc = _state(CAPTION)
    assert stability.ky_band(CAPTION, sc) is None
    assert stability.growth_max(CAPTION, sc) <= 1e-15


# --- spatial (signalling) problem ---------------------------------------------------------


def test_spatial_root_solves_the_dispersion_relation():
    s = _state(BAND)
    k0 = stability.ky_max(BAND, s)
    kstar = stability.spatial_root(BAND, s, k0)
    assert abs(stability.growth_rates(BAND, s, kstar, k0)).min() < 1e-12
    assert kstar.imag < 0  # grows downstream
    # direct Newton solve of det M(kx, k0) = 0 from the long-wave estimate, small k0
    lw = stability.longwave(BAND, s.h0, s.A0)
    for k0 in (0.05, 0.1):
        guess = -1j * lw["B"] * k0**2 / lw["advection_speed"]
        root = newton(lambda k, k0=k0: np.linalg.det(stability.linear_matrix(BAND, s, k, k0)),
                      guess, x1=guess * 1.01, tol=1e-14, maxiter=100)
        assert stability.spatial_root(BAND, s, k0) == pytest.approx(root, abs=1e-12)


def test_spatial_growth_longwave_limit():
    """-Im k* → B k0²/c as k0 → 0, relative error ∝ k0²."""
    s = _state(BAND)
    lw = stability.longwave(BAND, s.h0, s.A0)
    k0 = np.geomspace(5e-3, 5e-2, 5)
    ratio = stability.spatial_growth(BAND, s, k0) / (lw["B"] * k0**2 / lw["advection_speed"])
    assert _slope(k0, abs(ratio - 1)) == pytest.approx(2.0, abs=0.05)


@pytest.mark.slow
def test_spatial_growth_max_against_a_scan():
    s = _state(BAND)
    k_best, g_best = stability.spatial_growth_max(BAND, s)
    k = np.linspace(0.6, 0.8, 41)
    g = stability.spatial_growth(BAND, s, k)
    assert g.max() - 1e-12 <= g_best <= g.max() * (1 + 1e-4)  # flat top: quadratic in Δk
    assert k_best == pytest.approx(k[np.argmax(g)], abs=5e-3)
    assert stability.spatial_growth_max(CAPTION, _state(CAPTION)) is None


def _forced_column(p, s, k0, L=300.0, dx=0.5):
    """Finite differences in x for one transverse mode exp(i k0 y): the steady response to
    a = 1, ξ = 0 at the inlet x = 0 with an outflow end (∂x a = 0, upwinded h), and the
    eigenvalues of the same operator with homogeneous inlet values."""
    m = ModelCoefficients.from_params(p)
    lin = stability._lin(p, s.h0, s.A0)
    h, A = s.h0, s.A0
    n = int(round(L / dx))
    N = 2 * n  # unknowns a_1..a_n, ξ_1..ξ_n
    Op = np.zeros((N, N))
    rhs = np.zeros(N)

    def ai(j):
        return j - 1

    def xi(j):
        return n + j - 1

    def put(row, kind, j, val, bc_a=1.0):
        if j == 0:  # inlet values a = bc_a, ξ = 0
            if kind == "a":
                rhs[row] -= val * bc_a
            return
        if j == n + 1:  # ghost for ∂x a = 0 at the outflow
            j = n - 1
        Op[row, ai(j) if kind == "a" else xi(j)] += val

    for j in range(1, n + 1):
        r = ai(j)
        put(r, "a", j, lin.sigma - k0**2 - 2 / dx**2)
        put(r, "a", j + 1, 1 / dx**2 - m.mubar * h**2 * A / (2 * dx))
        put(r, "a", j - 1, 1 / dx**2 + m.mubar * h**2 * A / (2 * dx))
        put(r, "x", j, lin.F_h)
        if j < n:
            put(r, "x", j + 1, -p.beta * lin.F_delta / (2 * dx))
            put(r, "x", j - 1, p.beta * lin.F_delta / (2 * dx))
        else:
            put(r, "x", j, -p.beta * lin.F_delta / dx)
            put(r, "x", j - 1, p.beta * lin.F_delta / dx)
        r = xi(j)
        put(r, "a", j, m.alpha2 * h**3 * k0**2)
        put(r, "x", j, -m.alpha1 * h**2 * A * k0**2)
        # downhill advection: second-order backward differences (first order next to x = 0)
        w = ((1.0, -1.0, 0.0) if j == 1 else (1.5, -2.0, 0.5))
        for off, wt in zip((0, 1, 2), w, strict=False):
            if wt:
                put(r, "a", j - off, -m.mu * h**3 * wt / dx)
                put(r, "x", j - off, -3 * m.mu * h**2 * A * wt / dx)
    u = np.linalg.solve(Op, rhs)
    x = dx * np.arange(1, n + 1)
    return x, u[:n], np.linalg.eigvals(Op)


@pytest.mark.slow
def test_forced_response_grows_at_the_spatial_rate_and_is_convective():
    """Independent of the root tracking: the finite chute forced at its inlet settles to a
    response growing downhill at -Im k*, and its global modes all decay although the
    temporal growth rate is positive (convective instability)."""
    s = _state(BAND)
    k0 = stability.ky_max(BAND, s)
    x, a, ev = _forced_column(BAND, s, k0)
    sel = (x > 100) & (x < 200)
    rate = np.polyfit(x[sel], np.log(abs(a[sel])), 1)[0]
    assert rate == pytest.approx(stability.spatial_growth(BAND, s, [k0])[0], rel=1e-2)
    assert stability.growth_max(BAND, s) > 0
    assert ev.real.max() < 0
    assert stability.absolute_growth(BAND, s, k0) < 0


@pytest.mark.parametrize("p", [BAND, NEAR_FOLD])
def test_saddle_point_against_min_max(p):
    """Re λ at the pinch point equals min over Im kx of max over Re kx of Re λ(kx)."""
    s = _state(p)
    k0 = stability.ky_max(p, s)
    kr = np.linspace(-8, 8, 3201)

    def worst(ki):
        return stability.growth_rates(p, s, kr + 1j * ki, k0)[..., 0].real.max()

    ki = np.linspace(-2, 1, 121)
    i = int(np.argmin([worst(v) for v in ki]))
    res = minimize_scalar(worst, bracket=(ki[i - 1], ki[i], ki[i + 1]), tol=1e-10)
    absolute = stability.absolute_growth(p, s, k0)
    assert absolute == pytest.approx(res.fun, abs=1e-6)
    pinches = [sp for sp in stability.saddle_points(p, s, k0) if sp["pinch"]]
    top = max(pinches, key=lambda sp: sp["lam"].real)
    # a saddle of the eigenvalue branch: dλ/dkx = 0 there
    dk = 1e-4
    λp = _near(stability.growth_rates(p, s, top["kx"] + dk, k0), top["lam"])
    λm = _near(stability.growth_rates(p, s, top["kx"] - dk, k0), top["lam"])
    assert abs((λp - λm) / (2 * dk)) < 1e-6
    assert abs(_near(stability.growth_rates(p, s, top["kx"], k0), top["lam"]) - top["lam"]) < 1e-10


def _near(values, target):
    return values[np.argmin(abs(values - target))]


# --- phase diagram lines ----------------------------------------------------------------


@pytest.mark.parametrize("δ", [0.8, 1.5, 1.9])
def test_phase_lines(δ):
    from thinlayer import phase

    b = phase.boundaries(CAPTION, δ)
    assert b["J_fold"] == pytest.approx(steady.fold(δ, CAPTION.flux_coeff).J0, rel=1e-14)
    for key, rel in (("J_B", 1e-6), ("J_C", 1e-6)):
        below = CAPTION.replace(delta0=δ, J0=b[key] * (1 - rel))
        above = CAPTION.replace(delta0=δ, J0=b[key] * (1 + rel))
        s_lo, s_hi = _state(below), _state(above)
        lw_lo = stability.longwave(below, s_lo.h0, s_lo.A0)
        lw_hi = stability.longwave(above, s_hi.h0, s_hi.A0)
        name = "B" if key == "J_B" else "kx2_coeff"
        assert np.real(lw_lo[name]) > 0 > np.real(lw_hi[name])
    assert stability.ky_band(CAPTION.replace(delta0=δ, J0=b["J_B"] * 0.99),
                             _state(CAPTION.replace(delta0=δ, J0=b["J_B"] * 0.99))) is not None
    assert stability.ky_band(CAPTION.replace(delta0=δ, J0=b["J_B"] * 1.01),
                             _state(CAPTION.replace(delta0=δ, J0=b["J_B"] * 1.01))) is None
    # J0 enters only as J0/μ, and αy/η only scales B: the band edge ∝ μ, independent of αy/η
    other = phase.boundaries(CAPTION.replace(flux_coeff=0.05, alpha_y=0.3, eta=2.0), δ)
    assert other["J_B"] == pytest.approx(2 * b["J_B"], rel=1e-9)
    assert other["J_fold"] == pytest.approx(2 * b["J_fold"], rel=1e-12)
