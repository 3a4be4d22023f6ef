"""The 2D thin-layer solver against independent references.

* the solver's split (implicit linear + explicit remainder) reproduces the tendencies of
  ``thinlayer.equations`` to round-off;
* a uniform inflow with ε = 0 stays uniform; mass changes only by the boundary fluxes;
* fitted convergence orders in time and in x (self-convergence);
* the growth rate of a seeded transverse mode, and the eigenvalues of the numerical
  Jacobian of the tendencies, against ``thinlayer.stability.growth_rates`` (the analytic
  2x2 linearization, an independent code path);
* the downstream amplification of a stationary inlet forcing against the spatial growth
  rate ``thinlayer.stability.spatial_growth``.
"""

import numpy as np
import pytest

from thinlayer import equations as eq
from thinlayer import stability
from thinlayer.coefficients import ModelCoefficients
from thinlayer.params import ThinLayerParams
from thinlayer.solver2d import (
    ChuteSolver,
    Domain,
    FiniteVolumeOperators,
    Grid,
    InletFluctuations,
    SpectralOperators,
    laplacian_x,
    laplacian_x_matrix,
    upwind_divergence,
    upwind_divergence_matrix,
)
from thinlayer.steady import stable_uniform_state

pytestmark = pytest.mark.serial

#: A point inside the transverse band (thinlayer.phase.RECOMMENDED).
BAND = ThinLayerParams(delta0=1.5, beta=3.14, flux_coeff=0.025, alpha_y=0.04, eta=1.0, J0=0.2)


def _bump(solver, amp=0.05):
    """A smooth, y-dependent perturbation of the uniform state (both fields)."""
    g = solver.grid
    X, Y = np.meshgrid(g.x, g.y, indexing="ij")
    Lx, Ly = g.domain.Lx, g.domain.Ly
    shape = np.exp(-((X - 0.4 * Lx) / (0.12 * Lx)) ** 2)
    h = solver.h0 * (1 + amp * shape * (1 + np.cos(2 * np.pi * Y / Ly)))
    A = solver.A0 * (1 + amp * shape * np.sin(2 * np.pi * Y / Ly))
    return A, h


def _slope(n, err):
    return -np.polyfit(np.log(n), np.log(err), 1)[0]


def test_operator_matrices_match_stencils():
    rng = np.random.default_rng(1)
    for periodic in (False, True):
        f = rng.standard_normal(12)
        D = upwind_divergence_matrix(12, 0.3, periodic)
        L = laplacian_x_matrix(12, 0.3, periodic)
        np.testing.assert_allclose(D @ f, upwind_divergence(f, 0.0, 0.3, periodic), atol=1e-13)
        np.testing.assert_allclose(L @ f, laplacian_x(f, 0.0, 0.3, periodic), atol=1e-12)


@pytest.mark.parametrize("x_boundary", ["chute", "periodic"])
def test_split_reproduces_tendencies(x_boundary):
    """L u + N(u) = T(u): the solver's split adds up to equations.tendencies."""
    s = ChuteSolver(BAND, Domain(Lx=40, Ly=12, nx=40, ny=10, x_boundary=x_boundary),
                    InletFluctuations(eps=0.05, seed=3), dt=0.5)
    rng = np.random.default_rng(0)
    A = s.A0 * (1 + 0.05 * rng.standard_normal(s.A.shape))
    h = s.h0 * (1 + 0.05 * rng.standard_normal(s.h.shape))
    t = 2.7
    NA, Nh = s.explicit_part(A, h, t)
    LA, Lh = s.implicit_part(s.grid.rfft(A), s.grid.rfft(h), t)
    TA, Th = eq.tendencies(A, h, s.operators(t), s.p, s.c)
    assert np.abs(TA).max() > 1e-2 and np.abs(Th).max() > 1e-3
    np.testing.assert_allclose(NA + s.grid.irfft(LA), TA, atol=1e-13)
    np.testing.assert_allclose(Nh + s.grid.irfft(Lh), Th, atol=1e-13)


def test_uniform_inflow_stays_uniform():
    s = ChuteSolver(BAND, Domain(Lx=100, Ly=20, nx=100, ny=16), InletFluctuations(eps=0.0), dt=0.5)
    s.advance(100.0)
    assert np.abs(s.h - s.h0).max() < 1e-13
    assert np.abs(s.A - s.A0).max() < 1e-13


