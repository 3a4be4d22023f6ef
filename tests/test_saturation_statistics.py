"""The saturation study's statistics (``comparison.saturation``) on fields whose answers
are known in closed form: a modulation a(x) cos(ky y) has rms a/√2; a wave travelling
across at speed v has C(τ) = cos(k v τ); fluxes built from the thin-layer formulas give
zero a-priori error; a prescribed roll gives corr(v_z, δh) = ±1."""

import h5py
import numpy as np
import pytest

from comparison import saturation
from comparison.parameters import thin_layer_params
from thinlayer.coefficients import ModelCoefficients

H0, A0, LX, LY = 2.0, 0.6, 100.0, 40.0
PARAMS = {"physics.delta0": 1.5, "physics.beta": 3.14, "physics.G": 0.2, "physics.eta": 1.0,
          "physics.alpha_y": 0.5, "inlet.J0": 0.2, "mesh.nz": 4}


def _record(h, A, t, x, y, **kw):
    return saturation.PatternRecord(model="full", t=t, x=x, y=y, h=h, A=A, h0=H0, A0=A0,
                                    periodic=True, params=PARAMS, **kw)


def _grid(nt=41, nx=101, ny=40):
    return np.linspace(0, 200, nt), np.linspace(0, LX, nx), np.arange(ny) * LY / ny


def test_modulation_and_downstream_profile_of_a_saturating_envelope():
    t, x, y = _grid()
    kappa, x_sat, a_sat, m = 0.1, 60.0, 0.2, 3
    ky = 2 * np.pi * m / LY
    # a(x) = a_sat min(1, e^{κ(x - x_sat)}): exponential, then a plateau.
    envelope = a_sat * np.minimum(1.0, np.exp(kappa * (x - x_sat)))
    h = H0 * (1 + envelope[None, None, :] * np.cos(ky * y)[None, :, None]) * np.ones((t.size, 1, 1))
    A = A0 * (1 + 0.5 * envelope[None, None, :] * np.cos(ky * y)[None, :, None]) * np.ones_like(h)
    rec = _record(h, A, t, x, y)
    mod = saturation.modulation(rec)
    assert np.allclose(mod["h"][0], envelope / np.sqrt(2), rtol=1e-12)
    assert np.allclose(mod["A"][0], 0.5 * envelope / np.sqrt(2), rtol=1e-12)
    prof = saturation.downstream_profile(rec, t_from=100.0, kappa_linear=kappa)
    assert prof["records"] == 21 and prof["t_from"] == 100.0
    # onset: where the envelope reaches half its plateau; the rate of its exponential part
    assert prof["onset_x"] == pytest.approx(x_sat - np.log(2) / kappa, abs=0.02)
    assert prof["linear_part_rate"] == pytest.approx(kappa, rel=1e-3)
    assert prof["far_rms_h_over_h0"] == pytest.approx(a_sat / np.sqrt(2))
    assert prof["nonlinear"] and prof["saturated"]
    # the same envelope without its plateau is not saturated
    growing = H0 * (1 + 1e-3 * np.exp(kappa * x)[None, None, :] * np.cos(ky * y)[None, :, None])
    rec2 = _record(growing * np.ones((t.size, 1, 1)), A, t, x, y)
    assert saturation.downstream_profile(rec2, 100.0, kappa)["saturated"] is False
    # nor is the plateau while it still grows in time (a front passing the far station)
    ramp = (1 + 0.01 * t)[:, None, None]
    rec3 = _record(H0 + (h - H0) * ramp, A, t, x, y)
    prof3 = saturation.downstream_profile(rec3, 100.0, kappa)
    assert prof3["far_rms_change_over_window"] == pytest.approx(np.log(3 / 2), rel=0.02)
    assert not prof3["steady_in_time"] and prof3["saturated"] is False
    assert prof["steady_in_time"] and prof["far_rms_change_over_window"] < 1e-12
    with pytest.raises(ValueError, match="fewer than two records"):
        saturation.window(rec, 500.0)
    # A trough deepening linearly in time: the thinnest point's rate, exactly.
    drain = 1e-3
    rec4 = _record(h - drain * H0 * t[:, None, None], A, t, x, y)
    mm = saturation.mass_and_mesh(rec4)
    assert mm["h_min_rate_last_quarter"] == pytest.approx(-drain, rel=1e-9)
    assert mm["h_min_over_h0_against_t"][0] == pytest.approx(h.min() / H0)
    assert saturation.mass_and_mesh(rec)["h_min_rate_last_quarter"] == pytest.approx(0, abs=1e-12)


