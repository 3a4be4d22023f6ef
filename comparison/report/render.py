"""The validation report from a results folder: ``report.md``, its PNGs, ``report.json``.

Reads ``OUT/config.json``, ``OUT/data/<section>.json`` (``compute``), the full model's
chute run ``OUT/fullmodel/series.h5`` and the thin-layer run ``OUT/thinlayer/``; no
dolfinx.  Before drawing anything it checks what it was given — missing sections or
runs, results made with another configuration, chute runs whose parameters are not the
report's — and raises ``ReportInputError`` listing every problem.
"""

from __future__ import annotations

import json
import math
import pathlib

import h5py
import numpy as np
from matplotlib.figure import Figure

from common.serialize import json_dumps
from comparison import saturation as saturation_stats
from comparison import saturation_plots
from comparison.parameters import thin_layer_params
from thinlayer import phase, stability, steady
from thinlayer.params import ThinLayerParams

from .compute import FORMAT, SECTIONS, sha256, study_folder
from .config import ReportConfig


class ReportInputError(ValueError):
    """The results folder cannot make a correct report (the message lists why)."""


def _flat(d: dict, prefix="") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _differences(a: dict, b: dict) -> list[str]:
    fa, fb = _flat(a), _flat(b)
    return [f"{k}: {fa.get(k)!r} vs {fb.get(k)!r}" for k in sorted(set(fa) | set(fb))
            if fa.get(k) != fb.get(k)]


def _close(a, b, rtol=1e-9) -> bool:
    return abs(float(a) - float(b)) <= rtol * max(abs(float(a)), abs(float(b)), 1e-300)


def load_inputs(out_dir) -> dict:
    """Everything the report needs, checked; raises ReportInputError."""
    out = pathlib.Path(out_dir)
    problems: list[str] = []
    if not (out / "config.json").exists():
        raise ReportInputError(f"{out}: no config.json — not a report results folder (run "
                               f"'python -m comparison.report compute' first)")
    cfg_dict = json.loads((out / "config.json").read_text())
    cfg = ReportConfig.from_dict(cfg_dict)
    data = {}
    for name in SECTIONS:
        path = out / "data" / f"{name}.json"
        if not path.exists():
            problems.append(f"missing section: {path}")
            continue
        d = json.loads(path.read_text())
        if d.get("format") != FORMAT:
            problems.append(f"{path} has data format {d.get('format')}, this code reads "
                            f"{FORMAT}: recompute it")
            continue
        diff = _differences(d.get("config", {}), cfg.to_dict())
        if diff:
            problems.append(f"{path} was made with another configuration: "
                            + "; ".join(diff[:6]) + (" …" if len(diff) > 6 else ""))
        data[name] = d

    P, Ch = cfg.point, cfg.chute
    series = out / "fullmodel" / "series.h5"
    full = None
    if not series.exists():
        problems.append(f"missing full-model chute run: {series}")
    else:
        with h5py.File(series, "r", swmr=True) as f:
            a = dict(f.attrs)
            if f["fields/time"].shape[0] == 0:
                problems.append(f"{series}: no records")
            else:
                full = {"t": float(f["fields/time"][-1]), "h": f["fields/h"][-1],
                        "A": f["fields/A"][-1], "x": np.asarray(f["fields"].attrs["x"]),
                        "y": np.asarray(f["fields"].attrs["y"]), "attrs": a,
                        "times": f["fields/time"][:], "h_series": f["fields/h"][:],
                        "A_series": f["fields/A"][:]}
        expect = {"physics.delta0": P.delta0, "physics.G": P.G, "physics.eta": P.eta,
                  "physics.alpha_y": P.alpha_y, "physics.beta": P.beta, "inlet.J0": P.J0,
                  "mesh.Lx": Ch.Lx, "mesh.Ly": Ch.Ly, "inlet.eps": Ch.eps}
        bad = [f"{k} = {a.get(k)!r} (report: {v!r})" for k, v in expect.items()
               if k not in a or not _close(a[k], v)]
        if bad:
            problems.append(f"{series} is not the report's chute: " + "; ".join(bad))
        if full is not None and not _close(full["t"], Ch.t_end, 1e-6):
            problems.append(f"{series} ends at t = {full['t']:.6g}, not chute.t_end = "
                            f"{Ch.t_end:g} (an unfinished run?)")

    thin_dir = out / "thinlayer"
    thin = None
    if not (thin_dir / "summary.json").exists() or not (thin_dir / "fields.h5").exists():
        problems.append(f"missing thin-layer chute run: {thin_dir}/summary.json, fields.h5")
    else:
        s = json.loads((thin_dir / "summary.json").read_text())
        want = thin_layer_params(**P.to_dict()).to_dict()
        diff = _differences(s["case"]["physics"], want)
        if diff:
            problems.append(f"{thin_dir} has other physics than the report's point: "
                            + "; ".join(diff))
        dom = s["case"]["domain"]
        if not (_close(dom["Lx"], Ch.Lx) and _close(dom["Ly"], Ch.Ly)):
            problems.append(f"{thin_dir} is a {dom['Lx']} × {dom['Ly']} chute, the report's "
                            f"is {Ch.Lx} × {Ch.Ly}")
        with h5py.File(thin_dir / "fields.h5", "r") as f:
            times, H, A = f["t"][...], f["h"][...].astype(float), f["A"][...].astype(float)
            x, y = f["x"][...], f["y"][...]
        # A run that stopped (eqs. 14-16 do not saturate: troughs drain) is shown up to
        # its last finite snapshot, and the report says so.
        finite = np.array([np.all(np.isfinite(hh)) and np.all(hh > 0) for hh in H])
        if not finite.any():
            problems.append(f"{thin_dir}: no finite snapshot")
        else:
            last = int(np.nonzero(finite)[0][-1])
            thin = {"h": H[last], "A": A[last], "x": x, "y": y, "t": float(times[last]),
                    "summary": s, "times": times[: last + 1], "h_series": H[: last + 1],
                    "completed": bool(s.get("completed")), "error": s.get("error")}
    studies = []
    for st in data.get("saturation", {}).get("result", {}).get("studies", []):
        path = study_folder(st["folder"]) / "pattern_full.h5"
        if not path.exists():
            problems.append(f"missing saturation study data: {path}")
        elif sha256(path) != st["sha256"]["pattern_full.h5"]:
            problems.append(f"{path} changed since the saturation section was computed: "
                            f"recompute it")
        else:
            studies.append((st, path))
    for rec in data.get("saturation", {}).get("result", {}).get("temporal", []):
        folder = study_folder(rec["record"]).parent
        for name, digest in rec["sha256"].items():
            if not (folder / name).exists():
                problems.append(f"missing temporal record: {folder / name}")
            elif sha256(folder / name) != digest:
                problems.append(f"{folder / name} changed since the saturation section was "
                                f"computed: recompute it")
    if problems:
        raise ReportInputError("cannot make the report:\n  " + "\n  ".join(problems))
    return {"config": cfg, "data": data, "full": full, "thin": thin, "studies": studies}