def test_mass_changes_only_by_boundary_fluxes():
    s = ChuteSolver(BAND, Domain(Lx=80, Ly=20, nx=80, ny=16),
                    InletFluctuations(eps=0.05, seed=7), dt=0.5)
    s.set_fields(*_bump(s, amp=0.1))
    m0 = s.mass()
    s.advance(150.0)
    # The content changed by O(1) through the ends, and the scheme's budget accounts for
    # it to round-off (300 steps, ~1e-16 relative each).
    assert abs(s.mass() - m0) > 1e-3 * m0
    assert abs(s.mass_defect()) < 1e-13 * m0 * s.record.steps
    # Periodic box: no ends, the mass is constant.
    b = ChuteSolver(BAND, Domain(Lx=40, Ly=20, nx=40, ny=16, x_boundary="periodic"), dt=0.5)
    b.set_fields(*_bump(b, amp=0.1))
    m0 = b.mass()
    b.advance(100.0)
    assert abs(b.mass() - m0) < 1e-13 * m0 * b.record.steps


@pytest.mark.slow
def test_time_convergence_second_order():
    dom = Domain(Lx=60, Ly=15, nx=60, ny=12)
    inlet = InletFluctuations(eps=0.02, forcing_mode=1)
    T = 16.0

    def run(dt):
        s = ChuteSolver(BAND, dom, inlet, dt=dt)
        s.set_fields(*_bump(s, amp=0.2))
        s.advance(T)
        return s.A.copy(), s.h.copy()

    Aref, href = run(0.0125)
    dts = np.array([0.8, 0.4, 0.2, 0.1])
    errs = []
    for dt in dts:
        A, h = run(dt)
        errs.append(np.abs(A - Aref).max() + np.abs(h - href).max())
    order = _slope(1 / dts, errs)
    print(f"time: dt {dts.tolist()} errors {errs} order {order:.3f}")
    assert 1.8 < order < 2.3, (errs, order)