def test_spectrum_stripes_and_autocorrelation_of_a_travelling_pattern():
    t, x, y = _grid(nt=401)
    m, v = 4, 0.05
    ky = 2 * np.pi * m / LY
    phase = ky * (y[None, :] - v * t[:, None])  # (t, y)
    h = H0 * (1 + 0.1 * np.cos(phase))[:, :, None] * np.ones((1, 1, x.size))
    rec = _record(h, np.ones_like(h) * A0, t, x, y)
    spec = saturation.far_end_spectrum(rec, t_from=0.0)
    assert spec["dominant_mode"] == m and spec["dominant_ky"] == pytest.approx(ky)
    assert spec["dominant_wavelength"] == pytest.approx(LY / m)
    stripes = saturation.stripe_events(rec)
    assert set(stripes["crests"]) == {m} and stripes["merges"] == stripes["splits"] == 0
    ac = saturation.autocorrelation(rec, t_from=0.0)
    lag = ac["lag"]
    assert np.allclose(ac["C"], np.cos(ky * v * lag), atol=1e-9)
    assert ac["decorrelation_time"] == pytest.approx(np.arccos(np.exp(-1)) / (ky * v),
                                                     abs=t[1] - t[0])
    assert ac["decorrelates_within_window"]
    # A steady pattern never decorrelates.
    steady = _record(h[:1].repeat(t.size, axis=0), rec.A, t, x, y)
    assert not saturation.autocorrelation(steady, 0.0)["decorrelates_within_window"]


def test_merges_and_splits_are_counted():
    t, x, y = _grid(nt=6)
    modes = [4, 4, 3, 3, 5, 5]  # one merge (4 -> 3), then two splits (3 -> 5)
    h = np.stack([H0 * (1 + 0.1 * np.cos(2 * np.pi * m * y / LY))[:, None] * np.ones(x.size)
                  for m in modes])
    s = saturation.stripe_events(_record(h, np.ones_like(h), t, x, y), t_from=0.0)
    assert list(s["crests"]) == modes and s["merges"] == 1 and s["splits"] == 2


def test_crest_statistics():
    t, x, y = _grid(nt=5)
    dh = 0.1 * np.cos(2 * np.pi * 3 * y / LY + 0.1)  # no sample on a zero of δh
    h = (H0 * (1 + dh))[None, :, None] * np.ones((t.size, 1, x.size))
    A = (A0 * (1 + 2 * dh))[None, :, None] * np.ones_like(h)
    speed = 0.3 - 0.5 * (h - H0)  # slower on the crests
    rec = _record(h, A, t, x, y, Jx=h * speed)
    c = saturation.crest_statistics(rec, t_from=0.0)
    assert c["corr_h_A"] == pytest.approx(1.0, abs=1e-12)
    assert c["corr_h_speed"] == pytest.approx(-1.0, abs=1e-12)
    crest = dh > 0
    assert c["mean_speed_crests"] == pytest.approx(np.mean(0.3 - 0.5 * H0 * dh[crest]))
    assert c["mean_speed_crests"] < c["mean_speed_troughs"]


def test_a_priori_fluxes_vanish_on_thin_layer_fluxes():
    t, x, y = _grid(nt=5, ny=64)
    Y = y[None, :, None]
    h = H0 * (1 + 0.2 * np.cos(2 * np.pi * 2 * Y / LY)) * np.ones((t.size, 1, x.size))
    A = A0 * (1 + 0.3 * np.sin(2 * np.pi * 3 * Y / LY)) * np.ones_like(h)
    c = ModelCoefficients.from_params(thin_layer_params(
        delta0=1.5, beta=3.14, G=0.2, eta=1.0, alpha_y=0.5, J0=0.2))
    dy = y[1] - y[0]

    def ddy(f):
        return (np.roll(f, -1, axis=1) - np.roll(f, 1, axis=1)) / (2 * dy)

    Jx = c.mu * h**3 * A
    grad_h, grad_A = -c.alpha1 * h**2 * A * ddy(h), c.alpha2 * h**3 * ddy(A)
    rec = _record(h, A, t, x, y, Jx=Jx, Jy=grad_h + grad_A)
    res = saturation.a_priori_fluxes(rec, t_from=0.0)
    assert res["Jx_rms_error_over_J0"] < 1e-14 and res["Jy_rms_error_over_rms_Jy"] < 1e-12
    assert res["coefficients"]["mu"] == c.mu
    # A measured Jy with twice the α1 term and no α2 term: the fit finds (2, 0).
    res = saturation.a_priori_fluxes(_record(h, A, t, x, y, Jx=Jx, Jy=2 * grad_h), 0.0)
    fit = res["Jy_best_fit_factors"]
    assert fit["alpha1_term"] == pytest.approx(2.0, abs=1e-10)
    assert fit["alpha2_term"] == pytest.approx(0.0, abs=1e-10)


