"""Uniform steady states, their stability in the amplitude equation, and the fold."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from thinlayer import stability, steady
from thinlayer.params import ThinLayerParams

π = math.pi


def _F(A, h, δ):
    return (δ - 1 - π**2 / (4 * h**2)) * A + 8 * (2 - δ) / (3 * π) * A**2 - 0.75 * A**3


@pytest.mark.parametrize("h, δ, n", [(3.0, 1.5, 2), (2.2, 1.5, 3), (2.0, 1.5, 1),
                                      (5.0, 0.8, 3), (8.0, 1.2, 2)])
def test_amplitude_roots_solve_the_cubic(h, δ, n):
    roots = steady.amplitude_roots(h, δ)
    assert roots[0] == 0.0 and roots == sorted(roots)
    ref = np.roots([-0.75, 8 * (2 - δ) / (3 * π), δ - 1 - π**2 / (4 * h**2), 0.0])
    ref = sorted(r.real for r in ref if abs(r.imag) < 1e-12 and r.real > -1e-14)
    assert len(roots) == len(ref) == n
    assert np.allclose(roots, ref, atol=1e-12)
    assert max(abs(_F(A, h, δ)) for A in roots) < 1e-13


def _scan_states(p, n=400_000):
    """Independent: brute-force sign changes of μ h³ A± - J0 on a dense grid of h."""
    δ, μ = p.delta0, p.flux_coeff
    q = 8 * (2 - δ) / (3 * π)
    h = np.geomspace(0.5, 200.0, n)
    disc = q * q + 3 * (δ - 1 - π**2 / (4 * h**2))
    found = []
    for sign in (+1, -1):
        A = np.where(disc >= 0, (2 / 3) * (q + sign * np.sqrt(np.maximum(disc, 0))), np.nan)
        g = μ * h**3 * A - p.J0
        ok = np.isfinite(g[:-1]) & np.isfinite(g[1:]) & (A[:-1] > 0) & (A[1:] > 0)
        idx = np.nonzero(ok & (np.sign(g[:-1]) != np.sign(g[1:])))[0]
        found += [h[i] for i in idx]
    return sorted(found)


@pytest.mark.parametrize("kw", [{}, {"J0": 0.2}, {"J0": 0.01}, {"delta0": 0.9, "J0": 2.0},
                                {"delta0": 0.9, "J0": 0.5}, {"delta0": 1.9, "J0": 0.003}])
def test_uniform_states_all_branches(kw):
    p = ThinLayerParams(**kw)
    states = steady.uniform_states(p)
    ref = _scan_states(p)
    assert len(states) == len(ref)
    assert np.allclose(sorted(s.h0 for s in states), ref, rtol=1e-4)
    for s in states:
        assert p.flux_coeff * s.h0**3 * s.A0 == pytest.approx(p.J0, rel=1e-12)
        assert abs(_F(s.A0, s.h0, p.delta0)) < 1e-12
        dF = (_F(s.A0 + 1e-6, s.h0, p.delta0) - _F(s.A0 - 1e-6, s.h0, p.delta0)) / 2e-6
        assert s.sigma == pytest.approx(dF, rel=1e-6, abs=1e-9)
        assert s.stable == (dF < 0) == (s.branch == "upper")


def test_amplitude_stability_by_time_integration():
    """Start near each state at fixed h: the stable one attracts, the unstable one repels."""
    p = ThinLayerParams(delta0=0.9, J0=2.0)
    for s in steady.uniform_states(p):
        sol = solve_ivp(lambda t, A, s=s: _F(A, s.h0, p.delta0), (0, 200), [s.A0 * 1.01],
                        rtol=1e-10, atol=1e-12)
        end = sol.y[0, -1]
        assert (abs(end - s.A0) < 1e-6) == s.stable


def test_fold_is_the_least_flux_of_the_stable_branch():
    for δ in (0.6, 1.0, 1.5, 1.9):
        fd = steady.fold(δ, 0.025)
        q = 8 * (2 - δ) / (3 * π)
        h = np.geomspace(fd.h, 20 * fd.h, 200_001)
        A = (2 / 3) * (q + np.sqrt(np.maximum(q * q + 3 * (δ - 1 - π**2 / (4 * h**2)), 0)))
        assert fd.J0 == pytest.approx((0.025 * h**3 * A).min(), rel=1e-9)
        assert steady.amplitude_roots(fd.h * (1 - 1e-6), δ) == [0.0]
        assert len(steady.amplitude_roots(fd.h * (1 + 1e-6), δ)) == 3
        p = ThinLayerParams(delta0=δ, J0=fd.J0 * 1.001)
        assert steady.stable_uniform_state(p).A0 == pytest.approx(fd.A, rel=0.1)
        with pytest.raises(ValueError, match="J_fold"):
            steady.stable_uniform_state(p.replace(J0=fd.J0 * 0.999))
    assert steady.fold(0.3, 0.025) is None
    with pytest.raises(ValueError, match="no fluidized"):
        steady.stable_uniform_state(ThinLayerParams(delta0=0.3))


def test_longwave_stability_flag_matches_eigenvalues():
    """longwave_stable ⇔ no eigenvalue of the 2x2 problem with Re λ > 0 at small k."""
    k = np.geomspace(1e-3, 3e-2, 8)
    KX, KY = np.meshgrid(np.concatenate([-k, [0.0], k]), np.concatenate([[0.0], k]))
    for kw in ({}, {"J0": 0.2}, {"J0": 0.094}, {"delta0": 0.9, "J0": 2.0}):
        p = ThinLayerParams(**kw)
        for s in steady.uniform_states(p):
            λ = stability.growth_rates(p, s, KX, KY)[..., 0].real
            λ[0, len(k)] = -1.0  # the neutral mass mode at k = 0
            assert s.longwave_stable == bool(λ.max() <= 1e-12), (kw, s)