@pytest.mark.slow
def test_space_convergence_second_order():
    Lx, Ly, T, dt = 64.0, 16.0, 8.0, 0.02
    inlet = InletFluctuations(eps=0.02, forcing_mode=1)

    def run(nx):
        s = ChuteSolver(BAND, Domain(Lx=Lx, Ly=Ly, nx=nx, ny=12), inlet, dt=dt)
        s.set_fields(*_bump(s, amp=0.2))
        s.advance(T)
        return s.A.copy(), s.h.copy()

    nref = 1024
    Aref, href = run(nref)
    ns = np.array([64, 128, 256])
    errs = []
    for n in ns:
        A, h = run(n)
        r = nref // n  # a coarse centre lies on the face between fine cells r/2 - 1 and r/2
        Ac = 0.5 * (Aref[r // 2 - 1::r] + Aref[r // 2::r])
        hc = 0.5 * (href[r // 2 - 1::r] + href[r // 2::r])
        errs.append(np.abs(A - Ac).max() + np.abs(h - hc).max())
    order = _slope(ns, errs)
    print(f"space: nx {ns.tolist()} errors {errs} order {order:.3f}")
    assert 1.8 < order < 2.4, (errs, order)


def test_transverse_mode_grows_at_the_analytic_rate():
    """x-uniform layer (periodic box), one seeded mode ky: its rate is growth_rates(0, ky)."""
    state = stable_uniform_state(BAND)
    ky = stability.ky_max(BAND, state)
    Ly = 2 * np.pi / ky
    s = ChuteSolver(BAND, Domain(Lx=8, Ly=Ly, nx=4, ny=8, x_boundary="periodic"), dt=0.5)
    _, Y = np.meshgrid(s.grid.x, s.grid.y, indexing="ij")
    s.set_fields(np.full(s.A.shape, s.A0), s.h0 + 1e-7 * np.cos(ky * Y))
    amp = []

    def record(sv):
        amp.append((sv.t, np.abs(sv.grid.rfft(sv.h)[0, 1])))

    s.advance(400.0, callback=record, every=20.0)
    t, a = np.array(amp).T
    late = t >= 100  # after the fast (σ) mode has decayed
    rate = np.polyfit(t[late], np.log(a[late]), 1)[0]
    expected = stability.growth_rates(BAND, state, 0.0, ky)[0].real
    print(f"transverse growth: measured {rate:.6g}, growth_rates {expected:.6g}")
    assert expected > 0
    assert abs(rate - expected) < 1e-3 * abs(expected) + 1e-6, (rate, expected)


def _fourier_blocks(tendency, A0, h0, nx, ny, Lx, Ly, eps=1e-6):
    """2x2 blocks of the Jacobian of ``tendency`` about (A0, h0) in the Fourier basis.

    The numerical Jacobian J (central differences) of the discrete tendencies is applied to
    each Fourier mode e(kx, ky) of A and of h and projected back on the same mode; a
    translation-invariant discretization maps each mode onto itself."""
    n = nx * ny
    J = np.empty((2 * n, 2 * n))
    base = np.concatenate([np.full(n, A0), np.full(n, h0)])
    for j in range(2 * n):
        up, dn = base.copy(), base.copy()
        up[j] += eps
        dn[j] -= eps
        tu = np.concatenate([f.ravel() for f in tendency(up[:n].reshape(nx, ny),
                                                        up[n:].reshape(nx, ny))])
        td = np.concatenate([f.ravel() for f in tendency(dn[:n].reshape(nx, ny),
                                                        dn[n:].reshape(nx, ny))])
        J[:, j] = (tu - td) / (2 * eps)
    x = np.arange(nx) * Lx / nx
    y = np.arange(ny) * Ly / ny
    X, Y = np.meshgrid(x, y, indexing="ij")
    out = {}
    for ix in range(-(nx // 2) + 1, nx // 2):
        for iy in range(0, ny // 2):
            kx, ky = 2 * np.pi * ix / Lx, 2 * np.pi * iy / Ly
            e = np.exp(1j * (kx * X + ky * Y)).ravel()
            M = np.empty((2, 2), dtype=complex)
            for col in range(2):
                v = np.zeros(2 * n, dtype=complex)
                v[col * n:(col + 1) * n] = e
                w = J @ v
                for row in range(2):
                    M[row, col] = np.vdot(e, w[row * n:(row + 1) * n]) / n
            out[(kx, ky)] = M
    return out


def _sorted_eigs(M):
    ev = np.linalg.eigvals(M)
    return ev[np.argsort(-ev.real)]


def test_jacobian_spectral_matches_dispersion_relation():
    """Fourier derivatives in x and y: the discrete operator is exact at the grid modes."""
    state = stable_uniform_state(BAND)
    c = ModelCoefficients.from_params(BAND)
    nx, ny, Lx, Ly = 6, 6, 30.0, 25.0
    ops = SpectralOperators(Lx, Ly, nx, ny)
    blocks = _fourier_blocks(lambda A, h, ops=ops: eq.tendencies(A, h, ops, BAND, c),
                             state.A0, state.h0, nx, ny, Lx, Ly)
    assert len(blocks) >= 12
    for (kx, ky), M in blocks.items():
        expected = stability.growth_rates(BAND, state, kx, ky)
        np.testing.assert_allclose(_sorted_eigs(M), expected, atol=2e-7,
                                   err_msg=f"kx={kx}, ky={ky}")


def test_jacobian_of_the_solver_discretization_converges_to_dispersion_relation():
    """The solver's finite-volume x-operators (periodic box): at fixed physical (kx, ky) the
    discrete eigenvalues approach growth_rates at second order in dx."""
    state = stable_uniform_state(BAND)
    c = ModelCoefficients.from_params(BAND)
    Lx, Ly, ny = 24.0, 20.0, 4
    kx, ky = 2 * np.pi / Lx, 2 * np.pi / Ly
    expected = stability.growth_rates(BAND, state, kx, ky)
    ns, errs = np.array([8, 16, 32]), []
    for nx in ns:
        grid = Grid(Domain(Lx=Lx, Ly=Ly, nx=nx, ny=ny, x_boundary="periodic"))
        ops = FiniteVolumeOperators(grid)
        blocks = _fourier_blocks(lambda A, h, ops=ops: eq.tendencies(A, h, ops, BAND, c),
                                 state.A0, state.h0, nx, ny, Lx, Ly)
        errs.append(np.abs(_sorted_eigs(blocks[(kx, ky)]) - expected).max())
        # kx = 0: no x-discretization error at all.
        np.testing.assert_allclose(_sorted_eigs(blocks[(0.0, ky)]),
                                   stability.growth_rates(BAND, state, 0.0, ky), atol=2e-7)
    order = _slope(ns, errs)
    print(f"FV Jacobian eigenvalues: nx {ns.tolist()} errors {errs} order {order:.3f}")
    assert 1.8 < order < 2.4, (errs, order)


@pytest.mark.slow
def test_downstream_amplification_matches_spatial_growth_rate():
    """A stationary inlet forcing cos(k0 y): far from the ends the response grows like
    exp(-Im kx* x), kx* the downstream root of λ(kx*, k0) = 0."""
    state = stable_uniform_state(BAND)
    k0 = 0.7
    expected = float(stability.spatial_growth(BAND, state, k0)[0])
    assert expected > 0.01
    s = ChuteSolver(BAND, Domain(Lx=200, Ly=2 * np.pi / k0, nx=200, ny=8),
                    InletFluctuations(eps=1e-6, forcing_mode=1), dt=0.5)
    s.advance(1200.0)
    amp = np.abs(s.grid.rfft(s.h)[:, 1])
    x = s.grid.x
    far = (x > 60) & (x < 170)
    rate = np.polyfit(x[far], np.log(amp[far]), 1)[0]
    print(f"spatial growth: measured {rate:.6g}, spatial_growth {expected:.6g}")
    assert abs(rate - expected) < 0.03 * expected, (rate, expected)
