"""The full model's exact linear theory (fullmodel.stability) against independent paths:
polynomial exactness of the collocation, the FEM column of fullmodel.column, the exact
kinematic wave speed dJ/dh, the thin-layer theory where its ansatz is exact (A → 0), the
3D time-dependent code (comparison.growth), and its own symmetries and convergence."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from common.ansatz import ansatz_integrals
from fullmodel import stability as st
from fullmodel.column import solve_column
from fullmodel.params import Physics
from thinlayer import stability as thin
from thinlayer.params import ThinLayerParams

REPORT = dict(G=0.2, eta=1.0, alpha_y=0.5, delta0=1.5, beta=3.14)  # the report's point


def _layer(closure="paper", N=24, h0=2.3, **kw):
    ph = Physics(**(REPORT | kw | {"closure": closure}))
    return st.LinearLayer(st.base_state(h0, ph, N), ph)


def test_chebyshev_differentiation_and_quadrature_are_exact_for_polynomials():
    col = st.Column.build(12, 2.0)
    p = col.z**7 - 3 * col.z**2
    assert np.max(np.abs(col.D @ p - (7 * col.z**6 - 6 * col.z))) < 1e-10
    assert np.max(np.abs(col.D2 @ p - (42 * col.z**5 - 6))) < 1e-8
    assert abs(col.weights @ p - (2.0**8 / 8 - 2.0**3)) < 1e-12


def test_base_state_matches_the_fem_column_and_its_flux():
    ph = Physics(**REPORT)
    base = st.base_state(2.3, ph, 32)
    fem_col = solve_column(2.3, 1.5, G=0.2, eta=1.0, n=128)
    assert abs(base.A - fem_col.A) < 1e-7
    assert abs(base.J / fem_col.Jx - 1) < 1e-7
    assert abs(base.rho_surface - fem_col.rho[-1]) < 1e-7
    # J0 -> h0 inverts the flux on the upper branch.
    again = st.base_state_for_flux(base.J, ph, 32)
    assert abs(again.h0 - 2.3) < 1e-10


def test_eigenvalues_converge_spectrally_in_z():
    lam = [_layer(N=N).growth(0.1, 0.3) for N in (12, 16, 24, 32)]
    errors = [abs(x - lam[-1]) for x in lam[:-1]]
    assert errors[0] > errors[1] > 0
    assert errors[2] < 1e-10 * abs(lam[-1])


def test_the_resolved_spectrum_is_the_part_two_resolutions_agree_on():
    layer = _layer(N=16)
    everything, resolved = layer.eigenvalues(0.1, 0.3), st.converged_eigenvalues(layer, 0.1, 0.3)
    assert 3 <= len(resolved) < len(everything)
    assert resolved[0] == everything[0]  # the leading mode is resolved
    # What is kept agrees with N = 48 as well.
    ref = _layer(N=48).eigenvalues(0.1, 0.3)
    assert all(np.min(np.abs(ref - lam)) < 1e-5 * max(1, abs(lam)) for lam in resolved)


def test_mass_mode_and_symmetries():
    layer = _layer()
    assert abs(layer.eigenvalues(0.0, 0.0)).min() < 1e-12  # the neutral mass mode at k = 0
    for kx, ky in ((0.07, 0.3), (0.2, 0.05)):
        lam = layer.growth(kx, ky)
        assert abs(layer.growth(kx, -ky) - lam) < 1e-12
        assert abs(layer.growth(-kx, ky) - np.conj(lam)) < 1e-12  # real problem, real kx
    assert abs(layer.growth(0.0, 0.3).imag) < 1e-14  # kx = 0: the operator is real


@pytest.mark.parametrize("delta0", [1.0, 1.4, 1.8])
def test_a_flux_just_above_the_fold_has_its_column(delta0):
    """The report's exact B = 0 line samples J0 = 1.0001 J_fold, where J - J_fold ~
    sqrt(h - h_fold) puts h0 about 1e-10 above the fold: the state exists, above the fold,
    and carries J0 to the resolution of h there (Newton from the branch's far state
    stalled at round-off on one machine, which ended the main job, 2026-12-18)."""
    branch = st.FluxBranch(Physics(**(REPORT | {"delta0": delta0})), 16)
    J0 = 1.0001 * branch.J_fold
    state = branch.state(J0)
    assert state.h0 >= branch.h_fold
    assert abs(state.J / J0 - 1) < 1e-3
    assert state.A > 0


def test_wave_speed_is_the_slope_of_the_flux_along_the_branch():
    """At long waves the slow mode is quasi-static: c = dJ/dh of the uniform states, here
    from fullmodel.column's FEM columns (an independent code path)."""
    layer = _layer()
    h, dh = 2.3, 1e-3
    J = [solve_column(h + s * dh, 1.5, G=0.2, eta=1.0, n=128).Jx for s in (-2, -1, 1, 2)]
    slope = (8 * (J[2] - J[1]) - (J[3] - J[0])) / (12 * dh)
    assert abs(st.wave_speed(layer) / slope - 1) < 1e-6


