"""μ, α1, α2 measured from the 3D Stokes solution against the thin-layer integrals."""

import math

import numpy as np
import pytest
from mpi4py import MPI

from common.ansatz import ansatz_integrals
from fullmodel.coefficients import long_wave_limit, measure_all, measure_alpha2, measure_mu

REF = ansatz_integrals()


@pytest.mark.parallel
def test_mu_converges_to_the_ansatz_integral_under_layer_refinement():
    # One column of cells (the flow is x, y-uniform); layers nz = 8, 16, 32.
    # Measured: errors 5.8e-6, 1.0e-6, 2.3e-7, rates 2.5, 2.2 (3.1, 3.0 from nz = 2).
    nzs = (8, 16, 32)
    errors = np.array([abs(measure_mu(nz, nx=1, ny=1).value - REF.mu) for nz in nzs])
    rates = np.log2(errors[:-1] / errors[1:])
    assert np.all(rates > 1.9), (errors, rates)
    assert errors[-1] < 3e-6 * REF.mu


def test_long_wave_limit_recovers_an_even_polynomial():
    ks = np.array([0.4, 0.2, 0.1])
    a0, err = long_wave_limit(ks, 0.3 - 0.5 * ks**2 + 0.2 * ks**4)
    assert a0 == pytest.approx(0.3, abs=1e-12)
    assert err < 2e-3


@pytest.fixture(scope="module")
def measured():
    return measure_all(nz=4, k=0.2, ny=16, levels=2)


@pytest.mark.parallel
def test_alpha2_and_paper_alpha1_match_the_thin_layer_integrals(measured):
    a2, a1 = measured["alpha2"], measured["alpha1"]["paper"]
    assert abs(a2["value"] - REF.alpha2) < a2["error_estimate"]
    assert abs(a1["value"] - REF.alpha1) < a1["error_estimate"]
    assert a2["error_estimate"] < 0.01 * REF.alpha2
    assert a1["error_estimate"] < 0.02 * REF.alpha1


@pytest.mark.parallel
def test_traction_free_alpha1_is_shifted_by_the_surface_stress(measured):
    # Under traction_free the surface carries η ∂z vy = (1-ρ) αy ∂y h = A αy ∂y h:
    # an extra Jy = A αy h² ∂y h / (2η), i.e. α1 - 1/2 = (8π - 48)/(2π³) ≈ -0.369.
    expected = REF.alpha1 - 0.5
    a1 = measured["alpha1"]["traction_free"]
    assert expected == pytest.approx((8 * math.pi - 48) / (2 * math.pi**3), rel=1e-12)
    assert abs(a1["value"] - expected) < a1["error_estimate"]
    assert a1["error_estimate"] < 0.02 * abs(expected)


@pytest.mark.parallel
def test_one_rank_and_all_ranks_measure_the_same_fluxes():
    world, alone = MPI.COMM_WORLD, MPI.COMM_SELF
    for solver in ("direct", "iterative"):
        mu_all = measure_mu(8, solver=solver, comm=world).value
        mu_one = measure_mu(8, solver=solver, comm=alone).value
        assert mu_all == pytest.approx(mu_one, rel=1e-9)
        a2_all = measure_alpha2(0.2, 4, solver=solver, comm=world).value
        a2_one = measure_alpha2(0.2, 4, solver=solver, comm=alone).value
        assert a2_all == pytest.approx(a2_one, rel=1e-8)
