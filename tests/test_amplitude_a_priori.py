"""The a priori test of the amplitude equation (``comparison.amplitude_a_priori``) on
fields whose answers are known: eq. 14's local root, exact columns, and a record whose
tendency is computed independently with spectral derivatives."""

import numpy as np
import pytest

from comparison.amplitude_a_priori import (
    amplitude_a_priori,
    column_amplitude_table,
    thin_local_amplitude,
)
from comparison.parameters import thin_layer_params
from comparison.saturation import PatternRecord
from fullmodel.column import solve_column
from thinlayer.coefficients import ModelCoefficients
from thinlayer.equations import amplitude_reaction

PHYSICS = {"physics.delta0": 1.5, "physics.beta": 3.14, "physics.G": 0.2, "physics.eta": 1.0,
           "physics.alpha_y": 0.5, "inlet.J0": 0.2}


def _coefficients():
    thin = thin_layer_params(delta0=1.5, beta=3.14, G=0.2, eta=1.0, alpha_y=0.5, J0=0.2)
    return thin, ModelCoefficients.from_params(thin)


def test_thin_local_amplitude_is_the_upper_root_or_zero():
    thin, c = _coefficients()
    h = np.linspace(0.5, 6.0, 200)
    delta = np.full_like(h, 1.5)
    A = thin_local_amplitude(h, delta, c)
    grown = A > 0
    assert grown.any() and (~grown).any()  # thick columns fluidized, thin ones solid
    lam = delta - 1 - c.linear / h**2
    q = c.quadratic * (2 - delta)
    assert np.max(np.abs((lam + q * A - c.cubic * A**2)[grown])) < 1e-12
    assert np.all(A[grown] >= q[grown] / (2 * c.cubic))  # the upper of the two roots
    assert np.all(q[~grown] ** 2 + 4 * c.cubic * lam[~grown] < 0)  # no root there


def test_column_table_holds_exact_columns_and_zero_below_the_fold():
    h = np.array([0.8, 2.3, 3.0])
    table = column_amplitude_table(h, [1.5, 1.6], G=0.2, eta=1.0, n=24)
    for hi in (2.3, 3.0):
        for d in (1.5, 1.6):
            exact = solve_column(hi, d, G=0.2, eta=1.0, n=24).A
            assert table([[hi, d]])[0] == pytest.approx(exact, rel=1e-10)
    assert table([[0.8, 1.5]])[0] == 0.0  # only the solid column is that thin


def test_tendency_and_equilibrium_errors_match_an_independent_evaluation():
    """h(y) steady and uniform in x; A = eq. 14's local root + s t.  Then the measured
    ∂t A is s, A − A_eq is s t, and eq. 14's tendency is R(A, h) + ∂y²A, which is
    evaluated here with FFT derivatives on the same periodic grid."""
    thin, c = _coefficients()
    h0, Ly, ny, nx, s = 3.0, 20.0, 128, 12, 2e-3
    y = np.arange(ny) * Ly / ny
    x = np.linspace(0.0, 30.0, nx)
    t = np.linspace(0.0, 4.0, 5)
    h_y = h0 * (1 + 0.05 * np.cos(2 * np.pi * y / Ly))
    A_eq = thin_local_amplitude(h_y, np.full(ny, 1.5), c)
    h = np.broadcast_to(h_y[None, :, None], (t.size, ny, nx)).copy()
    A = A_eq[None, :, None] + s * t[:, None, None] + 0 * h
    A0 = float(A_eq.mean())
    rec = PatternRecord(model="full", t=t, x=x, y=y, h=h, A=A, Jx=None, Jy=None, h0=h0,
                        A0=A0, periodic=True, params=PHYSICS)
    got = amplitude_a_priori(rec, t_from=0.0, table_points=(3, 2), column_cells=24)
    ky = 2 * np.pi * np.fft.fftfreq(ny, d=Ly / ny)
    keep = (x >= x[0] + 2 * (x[1] - x[0])) & (x <= 0.9 * 30.0)
    At = A[:, :, keep]
    d2 = np.real(np.fft.ifft(-(ky**2)[None, :, None] * np.fft.fft(At, axis=1), axis=1))
    tendency = amplitude_reaction(At, h[:, :, keep], 0.0, thin, c) + d2
    want = np.sqrt(((s - tendency) ** 2).mean()) / np.sqrt((tendency**2).mean())
    assert got["tendency_error_rms_over_rms_tendency"] == pytest.approx(want, rel=2e-3)
    assert got["measured_dA_dt_rms"] == pytest.approx(s, rel=1e-12)
    assert got["term_rms"]["self_advection"] == 0.0
    want_eq = np.sqrt(((s * t) ** 2).mean()) / A0
    assert got["A_minus_thin_equilibrium_rms_over_A0"] == pytest.approx(want_eq, rel=1e-10)
    assert got["solid_fraction"]["thin_equilibrium_zero"] == 0.0