def test_long_wave_limits_approach_the_thin_layer_theory_linearly_in_A():
    """On the lower branch near h_c = π/(2√(δ-1)) the ansatz is exact as A → 0: the full
    model's B and c tend to the reduced ones (same δ, h, A), the differences ∝ A."""
    delta, c = 1.5, ansatz_integrals()
    hc = math.pi / (2 * math.sqrt(delta - 1))
    p = ThinLayerParams(delta0=delta, beta=0.0, flux_coeff=c.mu * 0.2, alpha_y=0.5, eta=1.0)
    rows = []
    for f in (0.98, 0.99, 0.995):
        ph = Physics(**(REPORT | {"beta": 0.0}))
        base = st.base_state(f * hc, ph, 24, branch="lower")
        layer = st.LinearLayer(base, ph)
        eps = 1e-4 / base.h0  # well below σ/c, which vanishes with A
        B, speed = st.longwave_B(layer, eps), st.wave_speed(layer, eps)
        lw = thin.longwave(p, base.h0, base.A)
        rows.append((base.A, abs(B / lw["B"] - 1), abs(speed / lw["advection_speed"] - 1)))
    A, dB, dc = map(np.array, zip(*rows, strict=True))
    assert np.all(np.diff(A) < 0) and np.all(np.diff(dB) < 0) and np.all(np.diff(dc) < 0)
    assert dB[-1] < 1e-3 and dc[-1] < 3e-3
    for d in (dB, dc):  # linear in A: d/A constant to 25 % over a factor 2 in A
        ratio = d / A
        assert abs(ratio[-1] / ratio[-2] - 1) < 0.25


def test_spatial_roots_are_roots_and_the_downstream_root_grows_like_the_long_wave_limit():
    layer = _layer()
    for k in layer.spatial_roots(0.0, 0.2)[:4]:
        assert abs(st.slow_mode(layer, k, 0.2)) < 1e-8 or \
            np.min(np.abs(layer.eigenvalues(k, 0.2))) < 1e-8
    kappa, kx = st.spatial_growth(layer, 0.2)
    assert abs(st.slow_mode(layer, kx, 0.2)) < 1e-9
    assert kappa > 0 and abs(kx.real) < 1e-8  # a stationary mode grows without oscillating
    # k0 → 0: κ → B k0² / c of the full model's own long-wave coefficients.
    k0 = 0.02
    kappa0 = st.spatial_growth(layer, k0)[0]
    estimate = st.longwave_B(layer) * k0**2 / st.wave_speed(layer)
    assert abs(kappa0 / estimate - 1) < 0.02


def test_the_spatial_rate_of_a_forced_frequency_follows_the_stationary_root():
    """kx(ω) solves λ(kx, k0) = iω on the stationary mode's branch: at ω = 0 it is the
    stationary root, and κ(ω) = -Im kx(ω) falls from there (the noise-driven chute's
    response is a sum over these); a grid that does not start at 0 is refused."""
    layer = _layer()
    k0 = 0.4323
    omegas = np.linspace(0.0, 0.12, 7)
    kx = st.spatial_growth_at_frequencies(layer, k0, omegas)
    kappa0, k_stationary = st.spatial_growth(layer, k0)
    assert kx[0] == k_stationary
    for w, k in zip(omegas, kx, strict=True):
        assert abs(st.slow_mode(layer, k, k0) - 1j * w) < 1e-8
    kappa = -kx.imag
    assert np.all(np.diff(kappa) < 0) and kappa[0] == kappa0
    with pytest.raises(st.StabilityError):
        st.spatial_growth_at_frequencies(layer, k0, [0.1, 0.2])


