"""comparison.temporal against analytic references: the Landau equation's exact
solution, a manufactured convergence sequence and a synthetic trough (no solve)."""

import numpy as np
import pytest

from comparison import temporal
from comparison.saturation import PatternRecord


def _landau(t, a0, lam, c):
    """The exact solution of da/dt = λ a + c a³ (c > 0 blows up at finite t)."""
    g = np.exp(2 * lam * t)
    return a0 * np.sqrt(g / (1 - (c * a0**2 / lam) * (g - 1)))


@pytest.mark.parametrize("c", [0.25, -0.5])
def test_landau_fit_recovers_the_linear_rate_and_the_cubic_coefficient(c):
    lam, a0, h0 = 0.0183, 0.01, 2.0
    t_blow = np.log1p(lam / (c * a0**2)) / (2 * lam) if c > 0 else np.inf
    t = np.arange(0.0, min(220.0, 0.99 * t_blow), 0.5)
    a = _landau(t, a0, lam, c)
    rates = temporal.amplitude_rates(t, h0 * a, h0)
    assert rates["amplitude"].size >= 4
    fit = temporal.landau_fit(rates)
    # The bins' slopes are secants of d ln a/dt = λ + c a²: errors of the bin width's order.
    assert fit["lambda0"] == pytest.approx(lam, rel=2e-3)
    assert fit["c"] == pytest.approx(c, rel=5e-2)
    assert fit["subcritical"] is (c > 0)


def test_amplitude_rates_skip_the_transient_and_stop_at_the_top():
    t = np.linspace(0.0, 400.0, 801)
    a = 0.01 * np.exp(0.02 * t)
    r = temporal.amplitude_rates(t, a, 1.0, top=0.2)
    assert r["amplitude"].min() >= 0.02 and r["amplitude"].max() <= 0.2
    assert np.allclose(r["rate"], 0.02, rtol=1e-10)


def test_convergence_gives_the_order_and_the_limit_of_a_manufactured_sequence():
    h = np.array([4.0, 2.0, 1.0, 0.5])
    q = 300.0 + 2.5 * h**3
    out = temporal.convergence(h, q)
    assert out["observed_orders"] == pytest.approx([3.0, 3.0])
    assert out["richardson_limits"] == pytest.approx([300.0, 300.0])
    # differences that do not shrink give no order
    assert temporal.convergence(h[:3], [1.0, 2.0, 4.0])["observed_orders"] == [None]


def test_mode_amplitude_and_trough_widths_of_a_synthetic_profile():
    ny, Ly, h0 = 40, 20.0, 2.0
    y = np.arange(ny) * Ly / ny
    h = h0 * (1.0 + 0.3 * np.cos(2 * np.pi * (y / Ly - 0.1)))
    assert temporal.mode_amplitude(h[None, :])[0] == pytest.approx(0.3 * h0, rel=1e-12)
    assert temporal.mode_amplitude(h[None, :], m=2)[0] < 1e-12
    # A trough at the seam (y = 0.6 Ly, wrapped) with a one-cell pit in it.
    h = h0 * (1.0 - 0.8 * np.exp(-(((y / Ly - 0.6 + 0.5) % 1 - 0.5) * Ly / 2.0) ** 2))
    k = int(np.argmin(h))
    h[k] = 0.1 * h0
    field = np.repeat(h[None, :, None], 3, axis=2)
    rec = PatternRecord(model="full", t=np.array([7.0]), x=np.array([0.0, 1.0, 2.0]), y=y,
                        h=field, A=np.ones_like(field), h0=h0, A0=1.0, periodic=True,
                        params={})
    tr = temporal.trough(rec)
    assert tr["h_min_over_h0"] == pytest.approx(0.1) and tr["y_min"] == pytest.approx(y[k])
    assert tr["pit_width_cells"] == 1
    # below the half depth (0.1 + ⟨h⟩/h0)/2: the Gaussian's width at that level, in cells
    level = 0.5 * (0.1 + h.mean() / h0)
    expected = int(np.sum(h / h0 < level))
    assert tr["half_depth_width_cells"] == expected and expected > 3
    assert tr["half_depth_width_over_h0"] == pytest.approx(expected * (Ly / ny) / h0)
