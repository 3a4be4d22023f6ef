r"""The full model's exact linear theory (``fullmodel.stability``): cost, convergence, and
what it says about the reduced model.

Sections of the JSON (``benchmarks/results/fullmodel_stability.json``):

- ``timing``: one converged λ(ky) (N = 24, best of 20) and the band map's cost;
- ``convergence``: leading λ at a few (kx, ky) for N = 12 … 48 (spectral: the change from
  N to N + 8 is the error estimate);
- ``points``: at the report's operating point and at the paper's Fig.-3 caption point
  (μ = 0.025 read as the flux coefficient, so G/η = μ / (2(π²-8)/π³)), both closures:
  full against reduced — h0, A0, c, B, ky_max h0, growth_max, band edge, κ(k0) over the
  band, absolute growth (convective or absolute);
- ``against_3d``: the committed 3D measurements (``benchmarks/results/report_full``,
  ``fullmodel_growth*.json``) next to the exact values at their parameters;
- ``band_map``: the δ0-J0 plane at 40 × 40 (``--map-points``), full and reduced:
  growth_max, ky_max h0, the band edge in units of 1/h0;
- ``normal_gravity``: Gn/αy at which the band closes (B = 0) at both points, and the band
  at Gn = G cot φ for φ = 25 … 40°.

    python benchmarks/fullmodel_stability.py [--short] [--output FILE] [--map-points 40]

``--short`` (CI): the report point under the paper closure only, 2 spatial k0, no
inclination sweep, a 3 × 3 map; records, asserts nothing.  The
benchmark runs on one core (numpy with OPENBLAS_NUM_THREADS=1); say in ``--note`` what
else ran.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import time

import numpy as np

from common.ansatz import ansatz_integrals
from common.cli import add_output_option
from common.serialize import json_dumps
from fullmodel import stability as st
from fullmodel.params import Physics
from thinlayer import stability as thin
from thinlayer.params import ThinLayerParams
from thinlayer.steady import stable_uniform_state

ROOT = pathlib.Path(__file__).resolve().parents[1]
MU = ansatz_integrals().mu
POINTS = {
    "report": dict(delta0=1.5, G=0.2, eta=1.0, alpha_y=0.5, beta=3.14, J0=0.2),
    "paper_fig3": dict(delta0=1.5, G=0.025 / MU, eta=1.0, alpha_y=0.04, beta=3.14, J0=1.75),
}


def physics(point, closure="paper", Gn=0.0, **over):
    kw = {k: v for k, v in (point | over).items() if k != "J0"}
    return Physics(**kw, Gn=Gn, closure=closure)


def reduced_params(point, closure="paper"):
    p = ThinLayerParams(delta0=point["delta0"], beta=point["beta"], flux_coeff=MU * point["G"]
                        / point["eta"], alpha_y=point["alpha_y"], eta=point["eta"],
                        J0=point["J0"])
    return p


def reduced_coefficients(p, closure):
    """Under traction_free the full model's α1 is the paper's minus αy/(2η)."""
    import dataclasses

    from thinlayer.coefficients import ModelCoefficients

    c = ModelCoefficients.from_params(p)
    if closure == "traction_free":
        c = dataclasses.replace(c, alpha1=c.alpha1 - 0.5 * p.alpha_y / p.eta)
    return c


def timing():
    layer = st.layer_for(physics(POINTS["report"]), J0=0.2, N=24)
    best = math.inf
    for _ in range(20):
        t0 = time.perf_counter()
        layer.growth(0.0, 0.3)
        best = min(best, time.perf_counter() - t0)
    t0 = time.perf_counter()
    st.layer_for(physics(POINTS["report"]), J0=0.2, N=24)
    return {"lambda_ms": 1e3 * best, "N": 24, "state_for_flux_ms":
            1e3 * (time.perf_counter() - t0)}


def convergence():
    ph = physics(POINTS["report"])
    rows = []
    for kx, ky in ((0.0, 0.2), (0.1, 0.3), (0.0, 2.0), (0.05 - 0.05j, 0.215)):
        values = {}
        for N in (12, 16, 24, 32, 40, 48):
            layer = st.LinearLayer(st.base_state(2.3, ph, N), ph)
            values[N] = layer.growth(kx, ky)
        ref = values[48]
        rows.append({"kx": kx, "ky": ky, "h0": 2.3, "lambda": {N: v for N, v in values.items()},
                     "error_vs_N48": {N: abs(v - ref) for N, v in values.items() if N < 48}})
    return rows


def point_comparison(name, closure, k0_count):
    point = POINTS[name]
    t0 = time.perf_counter()
    layer = st.layer_for(physics(point, closure), J0=point["J0"], N=24)
    band = st.transverse_band(layer)
    p = reduced_params(point)
    coeffs = reduced_coefficients(p, closure)
    state = stable_uniform_state(p)
    lw = thin.longwave(p, state.h0, state.A0, coeffs)
    h0 = layer.base.h0
    out = {"closure": closure, "full": {
        "h0": h0, "A0": layer.base.A, "rho_surface": layer.base.rho_surface,
        "wave_speed": st.wave_speed(layer), "B": st.longwave_B(layer), **band,
        "ky_max_h0": band["ky_max"] * h0 if band["ky_max"] else None,
        "wavelength_over_h0": 2 * math.pi / (band["ky_max"] * h0) if band["ky_max"] else None}}
    # The reduced model with the closure's α1, at its own state.
    M = lambda kx, ky: thin._matrix(thin._lin(p, state.h0, state.A0, coeffs), kx, ky)  # noqa: E731
    ky = np.geomspace(1e-3, 3.0, 600) / state.h0
    g = np.array([np.max(np.linalg.eigvals(M(0.0, k)).real) for k in ky])
    i = int(np.argmax(g))
    unstable = ky[g > 1e-14]
    out["reduced"] = {"h0": state.h0, "A0": state.A0, "wave_speed": lw["advection_speed"],
                      "B": lw["B"], "ky_max": float(ky[i]), "growth_max": float(g[i]),
                      "ky_max_h0": float(ky[i] * state.h0),
                      "ky_band": float(unstable.max()) if unstable.size and
                      unstable.max() < ky[-1] else ("unbounded" if unstable.size else None)}
    if closure == "paper" and band["ky_max"]:
        top = band["ky_max"] * 2.2
        k0s = np.linspace(top / k0_count, top, k0_count)
        spatial = []
        for k0 in k0s:
            res = st.spatial_growth(layer, float(k0))
            reduced = float(thin.spatial_growth(p, state, [k0])[0])
            spatial.append({"k0": float(k0), "k0_h0": float(k0 * h0),
                            "kappa_full": None if res is None else res[0],
                            "kappa_reduced": reduced})
        out["spatial"] = spatial
        out["reduced"]["absolute_growth"] = float(thin.absolute_growth(p, state,
                                                                       float(band["ky_max"])))
    if band["ky_max"]:  # (the reduced model under traction_free is ill-posed: no pinch test)
        out["full"]["absolute_growth"] = st.absolute_growth(layer, band["ky_max"])
    out["seconds"] = time.perf_counter() - t0
    return out


def against_3d():
    """Exact λ and κ at the parameters of the committed 3D runs."""
    rows = []
    base = ROOT / "benchmarks/results"
    growth = json.loads((base / "report_full/data/growth.json").read_text())["result"]
    cfg = json.loads((base / "report_full/data/growth.json").read_text())["config"]["point"]
    for closure, data in growth["closures"].items():
        ph = Physics(G=0.0, eta=cfg["eta"], alpha_y=cfg["alpha_y"], delta0=cfg["delta0"],
                     closure=closure)
        layer = st.LinearLayer(st.base_state(growth["h0"], ph, 24), ph)
        for r in data["rows"]:
            exact = layer.growth(0.0, r["ky"]).real
            rows.append({"source": "report_full growth (walls, nz 6, 12 cells/half wave)",
                         "closure": closure, "ky": r["ky"], "h0": growth["h0"],
                         "lambda_3d": r["lambda_full"], "lambda_3d_fit_change":
                         r["lambda_full_change"], "lambda_exact": exact,
                         "relative_difference": r["lambda_full"] / exact - 1,
                         "lambda_reduced": r["lambda_reduced"]})
    old = json.loads((base / "fullmodel_growth.json").read_text())
    par = old["parameters"]
    for closure, data in old["results"].items():
        ph = Physics(G=0.0, eta=par["eta"], alpha_y=par["alpha_y"], delta0=par["delta0"],
                     closure=closure)
        layer = st.LinearLayer(st.base_state(par["h0"], ph, 24), ph)
        for r in data:
            exact = layer.growth(0.0, r["ky"]).real
            rows.append({"source": "fullmodel_growth.json (walls, nz 6, 12 cells/half wave)",
                         "closure": closure, "ky": r["ky"], "h0": par["h0"],
                         "lambda_3d": r["lambda"], "lambda_3d_fit_change": r["lambda_change"],
                         "lambda_exact": exact, "relative_difference": r["lambda"] / exact - 1,
                         "lambda_reduced": r["reduced"]})
    sp = json.loads((base / "report_full/data/spatial.json").read_text())["result"]
    ph = Physics(G=sp["G"], eta=1.0, alpha_y=sp["alpha_y"], delta0=sp["delta0"],
                 beta=sp["beta"], closure=sp["closure"])
    layer = st.layer_for(ph, J0=sp["J0"], N=24)
    kappa = st.spatial_growth(layer, sp["k0"])[0]
    roots = layer.spatial_roots(0.0, sp["k0"])
    spatial = {"source": "report_full spatial (walls, 80 x 8 x 4, t = 300)", "k0": sp["k0"],
               "kappa_3d_one_exponential": sp["kappa_full"],
               "kappa_3d_two_exponentials": sp["kappa_two_mode"],
               "kappa_3d_change_last_60_time_units": sp["kappa_change"],
               "kappa_exact": kappa, "kappa_reduced": sp["kappa_reduced"],
               "exact_roots_within_2_over_h0": [complex(r) for r in roots
                                                if abs(r) * layer.base.h0 < 2]}
    return {"transverse": rows, "spatial": spatial}


def _band_row(delta0, J0s, point, N, clock):
    """Full and reduced band at (δ0, J0) for each J0 (one fold search per δ0); the full
    model's share of the time is added to clock[0]."""
    ph = physics(point, delta0=delta0)
    out = []
    t0 = time.perf_counter()
    try:
        branch = st.FluxBranch(ph, N)
    except st.StabilityError:
        return [{"delta0": delta0, "J0": J0, "full": None, "reduced": None} for J0 in J0s]
    finally:
        clock[0] += time.perf_counter() - t0
    for J0 in J0s:
        row = {"delta0": delta0, "J0": J0, "full": None, "reduced": None}
        t0 = time.perf_counter()
        try:
            layer = st.LinearLayer(branch.state(J0), ph)
        except st.StabilityError:
            out.append(row)
            clock[0] += time.perf_counter() - t0
            continue
        band = st.transverse_band(layer, samples=24)
        clock[0] += time.perf_counter() - t0
        h0 = layer.base.h0
        edge = band["ky_band"]
        row["full"] = {"h0": h0, "growth_max": band["growth_max"],
                       "ky_max_h0": band["ky_max"] * h0 if band["ky_max"] else None,
                       "ky_band_h0": edge * h0 if isinstance(edge, float) else edge}
        p = ThinLayerParams(delta0=delta0, beta=point["beta"], flux_coeff=MU * point["G"],
                            alpha_y=point["alpha_y"], eta=point["eta"], J0=J0)
        try:
            state = stable_uniform_state(p)
            e = thin.ky_band(p, state)
            row["reduced"] = {"h0": state.h0, "growth_max": thin.growth_max(p, state),
                              "ky_max_h0": thin.ky_max(p, state) * state.h0,
                              "ky_band_h0": None if e is None else e * state.h0}
        except Exception as exc:  # no reduced state: recorded as such
            row["reduced"] = {"error": str(exc)}
        out.append(row)
    return out


