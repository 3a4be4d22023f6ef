"""The fused step kernels and the batched transforms of the fast path (``thinlayer.kernels``)
against their unfused counterparts and ``scipy.fft``.

* ``RealFFT`` (FFTW through ctypes, and the scipy fallback) equals ``scipy.fft.rfft`` /
  ``irfft(norm="forward")`` to round-off, for even and odd lengths, and leaves the
  inverse transform's input untouched;
* ``solve_amplitude`` / ``solve_thickness`` equal ``sbdf_rhs`` + the inlet terms +
  ``tridiagonal_solve`` / ``add_coupling`` + ``lower_banded_solve``, for SBDF1 and SBDF2;
* ``explicit_rows`` equals ``explicit_terms`` (times the 1/ny of the forward transform);
* whole solver runs with either transform backend agree to round-off.
"""

import numpy as np
import pytest
import scipy.fft as sfft

from thinlayer import kernels, solver2d
from thinlayer.params import ThinLayerParams
from thinlayer.solver2d import ChuteSolver, Domain, InletFluctuations

pytestmark = pytest.mark.serial

BAND = ThinLayerParams(delta0=1.5, beta=3.14, flux_coeff=0.025, alpha_y=0.04, eta=1.0, J0=0.2)
BACKENDS = ["scipy"] + (["fftw"] if kernels.fftw() is not None else [])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("n", [12, 15])
def test_real_fft_matches_scipy(backend, n):
    rng = np.random.default_rng(n)
    fft = kernels.RealFFT((3, 7, n), backend)
    assert fft.backend == backend
    x = fft.empty_real()
    x[...] = rng.standard_normal(x.shape)
    X = fft.forward(x, fft.empty_spectral())
    ref = sfft.rfft(x, axis=-1)
    assert np.abs(X - ref).max() < 1e-14 * np.abs(ref).max()
    Y = fft.empty_spectral()
    Y[...] = ref * (1 + 0.3j)
    Y_before = Y.copy()
    y = fft.inverse(Y, fft.empty_real())
    ref_y = sfft.irfft(Y_before, n=n, axis=-1, norm="forward")
    assert np.abs(y - ref_y).max() < 1e-14 * np.abs(ref_y).max()
    assert np.array_equal(Y, Y_before)
    misaligned = np.empty(x.size + 1)[1:].reshape(x.shape)  # 8 bytes off the boundary
    with pytest.raises(ValueError, match="aligned"):
        fft.forward(misaligned, fft.empty_spectral())