@pytest.mark.parametrize("sense", [1.0, -1.0])
def test_secondary_flow_of_a_prescribed_roll(tmp_path, sense):
    """A roll pair per wavelength with v_z = s sin(πz/h) cos(ky y): upwelling under the
    crests (s > 0) or under the troughs (s < 0)."""
    nx, ny, nz, m = 5, 24, 5, 2
    ky = 2 * np.pi * m / LY
    xs, ys = np.linspace(0, 20, nx), np.linspace(0, LY, ny + 1)
    h_of_y = H0 * (1 + 0.1 * np.cos(ky * ys))
    pts, vel = [], []
    for x in xs:
        for j, y in enumerate(ys):
            for k in range(nz + 1):
                z = h_of_y[j] * k / nz
                pts.append((x, y, z))
                vz = sense * np.sin(np.pi * z / h_of_y[j]) * np.cos(ky * y)
                # ∂y v_y + ∂z v_z = 0 (h's variation aside)
                vy = (-sense * np.pi / (h_of_y[j] * ky) * np.cos(np.pi * z / h_of_y[j])
                      * np.sin(ky * y))
                vel.append((0.2 * z, vy, vz))
    path = tmp_path / "fields_00003.h5"
    with h5py.File(path, "w") as f:
        f["Mesh/mesh/geometry"] = np.array(pts)
        f["Function/velocity/12_5"] = np.array(vel)
    flow = saturation.secondary_flow(tmp_path, x_station=15.0, periodic=True)
    assert flow["t"] == 12.5 and flow["x"] == 15.0
    assert flow["vy"].shape == (ny, nz + 1)
    assert flow["corr_vz_mid_h"] == pytest.approx(sense, abs=1e-9)
    # the surface flow leaves the crests where fluid rises under them
    assert np.sign(flow["corr_surface_divergence_h"]) == np.sign(sense)
    assert flow["corr_vy_low_top"] == pytest.approx(-1.0, abs=1e-9)  # a roll overturns


def test_grid_scale_content_of_a_smooth_pattern_and_of_a_planted_odd_even_mode():
    """A smooth m = 3 modulation has no modes shorter than 3 dy and second differences
    of (2π m/ny)² a; adding b (−1)^j across y puts exactly b/h0 at the Nyquist mode and
    4b/h0 into the second differences across y, none along x."""
    t, x, y = _grid(nt=3)
    m, a, b = 3, 0.2, 0.05
    ny = y.size
    smooth = H0 * (1 + a * np.cos(2 * np.pi * m * y / LY))[None, :, None] * np.ones(
        (t.size, 1, x.size))
    rec = _record(smooth, np.ones_like(smooth) * A0, t, x, y)
    g = saturation.grid_scale(rec)
    assert np.max(g["max_short_mode_amplitude"]) < 1e-14
    assert g["max_second_difference_y"][0] == pytest.approx(
        a * 4 * np.sin(np.pi * m / ny) ** 2, rel=0.02)
    assert np.max(g["max_second_difference_x"]) < 1e-14
    odd_even = smooth + b * (-1.0) ** np.arange(ny)[None, :, None]
    g2 = saturation.grid_scale(_record(odd_even, np.ones_like(smooth) * A0, t, x, y))
    assert g2["max_short_mode_amplitude"] == pytest.approx(b / H0, rel=1e-12)
    assert g2["max_second_difference_y"][0] == pytest.approx(
        4 * b / H0 + a * 4 * np.sin(np.pi * m / ny) ** 2, rel=0.02)


def test_onset_distances_of_linear_amplification_give_back_kappa():
    """A mode fed with amplitude c ε and amplified like e^{κx}: rms δh/h0 = c ε e^{κx}/√2
    reaches L at x_L = ln(√2 L/(c ε))/κ, a line of slope 1/κ in ln(1/ε) at every L."""
    t, x, y = _grid(nx=401)
    kappa, c, ky = 0.09, 0.5, 2 * np.pi / LY
    eps, levels = [0.0025, 0.005, 0.01, 0.02, 0.04], [0.02, 0.05, 0.1, 0.2]
    tables = []
    for e in eps:
        amp = np.minimum(c * e * np.exp(kappa * x), 0.3)  # capped: a saturated far field
        h = H0 * (1 + amp[None, None, :] * np.cos(ky * y)[None, :, None]) * np.ones((t.size, 1, 1))
        tables.append(saturation.onset_distances(_record(h, A0 + 0 * h, t, x, y), 100.0, levels))
    for e, tab in zip(eps, tables, strict=True):
        for L in levels:  # linear interpolation of an exponential between records 0.25 apart
            assert tab["x_level"][f"{L:g}"] == pytest.approx(
                np.log(np.sqrt(2) * L / (c * e)) / kappa, abs=2e-3)
    # the profile's own rate over x/Lx in [0.15, 0.55], where the weakest run stays linear
    assert tables[0]["profile_rate"] == pytest.approx(kappa, rel=1e-9)
    assert tables[0]["rate_window_x"] == pytest.approx([15.0, 55.0])
    fits = saturation.onset_against_noise(eps, tables, levels)
    for L in levels:
        assert fits[f"{L:g}"]["points"] == len(eps)
        assert fits[f"{L:g}"]["kappa"] == pytest.approx(kappa, rel=1e-4)
        assert fits[f"{L:g}"]["residual_rms"] < 2e-3
    # a run that is not analysed (None) and a level no run reaches are skipped, not fitted
    assert all(tab["x_level"]["0.5"] is None for tab in (
        saturation.onset_distances(_record(h, A0 + 0 * h, t, x, y), 100.0, [0.5]),))
    fits = saturation.onset_against_noise(eps, tables[:2] + [None] * 3, [0.02])
    assert fits["0.02"] == {"points": 2, "slope": None}