# --- numbers ---------------------------------------------------------------------------

def _rms_across(h: np.ndarray, w: np.ndarray) -> np.ndarray:
    """RMS over y of h - mean_y(h) at each x; h[j, i], weights w[j]."""
    mean = (w @ h) / w.sum()
    return np.sqrt((w @ (h - mean) ** 2) / w.sum())


def _fit_rate(x, r, window):
    sel = (x >= window[0]) & (x <= window[1]) & (r > 0)
    if sel.sum() < 3:
        return None
    return float(np.polyfit(x[sel], np.log(r[sel]), 1)[0])


def _corr(a, b):
    da, db = a - a.mean(), b - b.mean()
    d = math.sqrt(float((da * da).sum() * (db * db).sum()))
    return float((da * db).sum() / d) if d > 0 else None


def modal_rates(times, H, x, y, window, *, walls: bool, modes: int) -> dict:
    """Downstream growth rate of each transverse mode of the noise-driven surface.

    Over the second half of the records, the rms in time of the projection of h on
    cos(mπy/Ly) (walls) or on the Fourier mode m (periodic, k = 2πm/Ly) at each x, and its
    exponential rate over ``window`` in x.  H: (n_t, n_y, n_x)."""
    late = times >= 0.5 * times[-1]
    Hl = H[late] - H[late].mean(axis=1, keepdims=True)
    Ly = (y[-1] - y[0]) if walls else (y[1] - y[0]) * y.size
    w = np.full(y.size, y[1] - y[0])
    if walls:
        w[[0, -1]] /= 2
    out = {"k": [], "rate": []}
    for m in range(1, modes + 1):
        if walls:
            basis = [np.cos(m * np.pi * y / Ly)]
            k = m * np.pi / Ly
        else:
            k = 2 * np.pi * m / Ly
            basis = [np.cos(k * y), np.sin(k * y)]
        amp2 = sum(np.einsum("tjx,j->tx", Hl, w * b) ** 2 / (w @ (b * b)) ** 2 for b in basis)
        rms = np.sqrt(amp2.mean(axis=0))
        out["k"].append(float(k))
        out["rate"].append(_fit_rate(x, rms, window))
    return out


def matched_full(full, t):
    """The full model's record nearest to time t (for comparisons at the same time)."""
    k = int(np.argmin(np.abs(full["times"] - t)))
    return {**full, "t": float(full["times"][k]), "h": full["h_series"][k],
            "A": full["A_series"][k]}