def test_band_and_absolute_growth_at_the_report_point():
    layer = _layer()
    band = st.transverse_band(layer)
    assert 0.3 < band["ky_max"] * 2.3 < 2.0 and band["growth_max"] > 0
    # Gn = 0: nothing restores a short wave; the rate decays like ky⁻² without changing sign.
    assert band["ky_band"] == "unbounded"
    rate = st.transverse_growth(layer, [5 / 2.3, 10 / 2.3])
    assert np.all(rate > 0) and abs(rate[1] * 4 / rate[0] - 1) < 0.1
    # With the static stress of the surface slope (Gn > 0) the band closes above.
    closed = st.transverse_band(_layer(Gn=0.2))
    assert isinstance(closed["ky_band"], float) and closed["ky_band"] > closed["ky_max"]
    assert st.transverse_growth(_layer(Gn=0.2), [1.01 * closed["ky_band"]])[0] < 0
    # Convective: every pinch point at ky_max decays.
    absolute = st.absolute_growth(layer, band["ky_max"])
    assert absolute is not None and absolute < 0


@pytest.mark.slow
@pytest.mark.serial
@pytest.mark.parametrize("closure", ["paper", "traction_free"])
def test_3d_transverse_growth_converges_to_the_exact_rate(closure):
    """comparison.growth's 3D runs (walls, Ly = π/ky) against the exact rate: the difference
    falls under refinement in z and y.  Measured (nz × cells per half wave 3×6, 4×8, 6×12):
    paper 1.10 %, 0.60 %, 0.40 % (first order, the walls' O(Δy)); traction_free 0.37 %,
    0.21 %, 0.095 %.  (An initial amplitude of 1e-5 instead of 1e-3 drowns the mode in the
    3D solution's own small background, a few 1e-3 of λ; 1e-3 stays linear over the run.)"""
    from comparison.growth import transverse_growth

    h0, delta, ky = 1.9, 1.7, 0.2
    ph = Physics(G=0.0, eta=1.0, alpha_y=0.5, delta0=delta, closure=closure)
    exact = st.LinearLayer(st.base_state(h0, ph, 24), ph).growth(0.0, ky).real
    errors = []
    for nz, ny in ((3, 6), (6, 12)):
        run = transverse_growth(ky, closure, h0=h0, delta0=delta, alpha_y=0.5, nz=nz, ny=ny,
                                amplitude=1e-3, t_end=80.0, dt_max=2.0)
        assert run["lambda_change"] < 1e-2 * run["lambda"]
        errors.append(abs(run["lambda"] / exact - 1))
    assert errors[1] < 0.6 * errors[0] and errors[1] < 6e-3


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "fullmodel", "stability", *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_prints_one_json_object():
    res = _cli("--delta0", "1.7", "--G", "0.2", "--alpha-y", "0.5", "--h0", "1.9",
               "--ky", "0.1", "0.2", "--no-absolute", "--n", "16", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    for key in ("h0", "rho_surface", "wave_speed", "B", "growth", "growth_max", "ky_max",
                "ky_band", "spatial_growth", "n", "convergence"):
        assert key in out
    assert [row[0] for row in out["growth"]] == [0.1, 0.2]
    assert out["convergence"]["growth_max"] < 1e-8


@pytest.mark.parametrize("args, message", [
    (["--J0", "1e-4"], "below the least flux"),
    (["--J0", "0.2", "--eta", "-1"], "eta"),
    (["--J0", "0.2", "--delta0", "2.5"], "delta"),
])
def test_cli_refuses_bad_input_with_one_message(args, message):
    base = ["--delta0", "1.5", "--G", "0.2", "--alpha-y", "0.5"]
    res = _cli(*(base + args))
    assert res.returncode == 2
    assert message in res.stderr and "Traceback" not in res.stderr
    assert res.stdout == ""