@pytest.mark.parametrize("n", [12, 15])
def test_packed_complex_transforms_carry_two_real_fields(n):
    """``pack_row`` + one inverse complex FFT give a + i b and ∂y a + i ∂y b; one forward
    complex FFT of N_hx + i Ry + ``unpack_mass_tendency`` give N_hx^ - i k_y Ry^."""
    rng = np.random.default_rng(n)
    ky = 2 * np.pi * np.fft.rfftfreq(n, 0.7)
    kyd = ky.copy()
    if n % 2 == 0:
        kyd[-1] = 0.0
    a, b = rng.standard_normal((2, 5, n))
    ah, bh = (sfft.rfft(f, axis=-1, norm="forward") for f in (a, b))
    z, dz = np.empty((5, n), complex), np.empty((5, n), complex)
    for i in range(5):
        kernels.pack_row(ah[i].view(float), bh[i].view(float), kyd, z[i].view(float),
                         dz[i].view(float))
    inv = sfft.ifft(z, axis=-1, norm="forward")
    dinv = sfft.ifft(dz, axis=-1, norm="forward")
    ddy = [sfft.irfft(1j * kyd * f, n=n, axis=-1, norm="forward") for f in (ah, bh)]
    assert np.abs(inv.real - a).max() < 1e-14 and np.abs(inv.imag - b).max() < 1e-14
    assert np.abs(dinv.real - ddy[0]).max() < 1e-13 and np.abs(dinv.imag - ddy[1]).max() < 1e-13
    Y = np.ascontiguousarray(sfft.fft(a + 1j * b, axis=-1))
    out = np.empty((5, n // 2 + 1), complex)
    kernels.unpack_mass_tendency(Y.view(float), kyd, out.view(float))
    ref = sfft.rfft(a, axis=-1) - 1j * kyd * sfft.rfft(b, axis=-1)
    assert np.abs(out - ref).max() < 1e-13 * np.abs(ref).max()


def _solver(nx=40, ny=12, dt=0.5):
    return ChuteSolver(BAND, Domain(Lx=40, Ly=14, nx=nx, ny=ny),
                       InletFluctuations(eps=0.05, seed=5), dt=dt)


def _random_modes(rng, shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)


@pytest.mark.parametrize("gamma", [1.0, 1.5])
def test_fused_solves_equal_unfused_kernels(gamma):
    s = _solver(dt=0.7)
    g, dt = s.grid, s.dt
    rng = np.random.default_rng(int(gamma * 10))
    shape = (g.nx, g.nk)
    f, f_old, n, n_old, Ahat = (_random_modes(rng, shape) for _ in range(5))
    row0, fin = _random_modes(rng, g.nk), _random_modes(rng, g.nk)
    bands = s._factors(gamma)[1]
    m, w, sup, diag_h, sub1, sub2 = bands[:6]
    w_inv, d_inv = bands[8:]
    c_mean = 0.37

    # Unfused: the kernels of the previous fast path.
    rhsA = np.empty(shape, complex)
    kernels.sbdf_rhs(f, f_old, n, n_old, dt, gamma, rhsA)
    rhsA[:, 0] -= c_mean
    rhsA[0] += row0
    xA = np.empty_like(rhsA)
    kernels.tridiagonal_solve(m, w, sup, rhsA, xA)
    rhsh = np.empty(shape, complex)
    kernels.sbdf_rhs(f, f_old, n, n_old, dt, gamma, rhsh)
    kernels.add_coupling(rhsh, Ahat, fin, s.c_A, s.K, s.d2, g.ky_d**2, g.dx, dt)
    xh = np.empty_like(rhsh)
    kernels.lower_banded_solve(diag_h, sub1, sub2, rhsh, xh)

    v = np.ascontiguousarray
    out, rhs = (np.full(shape, np.nan, complex) for _ in range(2))
    kernels.solve_amplitude(m, w_inv, sup, v(f).view(float), v(f_old).view(float),
                            v(n).view(float), v(n_old).view(float), dt, gamma, c_mean,
                            row0.view(float), out.view(float), rhs.view(float), True)
    assert np.abs(out - xA).max() < 1e-14 * np.abs(xA).max()
    assert np.array_equal(rhs, rhsA)

    # The h-solve in one call and in chunks of rows (the carried face fluxes) alike.
    for cuts in ([0, g.nx], [0, 7, 8, 23, g.nx]):
        out, dA, dh, rhs = (np.full(shape, np.nan, complex) for _ in range(4))
        carry = np.zeros(2 * g.nk), np.zeros(2 * g.nk)
        for i0, i1 in zip(cuts[:-1], cuts[1:], strict=True):
            kernels.solve_thickness(i0, i1, d_inv, sub1, sub2, v(f).view(float),
                                    v(f_old).view(float), v(n).view(float),
                                    v(n_old).view(float), dt, gamma, Ahat.view(float),
                                    fin.view(float), s.c_A, s.K, s._d2k2, 1.0 / g.dx, g.ky_d,
                                    out.view(float), dA[i0:].view(float),
                                    dh[i0:].view(float), i0, rhs.view(float), True, *carry,
                                    False)
        scale = np.abs(xh).max()
        assert np.abs(out - xh).max() < 1e-14 * scale
        assert np.abs(dh - 1j * g.ky_d * xh).max() < 1e-14 * scale * g.ky.max()
        assert np.array_equal(dA, 1j * g.ky_d * Ahat)
        assert np.abs(rhs - rhsh).max() < 1e-14 * np.abs(rhsh).max()


def test_explicit_rows_equal_explicit_terms():
    s = _solver(nx=30, ny=10)
    g, p, c = s.grid, s.p, s.c
    rng = np.random.default_rng(3)
    A, h, Ay, hy = (1 + 0.2 * rng.standard_normal((g.nx, g.ny)) for _ in range(4))
    A_in = 1 + 0.1 * rng.standard_normal(g.ny)
    args = (float(p.delta0), float(p.beta), float(c.linear), float(c.quadratic),
            float(c.cubic), float(c.mu), float(c.mubar), float(c.alpha1), float(c.alpha2),
            float(s.sigma), s.h0, s.A0)
    ref = np.empty((3, g.nx, g.ny))
    r_ref = kernels.explicit_terms(A, h, Ay, hy, A_in, g.dx, *args, ref)
    for cuts in ([0, g.nx], [0, 4, 5, 17, g.nx]):
        out = np.full_like(ref, np.nan)
        carry = np.empty(g.ny), np.empty(g.ny)
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            part = np.empty((3, hi - lo, g.ny))
            r_out = kernels.explicit_rows(lo, hi, A, h, Ay[lo:], hy[lo:], lo, A_in,
                                          1.0 / g.dx, *args, 1.0 / g.ny, *part, *carry)
            out[:, lo:hi] = part
        for a, b in zip(out, ref, strict=True):
            assert np.abs(a * g.ny - b).max() < 1e-14 * np.abs(b).max()
        assert abs(r_out - r_ref) < 1e-14 * abs(r_ref)


@pytest.mark.slow
@pytest.mark.skipif(len(BACKENDS) < 2, reason="libfftw3 is not installed")
@pytest.mark.parametrize("nx, ny", [(42, 12), (37, 15)])
def test_solver_runs_agree_across_transforms_and_row_chunks(monkeypatch, nx, ny):
    """scipy whole-field passes, FFTW whole-field passes, FFTW in chunks of 8 rows (a
    short last chunk): the same run to round-off."""
    runs = {}
    for backend, chunk in (("scipy", 64), ("fftw", 0), ("fftw", 8)):
        monkeypatch.setattr(solver2d, "FFT_BACKEND", backend)
        monkeypatch.setattr(solver2d, "CHUNK_ROWS", chunk)
        s = _solver(nx=nx, ny=ny)
        assert s._fft_inverse.backend == backend
        assert (s._rows is not None) == (backend == "fftw" and chunk > 0)
        rng = np.random.default_rng(8)
        s.set_fields(s.A * (1 + 0.05 * rng.standard_normal(s.A.shape)),
                     s.h * (1 + 0.05 * rng.standard_normal(s.h.shape)))
        s.advance(5.0, check_every=3)
        runs[backend, chunk] = s
    ref = runs["scipy", 64]
    assert ref._rows is None and np.abs(ref.h - ref.h0).max() > 1e-3
    for s in runs.values():
        assert np.abs(s.A - ref.A).max() < 1e-13 * np.abs(ref.A).max()
        assert np.abs(s.h - ref.h).max() < 1e-13 * np.abs(ref.h).max()
        assert np.abs(s.Nh - ref.Nh).max() < 1e-12 * np.abs(ref.Nh).max()
        assert abs(s.R_out - ref.R_out) < 1e-12 * abs(ref.R_out)
        assert abs(s.transfer - ref.transfer) < 1e-12 * abs(ref.transfer)
        assert abs(s.mass_defect()) < 1e-11 * s.mass()


def test_set_fields_restarts_the_fast_step_cleanly():
    """After ``set_fields`` the fast path forgets everything carried between steps (the
    SBDF history, the face fluxes carried from chunk to chunk): the same steps as a new
    solver started from those fields, bit for bit."""
    rng = np.random.default_rng(12)
    used, fresh = _solver(nx=42), _solver(nx=42)
    A1 = used.A * (1 + 0.05 * rng.standard_normal(used.A.shape))
    h1 = used.h * (1 + 0.05 * rng.standard_normal(used.h.shape))
    used.set_fields(h1 * 0 + used.A0 * 1.02, h1)
    used.advance(2.0)
    for s in (used, fresh):
        s.set_fields(A1, h1, t=3.0)
        s.advance(6.0)
    assert np.array_equal(used.A, fresh.A) and np.array_equal(used.h, fresh.h)
    assert np.array_equal(used.Nh, fresh.Nh)