def band_map(points: int):
    point = POINTS["report"]
    deltas = np.linspace(1.1, 1.9, points)
    J0s = np.geomspace(0.05, 2.0, points)
    t0 = time.perf_counter()
    rows, clock = [], [0.0]
    for d in deltas:
        rows.extend(_band_row(float(d), [float(j) for j in J0s], point, 16, clock))
    wall = time.perf_counter() - t0
    return {"deltas": deltas.tolist(), "J0s": J0s.tolist(), "fixed": point, "N": 16,
            "closure": "paper", "points": rows, "wall_s": wall, "full_model_s": clock[0],
            "full_model_s_per_point": clock[0] / points**2}


def plot_band_map(m, path):
    """Full and reduced growth_max and most unstable ky h0 over the δ0-J0 plane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nd, nj = len(m["deltas"]), len(m["J0s"])

    def grid(model, key):
        out = np.full((nd, nj), np.nan)
        for i, r in enumerate(m["points"]):
            v = (r[model] or {}).get(key)
            if isinstance(v, (int, float)) and v > 0:
                out[i // nj, i % nj] = v
        return out

    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True, sharey=True)
    for col, model in enumerate(("full", "reduced")):
        for row, (key, label) in enumerate((("growth_max", "max transverse growth rate"),
                                            ("ky_max_h0", "most unstable ky h0"))):
            ax = axes[row, col]
            pc = ax.pcolormesh(m["J0s"], m["deltas"], grid(model, key), shading="nearest")
            fig.colorbar(pc, ax=ax, label=label)
            ax.set_xscale("log")
            ax.set_title(f"{'full (exact linear theory)' if model == 'full' else 'thin layer'}"
                         f": {label}", fontsize=9)
            if row == 1:
                ax.set_xlabel("J0")
            if col == 0:
                ax.set_ylabel("δ0")
    fig.suptitle(f"G = {m['fixed']['G']}, αy = {m['fixed']['alpha_y']}, β = "
                 f"{m['fixed']['beta']}, paper closure, Gn = 0 (blank: no fluidized state or "
                 "stable)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def normal_gravity(inclinations: bool = True):
    from scipy.optimize import brentq

    out = {}
    for name, point in POINTS.items():
        def B(Gn, point=point):
            return st.longwave_B(st.layer_for(physics(point, Gn=Gn), J0=point["J0"], N=24))

        B0 = B(0.0)
        top = 0.1
        while B(top) > 0:
            top *= 2
        Gn_star = brentq(B, 0.0, top, xtol=1e-10)
        layer = st.layer_for(physics(point, Gn=Gn_star * 0.999), J0=point["J0"], N=24)
        band_near = st.transverse_band(layer)
        incl = []
        for phi in (25, 30, 35, 40) if inclinations else ():
            Gn = point["G"] / math.tan(math.radians(phi))
            layer = st.layer_for(physics(point, Gn=Gn), J0=point["J0"], N=24)
            band = st.transverse_band(layer)
            incl.append({"phi_deg": phi, "Gn": Gn, "Gn_over_alpha_y": Gn / point["alpha_y"],
                         "B": st.longwave_B(layer), **band,
                         "ky_max_h0": band["ky_max"] * layer.base.h0 if band["ky_max"]
                         else None})
        out[name] = {"B_at_Gn_0": B0, "Gn_band_closes": Gn_star,
                     "Gn_over_alpha_y_band_closes": Gn_star / point["alpha_y"],
                     "band_just_below": band_near,
                     "inclination_for_closure_deg": math.degrees(math.atan(point["G"] / Gn_star)),
                     "inclinations": incl}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="CI mode (seconds)")
    add_output_option(ap, "JSON file of the results (the figure goes next to it)",
                      default=str(ROOT / "benchmarks/results/fullmodel_stability.json"))
    ap.add_argument("--map-points", type=int, default=40)
    ap.add_argument("--note", default="", help="what else ran on the machine")
    args = ap.parse_args(argv)
    n_map = 3 if args.short else args.map_points
    k0_count = 2 if args.short else 8
    t0 = time.perf_counter()
    result = {"benchmark": "fullmodel_stability", "short": args.short,
              "threads": os.environ.get("OPENBLAS_NUM_THREADS", "unset"), "note": args.note,
              "points_parameters": POINTS, "timing": timing()}
    if not args.short:
        result["convergence"] = convergence()
    cases = [("report", "paper")] if args.short else \
        [(name, closure) for name in POINTS for closure in ("paper", "traction_free")]
    result["points"] = {f"{name}/{closure}": point_comparison(name, closure, k0_count)
                        for name, closure in cases}
    result["against_3d"] = against_3d()
    result["normal_gravity"] = normal_gravity(inclinations=not args.short)
    result["band_map"] = band_map(n_map)
    result["wall_s"] = time.perf_counter() - t0
    pathlib.Path(args.output).write_text(json_dumps(result) + "\n")
    png = pathlib.Path(args.output).with_suffix(".png")
    plot_band_map(result["band_map"], png)
    print(f"wrote {args.output} and {png} in {result['wall_s']:.1f} s; λ in "
          f"{result['timing']['lambda_ms']:.2f} ms; map {n_map}² in "
          f"{result['band_map']['wall_s']:.1f} s (full model "
          f"{result['band_map']['full_model_s']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