def chute_numbers(inp) -> dict:
    cfg, full, thin = inp["config"], inp["full"], inp["thin"]
    at = matched_full(full, thin["t"])
    Lx = cfg.chute.Lx
    window = (0.25 * Lx, 0.9 * Lx)
    wy = np.full(full["y"].size, full["y"][1] - full["y"][0])
    wy[[0, -1]] /= 2
    rms_full = _rms_across(full["h"], wy)
    wt = np.ones(thin["y"].size)
    rms_thin = _rms_across(thin["h"].T, wt)  # thin-layer fields are [i, j]
    lin = thin["summary"]["linear_theory"]
    modal_full = modal_rates(full["times"], full["h_series"], full["x"], full["y"], window,
                             walls=True, modes=min(8, full["y"].size - 1))
    modal_thin = modal_rates(thin["times"], np.transpose(thin["h_series"], (0, 2, 1)),
                             thin["x"], thin["y"], window, walls=False,
                             modes=min(8, thin["y"].size // 2 - 1))
    p = thin_layer_params(**cfg.point.to_dict())
    red = steady.stable_uniform_state(p)
    ks = np.linspace(0.02, max(modal_full["k"] + modal_thin["k"]), 40)
    theory = {"k": ks.tolist(), "rate": stability.spatial_growth(p, red, ks).tolist()}
    return {
        "thin_completed": thin["completed"], "thin_error": thin["error"],
        "thin_last_time": thin["t"],
        "full_at_thin_time": {"t": at["t"], "rms_h_far_end": float(_rms_across(at["h"], wy)[-1]),
                              "crest_correlation_far_end": _corr(at["h"][:, -1], at["A"][:, -1]),
                              "h_range": [float(at["h"].min()), float(at["h"].max())]},
        "h_range": {"full": [float(full["h"].min()), float(full["h"].max())],
                    "thin": [float(thin["h"].min()), float(thin["h"].max())]},
        "modal": {"full": modal_full, "thin": modal_thin, "reduced_theory": theory},
        "full": {"t": full["t"], "rms_h_x": rms_full.tolist(), "x": full["x"].tolist(),
                 "amplification_rate": _fit_rate(full["x"], rms_full, window),
                 "rms_h_far_end": float(rms_full[-1]),
                 "crest_correlation_far_end": _corr(full["h"][:, -1], full["A"][:, -1])},
        "thin": {"t": thin["t"], "rms_h_x": rms_thin.tolist(), "x": thin["x"].tolist(),
                 "amplification_rate": _fit_rate(thin["x"], rms_thin, window),
                 "rms_h_far_end": float(rms_thin[-1]),
                 "crest_correlation_far_end": _corr(thin["h"][-1], thin["A"][-1])},
        "fit_window_x": list(window),
        "reduced_spatial_growth_max": lin.get("spatial_growth_max"),
        "reduced_k0_of_max": lin.get("k0_spatial_growth_max"),
    }


def paper_discrepancies(inp) -> list[dict]:
    """Where the paper's printed formulas or numbers disagree, and by how much."""
    cfg, data = inp["config"], inp["data"]
    p = thin_layer_params(**cfg.point.to_dict())
    s = steady.stable_uniform_state(p)
    lw = stability.longwave(p, s.h0, s.A0)
    rows = [
        {"item": "B (eq. after 16): bracket sign", "where": "operating point",
         "paper": lw["paper_B"], "project": lw["B"],
         "evidence": "B from the exact λ(0, ky)/ky² of the derived linearization"},
        {"item": "advection speed: printed λ = +i kx μ h0² A0", "where": "operating point",
         "paper": lw["paper_speed"], "project": lw["advection_speed"],
         "evidence": "c = d(μ h³ A0(h))/dh; measured in the reduced solver's runs"},
    ]
    caption = ThinLayerParams(delta0=1.5, beta=3.14, flux_coeff=0.025, alpha_y=0.04,
                              eta=1.0, J0=1.75)
    sc = steady.stable_uniform_state(caption)
    rows.append({"item": "Fig. 3 caption: h0 ≈ 4.45 at J0 = 1.75, μ = 0.025, δ = 1.5",
                 "where": "caption point", "paper": 4.45, "project": sc.h0,
                 "evidence": "uniform state of eqs. 14-16 (flux coefficient reading)"})
    lwc = stability.longwave(caption, sc.h0, sc.A0)
    rows.append({"item": "caption point in the transverse band (B > 0)",
                 "where": "caption point", "paper": "unstable (stripes)", "project": lwc["B"],
                 "evidence": "B < 0: uniform flow stable under the paper closure"})
    co = data["coefficients"]["result"]
    rows.append({"item": "α1 under the traction-free closure", "where": "3D Stokes",
                 "paper": co["alpha1"]["thin_layer"],
                 "project": co["alpha1"]["traction_free"]["value"],
                 "evidence": "measured long-wave limit; derived α1 - 1/2 = "
                             f"{co['alpha1']['traction_free_derived']:.5f}"})
    sweep = [r for r in data["columns"]["result"]["sweep"]["rows"]
             if r.get("branch") == "upper" and "ansatz_misfit" in r]
    worst = max(sweep, key=lambda r: r["A_full"])
    rows.append({"item": "ansatz ρ = 1 - A sin(πz/2h) on the upper branch",
                 "where": f"δ = {worst['delta']}, h/h_c = {worst['h_over_hc']}",
                 "paper": 0.0, "project": worst["ansatz_misfit"],
                 "evidence": "relative L2 misfit of the full column's 1 - ρ"})
    for r in rows:
        if isinstance(r["paper"], (int, float)) and isinstance(r["project"], (int, float)):
            r["difference"] = r["project"] - r["paper"]
    return rows


# --- figures ---------------------------------------------------------------------------

def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _subplots(*args, figsize, **kwargs):
    """Like pyplot's subplots, on a Figure made without pyplot: rendering a report neither
    selects a backend nor adds to the caller's figures (a notebook's inline ones)."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kwargs)


def _fig_columns(inp, path):
    res = inp["data"]["columns"]["result"]
    fig, (a, b) = _subplots(1, 2, figsize=(10, 3.8))
    for pr, c in zip(res["profiles"], ("C0", "C1", "C2"), strict=False):
        a.plot(pr["rho"], pr["zeta"], "-", color=c, label=f"full, h/h_c = {pr['h_over_hc']}")
        a.plot(pr["ansatz"], pr["zeta"], "--", color=c, label=f"ansatz, A = {pr['A']:.3f}")
    a.set_xlabel("ρ")
    a.set_ylabel("z / h")
    a.legend(fontsize=7)
    a.set_title(f"columns at δ0 = {inp['config'].point.delta0}", fontsize=9)
    for branch, m in (("upper", "o"), ("lower", "s")):
        rows = [r for r in res["sweep"]["rows"] if r.get("branch") == branch and "A_full" in r]
        b.loglog([r["A_full"] for r in rows], [r["ansatz_misfit"] for r in rows], m,
                 label=f"misfit, {branch} branch")
        b.loglog([r["A_full"] for r in rows], [abs(r["flux_ratio_deviation"]) for r in rows],
                 m, mfc="none", label=f"|Jx/(μh³A) - 1|, {branch}")
    b.set_xlabel("A")
    b.legend(fontsize=7)
    b.set_title("ansatz misfit and flux-ratio error against A", fontsize=9)
    _save(fig, path)


def _fig_coefficients(inp, path):
    co = inp["data"]["coefficients"]["result"]
    fig, ax = _subplots(figsize=(6, 3.8))
    items = [("α2", co["alpha2"], co["alpha2"]["thin_layer"]),
             ("α1 paper", co["alpha1"]["paper"], co["alpha1"]["thin_layer"]),
             ("α1 traction-free", co["alpha1"]["traction_free"],
              co["alpha1"]["traction_free_derived"])]
    for (label, m, ref), c in zip(items, ("C0", "C1", "C2"), strict=False):
        k = np.array([float(x) for x in m["by_k"]])
        v = np.array(list(m["by_k"].values()))
        ax.plot(k**2, v, "o", color=c, label=f"{label}: measured by k")
        ax.plot([0], [m["value"]], "*", color=c, ms=10)
        ax.axhline(ref, color=c, ls=":", lw=1)
    ax.set_xlabel("k²")
    ax.set_ylabel("coefficient (units αy/η)")
    ax.set_title(f"3D Stokes (nz = {inp['config'].coefficients.nz}): ★ long-wave limit, "
                 "dotted thin layer", fontsize=9)
    ax.legend(fontsize=7)
    _save(fig, path)


def _fig_steady(inp, path):
    res = inp["data"]["columns"]["result"]
    cfg = inp["config"]
    fig, (a, b) = _subplots(1, 2, figsize=(11, 4))
    for cur, c in zip(res["reduced_curves"], ("C0", "C1", "C2", "C3"), strict=False):
        h = np.array(cur["h"])
        A = np.array([np.nan if v is None else v for v in cur["A_upper"]])
        low = np.array([np.nan if v is None else v for v in cur.get("A_lower", [None] * len(h))])
        a.plot(h, A, "-", color=c, label=f"reduced, δ = {cur['delta0']}")
        a.plot(h, low, ":", color=c)
        for branch, mk in (("upper", "o"), ("lower", "s")):
            rows = [r for r in res["sweep"]["rows"] if r.get("delta") == cur["delta0"]
                    and r.get("branch") == branch and "A_full" in r]
            a.plot([r["h"] for r in rows], [r["A_full"] for r in rows], mk, color=c, mfc="none",
                   label=f"full, δ = {cur['delta0']}" if branch == "upper" else None)
    a.set_xlabel("h0")
    a.set_ylabel("A0")
    a.legend(fontsize=7)
    a.set_title("steady flat layers (dotted: reduced lower branch, squares: full)",
                fontsize=9)
    phase.draw(fig, b, res["phase_diagram"], prefix="reduced ",
               colorbar_label="reduced max transverse growth")
    folds = [(f["delta0"], f["J_fold_full"]) for f in res["folds"] if f["J_fold_full"]]
    if folds:
        b.plot(*zip(*folds, strict=False), "ks", mfc="w", label="full model fold")
    exact_B = [(e["delta0"], e["J_B_full"]) for e in res.get("exact_B_line", [])
               if e.get("J_B_full")]
    if exact_B:
        b.plot(*zip(*exact_B, strict=True), "r^", mfc="w",
               label="full model B = 0 (exact linear theory)")
    b.plot([cfg.point.delta0], [cfg.point.J0], "r*", ms=12, label="operating point")
    b.legend(fontsize=7, loc="lower left")
    b.set_title(f"phase diagram (G = {cfg.point.G}, αy = {cfg.point.alpha_y}, "
                f"β = {cfg.point.beta})", fontsize=9)
    _save(fig, path)


def _fig_growth(inp, chute, path):
    gr = inp["data"]["growth"]["result"]
    sp = inp["data"]["spatial"]["result"]
    fig, axes = _subplots(2, 2, figsize=(11, 7.5))
    (a, b), (c, e) = axes
    for (closure, d), col in zip(gr["closures"].items(), ("C0", "C3"), strict=False):
        a.plot(d["reduced_curve"]["ky"], d["reduced_curve"]["lambda"], "-", color=col,
               label=f"reduced ({closure})")
        a.plot([r["ky"] for r in d["rows"]], [r["lambda_full"] for r in d["rows"]], "o",
               color=col, label=f"full 3D runs ({closure})")
        if "exact_curve" in d:
            a.plot(d["exact_curve"]["ky"], d["exact_curve"]["lambda"], "--", color=col,
                   label=f"full, exact linear theory ({closure})")
    a.axhline(0, color="k", lw=0.5)
    a.set_xlabel("ky")
    a.set_ylabel("λ")
    a.legend(fontsize=7)
    a.set_title(f"transverse growth, h0 = {gr['h0']:.4g}", fontsize=9)

    x, m = np.array(sp["x"]), np.abs(np.array(sp["mode"]))
    keep = m > 1e-12 * m.max()  # the inlet node carries no surface mode
    b.semilogy(x[keep], m[keep], "k-", label=f"full: κ = {sp['kappa_full']:.4g}")
    rs = sp["reduced_solver"]
    b.semilogy(rs["x"], rs["mode"], "r-", label=f"reduced solver: κ = {rs['kappa']:.4g}")
    x0 = sp["fit"][0] * x[-1]
    m0 = float(np.interp(x0, x, m))
    xs = np.linspace(x0, x[-1], 20)
    b.semilogy(xs, m0 * np.exp(sp["kappa_reduced"] * (xs - x0)), "b:",
               label=f"reduced theory: κ = {sp['kappa_reduced']:.4g}")
    if sp.get("kappa_exact") is not None:
        b.semilogy(xs, m0 * np.exp(sp["kappa_exact"] * (xs - x0)), "k--",
                   label=f"full, exact theory: κ = {sp['kappa_exact']:.4g}")
    b.axvspan(sp["fit"][0] * x[-1], sp["fit"][1] * x[-1], color="0.9")
    b.set_xlabel("x")
    b.set_ylabel("|ĥ(x)| of the forced mode")
    b.legend(fontsize=7)
    b.set_title(f"steady inlet mode k0 = {sp['k0']:g}, ε = {sp['eps']:g}", fontsize=9)

    for key, style, label in (("full", "k-", "full"), ("thin", "r-", "reduced")):
        x, r = np.array(chute[key]["x"]), np.array(chute[key]["rms_h_x"])
        rate = chute[key]["amplification_rate"]
        c.semilogy(x[r > 0], r[r > 0], style,
                   label=f"{label}: rate {rate if rate is None else round(rate, 4)}")
    if chute["reduced_spatial_growth_max"]:
        x, r = np.array(chute["full"]["x"]), np.array(chute["full"]["rms_h_x"])
        xs = np.array(chute["fit_window_x"])
        r0 = float(np.interp(xs[0], x, r))
        c.semilogy(xs, r0 * np.exp(chute["reduced_spatial_growth_max"] * (xs - xs[0])), "b:",
                   label=f"reduced max spatial rate {chute['reduced_spatial_growth_max']:.4g}")
    c.set_xlabel("x")
    c.set_ylabel("rms over y of h - h̄(x)")
    c.legend(fontsize=7)
    c.set_title("downstream amplification of inlet noise (pattern chute)", fontsize=9)
    mo = chute["modal"]
    e.plot(mo["reduced_theory"]["k"], mo["reduced_theory"]["rate"], "b-",
           label="reduced theory κ(k0)")
    if "exact_curve" in sp:
        pts = [(k, v) for k, v in zip(sp["exact_curve"]["k0"], sp["exact_curve"]["kappa"],
                                      strict=True) if v is not None]
        e.plot(*zip(*pts, strict=True), "k--", label="full, exact theory κ(k0)")
    for key, style, label in (("full", "ks", "full model (walls modes)"),
                              ("thin", "r^", "reduced solver (Fourier modes)")):
        pts = [(k, r) for k, r in zip(mo[key]["k"], mo[key]["rate"], strict=False)
               if r is not None]
        if pts:
            e.plot(*zip(*pts, strict=False), style, mfc="none", label=label)
    e.axhline(0, color="k", lw=0.5)
    e.set_xlabel("transverse wavenumber k")
    e.set_ylabel("downstream rate of the noise's mode k")
    e.legend(fontsize=7)
    e.set_title("noise amplification by mode, against the spatial growth rate", fontsize=9)
    _save(fig, path)


def _fig_chute(inp, chute, path_maps, path_profiles):
    full, thin = inp["full"], inp["thin"]
    at = matched_full(full, thin["t"])
    fig, axes = _subplots(3, 1, figsize=(9, 8))
    panels = ((at, f"full model h(x, y), t = {at['t']:.4g} (walls at y = 0, Ly)"),
              (None, f"thin-layer model h(x, y), t = {thin['t']:.4g} (periodic in y)"
                     + ("" if thin["completed"] else " — its last finite snapshot")),
              (full, f"full model h(x, y), t = {full['t']:.4g} (end of run)"))
    for ax, (src, title) in zip(axes, panels, strict=False):
        if src is None:
            im = ax.pcolormesh(thin["x"], thin["y"], thin["h"].T, cmap="gray", shading="auto")
        else:
            im = ax.pcolormesh(src["x"], src["y"], src["h"], cmap="gray", shading="gouraud")
        fig.colorbar(im, ax=ax, label="h")
        ax.set_title(title, fontsize=9)
    axes[-1].set_xlabel("x (downhill)")
    _save(fig, path_maps)

    fig, axes = _subplots(1, 2, figsize=(11, 3.5))
    for ax, (name, y, h, A, key) in zip(axes, (
            (f"full, t = {at['t']:.4g}", at["y"], at["h"][:, -1], at["A"][:, -1], "full"),
            (f"thin layer, t = {thin['t']:.4g}", thin["y"], thin["h"][-1], thin["A"][-1],
             "thin")), strict=False):
        ax.plot(y, h, "k-", label="h")
        ax.set_xlabel("y")
        ax.set_ylabel("h")
        ax2 = ax.twinx()
        ax2.plot(y, A, "r-")
        ax2.set_ylabel("A", color="r")
        cc = (chute["full_at_thin_time"] if key == "full" else chute[key])[
            "crest_correlation_far_end"]
        ax.set_title(f"{name}: far end x = {inp['config'].chute.Lx:g}, corr(h, A) = "
                     f"{cc if cc is None else round(cc, 3)}", fontsize=9)
    _save(fig, path_profiles)


# --- the report ---------------------------------------------------------------------------

def _g(v, digits=5):
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    return f"{v:.{digits}g}"


def _percent(v):
    return "—" if v is None else f"{v:+.2%}"


def _two(k):
    return "failed" if k is None else f"κ1 = {k[0]:.5g}, κ2 = {k[1]:.3g}"


def _saturation_figures(st: dict, path: pathlib.Path, out: pathlib.Path) -> list[str]:
    """One stored study's figures into OUT/saturation/<label>/ (names relative to OUT)."""
    rec, sections = saturation_stats.load_pattern_data(path)
    results = saturation_stats.summarize(rec, st["t_from"],
                                         st["linear_theory"]["kappa_at_ky_max"])
    if sections:  # in time order: the window's last section is the run's last
        results["secondary_flow"] = sections[-1] | saturation_stats.section_statistics(
            sections[-1])
    folder = out / "saturation" / st["label"]
    folder.mkdir(parents=True, exist_ok=True)
    paths = [saturation_plots.surface_maps(rec, folder), saturation_plots.space_time(rec, folder),
             saturation_plots.downstream({"full": results}, folder),
             saturation_plots.far_station_in_time({"full": rec}, {"full": results}, folder),
             saturation_plots.spectra({"full": results}, folder, rec.h0)]
    if "secondary_flow" in results:
        paths.append(saturation_plots.section(results["secondary_flow"], folder))
    if "a_priori_fluxes" in results:
        paths.append(saturation_plots.fluxes(results["a_priori_fluxes"], folder))
    return [str(p.relative_to(out)) for p in paths]


def _saturation_lines(inp, out: pathlib.Path) -> tuple[list[str], dict]:
    studies = inp["studies"]
    L = ["## 7. The nonlinear stage: stored pattern studies", "",
         "Periodic pattern chutes of the full model run for hours "
         "(`benchmarks/saturation_study.py`); the report reads their stored fields "
         "(`pattern_full.h5`), recomputes the statistics from them and checks them against "
         "the study's own record (`comparison.saturation`; the largest relative difference "
         "is listed: the fields are stored in single precision).  Far station x = 0.9 Lx; "
         "analysis window t ≥ t_from.", ""]
    if not studies:
        return L + ["No pattern study is configured (`saturation.studies`).", ""], {}
    L += ["| study | Gn | chute, cells | ε | t reached | far rms δh/h0 | steady in t | "
          "saturated in x | dominant ky (exact ky_max; reduced) | onset x (wavelengths) | "
          "corr(h, A) | speed crests / troughs | min h/h0 at the end (floor) | reduced "
          "model | consistency |", "|" + "---|" * 15]
    figures = {}
    for st, _ in studies:
        c, th, sm = st["case"], st["linear_theory"], st["summary"]
        m, d, sp = c["mesh"], sm["downstream"], sm.get("spectrum", {})
        wavelength = th["wavelength_max"]
        onset = d["onset_x"]
        thin = st.get("thin_run") or {}
        thin_text = ("completed" if thin.get("completed") else
                     f"failed at t = {_g(thin.get('t_reached'), 4)}") if thin else "—"
        L.append(f"| {st['label']} | {c['physics'].get('Gn', 0.0):g} | {m['Lx']:g} × "
                 f"{m['Ly']:g}, {m['nx']}×{m['ny']}×{m['nz']} | {c['inlet']['eps']:g} | "
                 f"{st['t_last']:.4g} | {d['far_rms_h_over_h0']:.3g} | {d['steady_in_time']} | "
                 f"{d['saturated']} (far rate {_g(d['far_field_rate'], 3)} against "
                 f"κ/5 = {_g(d['saturation_reference_rate'] / 5, 3)}) | "
                 f"{_g(sp.get('dominant_ky'), 4)} ({th['ky_max']:.4g}; "
                 f"{th['thinlayer']['ky_max']:.4g}) | "
                 + ("—" if onset is None else f"{onset:.4g} ({onset / wavelength:.3g})")
                 + f" | {_g(sm['crests']['corr_h_A'], 3)} | "
                 f"{_g(sm['crests']['mean_speed_crests'], 3)} / "
                 f"{_g(sm['crests']['mean_speed_troughs'], 3)} | "
                 f"{st['ended']['h_min_last_over_h0']:.3g} ({st['ended']['floor_over_h0']:g}) | "
                 f"{thin_text} | {st['consistency']['largest_relative_difference']:.1g} |")
    for st, path in studies:
        names = _saturation_figures(st, path, out)
        figures[st["label"]] = names
        sm, fl = st["summary"], st["secondary_flow"]
        L += ["", f"### {st['label']}", "",
              f"`{st['folder']}`: t = {st['t_first']:.4g} … {st['t_last']:.4g} "
              f"({st['records']} records), window t ≥ {st['t_from']:.4g}; exact linear theory "
              f"ky_max = {st['linear_theory']['ky_max']:.4g} (wavelength "
              f"{st['linear_theory']['wavelength_max']:.4g}), κ(ky_max) = "
              f"{_g(st['linear_theory']['kappa_at_ky_max'], 4)}, band edge "
              f"{_g(st['linear_theory']['ky_band'], 4)}.  Stripes: "
              f"{sm['stripes']['merges']} merges, {sm['stripes']['splits']} splits; h(y) at the "
              f"far station decorrelates within the window: "
              f"{sm['autocorrelation']['decorrelates_within_window']}.  Secondary flow at "
              f"x = {_g(fl.get('x'), 4)} ({len(fl['t'])} sections): corr(v_z mid-depth, δh) = "
              f"{_g(fl.get('mean_corr_vz_mid_h'), 3)}, corr(v_y low, v_y top) = "
              f"{_g(fl.get('mean_corr_vy_low_top'), 3)} (< 0 would be a roll), surface v_x "
              f"on crests / troughs {_g(fl.get('mean_surface_vx_crests'), 3)} / "
              f"{_g(fl.get('mean_surface_vx_troughs'), 3)}.  Mass error ≤ "
              f"{_g(sm['mass_and_mesh']['max_mass_error'], 2)}.", ""]
        ap = sm.get("a_priori_fluxes")
        if ap:
            L += [f"A priori (the thin-layer fluxes on the full model's states): rms error of "
                  f"Jx = μh³A {ap['Jx_rms_error_over_J0']:.3g} J0, of Jy "
                  f"{ap['Jy_rms_error_over_rms_Jy']:.3g} × rms Jy; the best fit of the "
                  f"measured Jy takes {ap['Jy_best_fit_factors']['alpha1_term']:.3g} × the α1 "
                  f"term and {ap['Jy_best_fit_factors']['alpha2_term']:.3g} × the α2 term.", ""]
        L += [f"![{st['label']}: {pathlib.Path(n).stem}]({n})" for n in names] + [""]
    return L, figures


def _temporal_lines(inp, out: pathlib.Path) -> tuple[list[str], dict]:
    records = inp["data"]["saturation"]["result"].get("temporal", [])
    if not records:
        return [], {}
    L = ["### x-uniform stripes grown in time (the temporal problem)", "",
         "The far field of every pattern chute is a set of x-uniform stripes; the same "
         "stripes grow in time, without an inlet, in a layer periodic in x and y "
         "(`benchmarks/saturation_temporal.py`, one most-unstable wavelength wide unless Ly "
         "is given; h0 (1 + a cos 2πy/Ly) at t = 0).  The report reads each record's stored "
         "fields (`NAME_fields.h5`), recomputes the mode's growth and the thinning times from "
         "them and checks them against the record (`comparison.temporal`); λ exact is the "
         "box mode's rate of `fullmodel.stability`, recomputed.  λ fit: the rate of the "
         "linear stage; λ0, c: the fit λ0 + c a² of the rate against the amplitude a/h0 "
         "(c > 0: the growth speeds up with the amplitude, subcritical).  λ fit spans "
         "a = 2–20 a0 (at most 0.05 h0) and so carries c a²: where that is not small against "
         "λ (Gn ≥ 0.6 from a = 0.01), λ0 is the linear rate.  A run that decayed shows its "
         "late rate's error in that column instead.  The fate and its time are the record's "
         "(ruptured: the thinnest point reached the floor and the run stopped).  The reduced "
         "model (the paper's eqs. 14-16) has no Gn term: at Gn > 0 it is the Gn = 0 model in "
         "the same box.", ""]
    figures = {}
    for rec in records:
        L += ["| record | Gn | J0 | a | Ly | ny | λ exact | λ fit − exact | λ0 − exact | c | "
              "t(h_min = 0.5 h0) | t(0.2 h0) | t(0.1 h0) | fate, t | reduced model |",
              "|" + "---|" * 15]
        for st in rec["studies"]:
            red = st["reduced_model"]
            red_text = ("—" if red.get("fate") is None else
                        f"{red['fate']}" + (f" at {red['t_fate']:.4g}" if red.get("t_fate")
                                            else ""))
            for run in st["runs"]:
                tb = run["t_first_below"]
                fit_error = (_percent(run["linear_rate_error"]) if run["decay_rate"] is None
                             else f"{_percent(run['decay_rate_error'])} (decay)")
                L.append(f"| {rec['label']} | {st['Gn']:g} | {st['J0']:g} | "
                         f"{st['amplitude']:g} | {st['Ly']:.4g} | {run['ny']} | "
                         f"{run['exact_rate']:.4g} | {fit_error} | "
                         f"{_percent(run['lambda0_error'])} | {_g(run['landau_c'], 3)} | "
                         f"{_g(tb.get('0.5'), 4)} | {_g(tb.get('0.2'), 4)} | "
                         f"{_g(tb.get('0.1'), 4)} | {run['fate']}, {run['t_end']:.4g} | "
                         f"{red_text} |")
        c = rec["consistency"]
        L += ["", f"`{rec['record']}`: {c['compared']} numbers recomputed from "
              f"`{rec['fields']}`, largest relative difference "
              f"{c['largest_relative_difference']:.1g}.", ""]
        name = saturation_plots.thinning(rec, out)
        figures[f"temporal:{rec['label']}"] = [str(name.relative_to(out))]
        L += [f"![{rec['label']}: h_min against t]({name.relative_to(out)})", ""]
    L += ["Over the meshes (ny refined by 2) the thinning converges down to about 0.4 h0 "
          "(the time to 0.5 h0 to 0.7 %, at Gn = 0.35 on ny = 10 … 80 to 0.9 %); below, the "
          "trough's rims steepen into fronts with oscillations one or two cells wide on every "
          "mesh, and the times to 0.2 h0 and to the floor move with dy "
          "(`benchmarks/results/saturation/temporal/README.md`).", ""]
    return L, figures


def render(out_dir) -> pathlib.Path:
    """Check the inputs, write the figures, ``report.md`` and ``report.json``."""
    out = pathlib.Path(out_dir)
    inp = load_inputs(out)
    cfg, data = inp["config"], inp["data"]
    chute = chute_numbers(inp)
    disc = paper_discrepancies(inp)
    figs = {"columns": "fig_columns.png", "coefficients": "fig_coefficients.png",
            "steady": "fig_steady_phase.png", "growth": "fig_growth.png",
            "maps": "fig_chute_maps.png", "profiles": "fig_chute_profiles.png"}
    _fig_columns(inp, out / figs["columns"])
    _fig_coefficients(inp, out / figs["coefficients"])
    _fig_steady(inp, out / figs["steady"])
    _fig_growth(inp, chute, out / figs["growth"])
    _fig_chute(inp, chute, out / figs["maps"], out / figs["profiles"])

    P = cfg.point
    p = thin_layer_params(**P.to_dict())
    co, gr, sp = (data[k]["result"] for k in ("coefficients", "growth", "spatial"))
    col = data["columns"]["result"]
    L = [f"# Full model against thin-layer theory — report '{cfg.name}'", "",
         f"Operating point: δ0 = {P.delta0}, G = {P.G}, η = {P.eta}, αy = {P.alpha_y}, "
         f"β = {P.beta}, J0 = {P.J0}; reduced flux coefficient μ = {p.flux_coeff:.5g}.  "
         f"Ranks: {data['chute']['ranks']}.  Every number is in `report.json`; the "
         "configuration is `config.json`.", ""]
    L += ["## 1. Columns: ρ(z) against the ansatz", "",
          f"1D P2 columns, {cfg.columns.cells} cells.", "", f"![columns]({figs['columns']})",
          "", "| δ | h/h_c | branch | A full | A reduced | misfit | Jx/(μh³A) - 1 |",
          "|---|---|---|---|---|---|---|"]
    for r in col["sweep"]["rows"]:
        if "A_full" in r:
            L.append(f"| {r['delta']} | {r['h_over_hc']} | {r['branch']} | {_g(r['A_full'])} "
                     f"| {_g(r['A_reduced'])} | {_g(r['ansatz_misfit'], 3)} | "
                     f"{_g(r['flux_ratio_deviation'], 3)} |")
    L += ["", "## 2. Flux coefficients from 3D Stokes flows", "",
          f"Meshes nz = {co['mesh']['nz']}, {co['mesh']['ny_per_half_wavelength']} cells per "
          f"half wavelength, k = {co['mesh']['k']}.", "",
          f"![coefficients]({figs['coefficients']})", "",
          "| coefficient | measured | ± estimate | thin layer | relative difference |",
          "|---|---|---|---|---|"]
    tab = [("μ (G/η)", co["mu"], co["mu"]["thin_layer"]),
           ("α2 (αy/η)", co["alpha2"], co["alpha2"]["thin_layer"]),
           ("α1, paper closure", co["alpha1"]["paper"], co["alpha1"]["thin_layer"]),
           ("α1, traction-free (ref. α1 - 1/2)", co["alpha1"]["traction_free"],
            co["alpha1"]["traction_free_derived"])]
    for name, m, ref in tab:
        L.append(f"| {name} | {m['value']:.6g} | {_g(m['error_estimate'], 2)} | {ref:.6g} | "
                 f"{(m['value'] - ref) / abs(ref):.2e} |")
    L += ["", "## 3. Steady states and the phase diagram", "",
          f"![steady and phase diagram]({figs['steady']})", "",
          "| δ0 | J_fold full | J_fold reduced | h_fold full | h_fold reduced |",
          "|---|---|---|---|---|"]
    for f in col["folds"]:
        L.append(f"| {f['delta0']} | {_g(f['J_fold_full'])} | {_g(f['J_fold_reduced'])} | "
                 f"{_g(f.get('h_fold_full'))} | {_g(f.get('h_fold_reduced'))} |")
    if col.get("exact_B_line"):
        L += ["", "The full model's own long-wave coefficient B (exact linear theory, paper "
              "closure, Gn = 0) along its upper branch, at the fold δ's over the diagram's J0 "
              "range — the reduced model's B = 0 line (red dashes) against the full model's:",
              "", "| δ0 | J0 where the full B = 0 | full B at the lowest J0 | at the highest |",
              "|---|---|---|---|"]
        for e in col["exact_B_line"]:
            L.append(f"| {e['delta0']} | {_g(e['J_B_full']) if e['J_B_full'] else 'none'} | "
                     f"{_g(e.get('B_full_at_low_J'), 4)} | {_g(e.get('B_full_at_high_J'), 4)} |")
    L += ["", "## 4. Growth rates", "",
          f"Transverse modes of an x-uniform layer at h0 = {gr['h0']:.5g} (full A0 = "
          f"{gr['A0_full']:.4g}, reduced {gr['A0_reduced_at_h0']:.4g}); G = 0 runs, "
          f"nz = {cfg.growth.nz}, {cfg.growth.ny} cells per half wavelength.", "",
          f"![growth]({figs['growth']})", "",
          "λ exact is the full model's own linear theory (``fullmodel.stability``, Chebyshev "
          "N = 24, no thin-layer approximation): the 3D runs converge to it, and the reduced "
          "model's error is measured against it.", "",
          "| closure | ky | ky h0 | λ full 3D | ± | λ exact | 3D - exact | λ reduced | "
          "reduced - exact |", "|---|---|---|---|---|---|---|---|---|"]
    for closure, d in gr["closures"].items():
        for r in d["rows"]:
            ex = r.get("lambda_exact")
            ref = ex if ex is not None else r["lambda_full"]
            rel3d = "—" if ex is None else f"{(r['lambda_full'] - ex) / abs(ex):+.2%}"
            rel = (r["lambda_reduced"] - ref) / abs(ref)
            L.append(f"| {closure} | {r['ky']} | {r['ky_h0']:.3g} | {r['lambda_full']:.5g} | "
                     f"{r['lambda_full_change']:.1g} | {_g(ex)} | {rel3d} | "
                     f"{r['lambda_reduced']:.5g} | {rel:+.1%} |")
    for closure, d in gr["closures"].items():
        band = d.get("exact_band")
        if band and band["ky_max"]:
            edge = band["ky_band"]
            L.append("")
            L.append(f"Exact band ({closure}): most unstable ky = {band['ky_max']:.4g} (ky h0 = "
                     f"{band['ky_max'] * gr['h0']:.3g}, wavelength "
                     f"{2 * math.pi / (band['ky_max'] * gr['h0']):.3g} h0), λ_max = "
                     f"{band['growth_max']:.4g}; upper band edge: "
                     + ("none — with Gn = 0 the rate stays positive and decays like ky⁻²"
                        if edge == "unbounded" else f"{_g(edge)}") + ".")
    S = cfg.spatial
    rel = (sp["kappa_full"] - sp["kappa_reduced"]) / abs(sp["kappa_reduced"])
    L += ["", f"Steady inlet mode cos(k0 y), k0 = {sp['k0']}, in a {S.Lx} × "
          f"{sp['mesh']['Ly']:.4g} chute ({S.nx}×{S.ny}×{S.nz} cells, t = {S.t_end}): "
          f"κ full = {sp['kappa_full']:.5g} (change over the last 20 % of the run "
          f"{sp['kappa_change']:.1g}; two-exponential fit: "
          f"{_two(sp['kappa_two_mode'])}), κ reduced = {sp['kappa_reduced']:.5g} at its own "
          f"state, {sp['kappa_reduced_at_full_state']:.5g} at the full (h0, A0); "
          f"difference {rel:+.1%}."
          + (f"  Exact linear theory of the full model: κ = {sp['kappa_exact']:.5g}, "
             f"absolute growth rate at k0 {_g(sp.get('absolute_growth_exact'), 3)}."
             if sp.get("kappa_exact") is not None else "")
          + f"  The reduced solver on the same chute (A forced, Δx = "
          f"0.5): κ = {sp['reduced_solver']['kappa']:.5g}.  Reduced absolute growth rate at k0: "
          f"{sp['absolute_growth_reduced']:.3g} (< 0: convective).", "",
          f"Noise amplification in the pattern chute, rate of rms_y(h) over x in "
          f"{chute['fit_window_x']}: full {_g(chute['full']['amplification_rate'], 4)}, "
          f"reduced {_g(chute['thin']['amplification_rate'], 4)}; the reduced model's "
          f"largest spatial rate is {_g(chute['reduced_spatial_growth_max'], 4)} "
          f"(k0 = {_g(chute['reduced_k0_of_max'], 3)}).", "",
          "Per transverse mode of the noise (rms in time over the second half of the run, "
          "rate over the same window)"
          + ("." if chute["thin_completed"] else
             f"; the reduced solver's run stopped at t = {chute['thin_last_time']:.4g} and is "
             "nonlinear by its second half (h range "
             f"{chute['h_range']['thin'][0]:.3g} … {chute['h_range']['thin'][1]:.3g}): its "
             "rates at large k are those of harmonics, not of linear modes."), "",
          "| model | k | downstream rate | reduced theory κ(k) |", "|---|---|---|---|"]
    mo = chute["modal"]
    theory_k, theory_r = mo["reduced_theory"]["k"], mo["reduced_theory"]["rate"]
    for key, name in (("full", "full"), ("thin", "reduced solver")):
        for k, r in zip(mo[key]["k"], mo[key]["rate"], strict=False):
            L.append(f"| {name} | {k:.4g} | {_g(r, 4)} | "
                     f"{float(np.interp(k, theory_k, theory_r)):.4g} |")
    L += [""]
    Ch = cfg.chute
    L += ["## 5. The chute pattern", "",
          f"{Ch.Lx} × {Ch.Ly} chute, t = {Ch.t_end}, inlet noise ε = {Ch.eps} (full model: "
          f"flux and 1 - ρ, 9 modes cos(mπy/Ly), walls; thin layer: A, ε A0, white on its "
          f"{Ch.thin_ny}-point periodic grid).  Full model {Ch.nx}×{Ch.ny}×{Ch.nz} cells; "
          f"thin layer Δx = {Ch.thin_dx}, Δt = {Ch.thin_dt}.", "",
          f"![maps]({figs['maps']})", "", f"![profiles]({figs['profiles']})", "",
          ("The thin-layer run completed." if chute["thin_completed"] else
           f"**The thin-layer run stopped at t ≈ {chute['thin_last_time']:.4g}** "
           f"({chute['thin_error']}): eqs. 14-16 do not saturate — crests thicken while "
           "troughs drain — so it is shown at its last finite snapshot and the full model "
           "at the same time."), "",
          f"| | full, t = {chute['full_at_thin_time']['t']:.4g} | thin layer, t = "
          f"{chute['thin_last_time']:.4g} | full, t = {chute['full']['t']:.4g} |",
          "|---|---|---|---|",
          f"| rms_y(h) at the far end | {chute['full_at_thin_time']['rms_h_far_end']:.3g} | "
          f"{chute['thin']['rms_h_far_end']:.3g} | {chute['full']['rms_h_far_end']:.3g} |",
          f"| corr(h, A) at the far end | "
          f"{_g(chute['full_at_thin_time']['crest_correlation_far_end'], 3)} | "
          f"{_g(chute['thin']['crest_correlation_far_end'], 3)} | "
          f"{_g(chute['full']['crest_correlation_far_end'], 3)} |",
          f"| h range | {_g(chute['full_at_thin_time']['h_range'][0], 4)} … "
          f"{_g(chute['full_at_thin_time']['h_range'][1], 4)} | "
          f"{_g(chute['h_range']['thin'][0], 4)} … {_g(chute['h_range']['thin'][1], 4)} | "
          f"{_g(chute['h_range']['full'][0], 4)} … {_g(chute['h_range']['full'][1], 4)} |", ""]
    L += ["## 6. Where the paper disagrees", "",
          "| item | where | paper | this project | difference | evidence |",
          "|---|---|---|---|---|---|"]
    for r in disc:
        L.append(f"| {r['item']} | {r['where']} | {_g(r['paper'])} | {_g(r['project'])} | "
                 f"{_g(r.get('difference'), 3)} | {r['evidence']} |")
    lines, saturation_figures = _saturation_lines(inp, out)
    L += lines
    lines, temporal_figures = _temporal_lines(inp, out)
    L += lines
    saturation_figures |= temporal_figures
    (out / "report.md").write_text("\n".join(L) + "\n")
    numbers = {"config": cfg.to_dict(), "figures": figs,
               "saturation_figures": saturation_figures,
               "saturation": data["saturation"]["result"], "sections": {
        k: data[k]["result"] for k in ("coefficients", "growth")},
        "columns": {k: col[k] for k in ("sweep", "folds")},
        "spatial": {k: v for k, v in sp.items() if k not in ("history",)},
        "chute": chute, "paper_discrepancies": disc,
        "wall_s": {k: data[k]["wall_s"] for k in data}}
    (out / "report.json").write_text(json_dumps(numbers, default=str))
    return out / "report.md"
