"""The uniform column against an independent reference (scipy's collocation BVP
solver) and against the thin-layer model as A → 0."""

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_bvp

from common.ansatz import ansatz_integrals
from fullmodel.column import ColumnError, solve_column


def reference_column(h, delta, A_guess):
    """ρ'' = -ρ(1-ρ)(ρ-δ), ρ(0)=1, ρ'(h)=0 by scipy.solve_bvp; A and Jx by quadrature."""
    z = np.linspace(0, h, 400)
    y0 = np.vstack([1 - A_guess * np.sin(np.pi * z / (2 * h)),
                    -A_guess * np.pi / (2 * h) * np.cos(np.pi * z / (2 * h))])
    sol = solve_bvp(lambda z, y: np.vstack([y[1], -y[0] * (1 - y[0]) * (y[0] - delta)]),
                    lambda ya, yb: np.array([ya[0] - 1, yb[1]]), z, y0, tol=1e-10,
                    max_nodes=100000)
    assert sol.success
    rho = lambda s: sol.sol(s)[0]  # noqa: E731
    A = 2 / h * quad(lambda s: (1 - rho(s)) * math.sin(math.pi * s / (2 * h)), 0, h,
                     epsabs=1e-13)[0]
    Jx = quad(lambda s: (1 - rho(s)) * (h - s) ** 2, 0, h, epsabs=1e-13)[0]  # G = η = 1
    return A, Jx


@pytest.mark.parallel
def test_column_matches_independent_bvp_solution_with_fourth_order_functionals():
    h, delta = 4.1, 1.2
    A_ref, J_ref = reference_column(h, delta, 1.0)
    errors = []
    for n in (4, 8, 16):
        c = solve_column(h, delta, n=n)
        errors.append(abs(c.A - A_ref))
        assert c.Jx == pytest.approx(J_ref, rel=1e-3)
    rates = np.log2(np.array(errors[:-1]) / errors[1:])
    # P2: functionals of ρ converge at twice the L2 order of the error in the gradient.
    assert np.all(rates > 3.5), (errors, rates)
    fine = solve_column(h, delta, n=64)
    assert fine.A == pytest.approx(A_ref, rel=1e-7)
    assert fine.Jx == pytest.approx(J_ref, rel=1e-7)


@pytest.mark.parallel
def test_ansatz_misfit_and_flux_ratio_tend_to_thin_layer_values_as_A_vanishes():
    delta = 1.5
    h_crit = math.pi / (2 * math.sqrt(delta - 1))  # Λ = 0: ρ ≡ 1 loses stability
    mu = ansatz_integrals().mu
    states = [solve_column(h_crit * f, delta, branch="lower", n=32) for f in (0.95, 0.99, 0.998)]
    As = np.array([s.A for s in states])
    misfits = np.array([s.ansatz_misfit for s in states])
    assert np.all(np.diff(As) < 0) and As[-1] < 0.01
    flux_errors = np.array([abs(s.Jx_over_h3A - mu) for s in states])
    # Both vanish linearly in A: fitted log-log slopes between the two smallest A.
    slope = lambda e: np.log(e[-1] / e[-2]) / np.log(As[-1] / As[-2])  # noqa: E731
    assert slope(misfits) == pytest.approx(1.0, abs=0.1)
    assert slope(flux_errors) == pytest.approx(1.0, abs=0.1)
    assert misfits[-1] < 0.03 * As[-1] and flux_errors[-1] < 0.01 * As[-1]


def test_column_refuses_bad_input_and_the_solid_state():
    with pytest.raises(ValueError):
        solve_column(-1.0, 1.2)
    with pytest.raises(ValueError):
        solve_column(2.0, 2.5)
    with pytest.raises(ColumnError, match="solid state"):
        solve_column(1.0, 1.2)  # Λ < 0 and no fluidized branch: Newton finds ρ ≡ 1
