"""The compiled fast path of ``ChuteSolver`` (``thinlayer.kernels``) against the numpy/SuperLU
reference path and against ``thinlayer.equations.tendencies``.

* the fused explicit kernel plus the implicit operator reproduce the tendencies of
  ``thinlayer.equations`` to round-off;
* the per-mode band solves solve the Kronecker systems of the reference path;
* a run of SBDF1 + SBDF2 steps with a random inlet signal gives the same fields, mass
  bookkeeping and outlet flux on both paths to round-off.
"""

import numpy as np
import pytest

from thinlayer import equations as eq
from thinlayer import kernels
from thinlayer.params import ThinLayerParams
from thinlayer.solver2d import ChuteSolver, Domain, InletFluctuations

pytestmark = pytest.mark.serial

#: A point inside the transverse band (thinlayer.phase.RECOMMENDED).
BAND = ThinLayerParams(delta0=1.5, beta=3.14, flux_coeff=0.025, alpha_y=0.04, eta=1.0, J0=0.2)
DOMAIN = Domain(Lx=60, Ly=16, nx=60, ny=12)


def _random_fields(s, seed, amp=0.05):
    rng = np.random.default_rng(seed)
    A = s.A0 * (1 + amp * rng.standard_normal(s.A.shape))
    h = s.h0 * (1 + amp * rng.standard_normal(s.h.shape))
    return A, h


def test_fused_explicit_terms_plus_implicit_part_reproduce_tendencies():
    s = ChuteSolver(BAND, DOMAIN, InletFluctuations(eps=0.05, seed=3), dt=0.5)
    assert s.fast
    g, t = s.grid, 2.7
    A, h = _random_fields(s, 0)
    NAh, Nhh, _ = s._explicit_hat(A, h, t, g.ddy(A), g.ddy(h))
    LA, Lh = s.implicit_part(g.rfft(A), g.rfft(h), t)
    TA, Th = eq.tendencies(A, h, s.operators(t), s.p, s.c)
    assert np.abs(TA).max() > 1e-2 and np.abs(Th).max() > 1e-3
    np.testing.assert_allclose(g.irfft(NAh + LA), TA, atol=1e-13)
    np.testing.assert_allclose(g.irfft(Nhh + Lh), Th, atol=1e-13)


def test_fused_explicit_terms_match_reference_terms():
    fast = ChuteSolver(BAND, DOMAIN, InletFluctuations(eps=0.05, seed=3), dt=0.5)
    ref = ChuteSolver(BAND, DOMAIN, InletFluctuations(eps=0.05, seed=3), dt=0.5, fast=False)
    A, h = _random_fields(fast, 1, amp=0.2)
    for s in (fast, ref):
        s.set_fields(A, h, t=1.3)
    scale = max(np.abs(ref.NA).max(), np.abs(ref.Nh).max())
    assert scale > 1e-2
    assert np.abs(fast.NA - ref.NA).max() < 1e-13 * scale
    assert np.abs(fast.Nh - ref.Nh).max() < 1e-13 * scale
    assert abs(fast.R_out - ref.R_out) < 1e-13 * max(abs(ref.R_out), 1e-3)


@pytest.mark.parametrize("gamma", [1.0, 1.5])
def test_band_solves_solve_the_kronecker_systems(gamma):
    s = ChuteSolver(BAND, DOMAIN, dt=0.7)
    g = s.grid
    m, w, sup, diag_h, sub1, sub2 = s._factors(gamma)[1][:6]
    MA, Mh = s.kronecker_matrices(gamma)
    rng = np.random.default_rng(2)
    for M, solve in ((MA, lambda b, x: kernels.tridiagonal_solve(m, w, sup, b, x)),
                     (Mh, lambda b, x: kernels.lower_banded_solve(diag_h, sub1, sub2, b, x))):
        b = rng.standard_normal((g.nx, g.nk)) + 1j * rng.standard_normal((g.nx, g.nk))
        x = np.empty_like(b)
        solve(b, x)
        Mx = (M @ np.ascontiguousarray(x.T).reshape(-1)).reshape(g.nk, g.nx).T
        np.testing.assert_allclose(Mx, b, atol=1e-12)
    # The run-time residual check of the band solves rejects a wrong solution.
    bands = s._factors(gamma)[1]
    for lower in (False, True):
        b = rng.standard_normal((g.nx, g.nk)) + 0j
        x = np.empty_like(b)
        (kernels.lower_banded_solve(diag_h, sub1, sub2, b, x) if lower
         else kernels.tridiagonal_solve(m, w, sup, b, x))
        s.record.max_solve_residual = 0.0
        s._check_band_residual(bands, x, b, lower)
        assert s.record.max_solve_residual < 1e-14
        x[g.nx // 2, 1] += 1e-3
        with pytest.raises(RuntimeError, match="implicit solve failed"):
            s._check_band_residual(bands, x, b, lower)


def test_fast_steps_equal_reference_steps():
    inlet = InletFluctuations(eps=0.05, seed=11, correlation_time=0.7)
    fast = ChuteSolver(BAND, DOMAIN, inlet, dt=0.5)
    ref = ChuteSolver(BAND, DOMAIN, inlet, dt=0.5, fast=False)
    A, h = _random_fields(fast, 4)
    for s in (fast, ref):
        s.set_fields(A, h)
        for _ in range(8):
            s.step(check=True)
    assert np.abs(ref.h - h).max() > 1e-3  # the fields did move
    np.testing.assert_allclose(fast.A, ref.A, rtol=0, atol=1e-13 * np.abs(ref.A).max())
    np.testing.assert_allclose(fast.h, ref.h, rtol=0, atol=1e-13 * np.abs(ref.h).max())
    np.testing.assert_allclose(fast.Nh, ref.Nh, rtol=0, atol=1e-12 * np.abs(ref.Nh).max())
    assert abs(fast.transfer - ref.transfer) < 1e-12 * abs(ref.transfer)
    assert abs(fast.mass_defect()) < 1e-11 * fast.mass()
    assert fast.record.max_solve_residual < 1e-13
    assert fast.t == ref.t and fast.record.steps == ref.record.steps == 8


def test_periodic_box_takes_the_reference_path():
    s = ChuteSolver(BAND, Domain(Lx=40, Ly=12, nx=40, ny=10, x_boundary="periodic"), dt=0.5)
    assert not s.fast
    s.step(check=True)
