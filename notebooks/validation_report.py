# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: chuteflow (dolfinx 0.5.2 venv)
#     language: python
#     name: chuteflow
# ---

# %% [markdown]
# # The same chute with both models
#
# **Shows:** the validation report (`python -m comparison.report`, the main job
# `bash .ci/main`) interactively: one operating point shared by the layer-resolved model
# and the thin-layer theory and, section by section, where the theory holds — the ansatz
# against full columns, the flux coefficients from 3D Stokes flows, the fold of the steady
# states, transverse and spatial growth rates, the chute pattern of both models, where
# the paper's printed formulas and numbers disagree, and the stored studies of the
# nonlinear stage (do the stripes saturate?).
#
# **Time:** a few seconds in full mode when the report folder exists; 1–2 minutes in
# short mode (`CHUTEFLOW_SHORT=1`, the tests' mode), which computes the `tiny` preset
# serially instead (far too coarse for conclusions, but every step runs) unless
# `REPORT_DIR` is set (the tests pass the tiny report they have already computed).
#
# **Reads:** the main job's report folder, `results/main/` by default (`REPORT_DIR=DIR` to
# read another, e.g. `benchmarks/results/report_full`).  **If it is missing, run
# `bash .ci/main` first** (about 6 minutes on 2 cores); without it this notebook falls back
# to computing the `tiny` preset, and says so.  To compute at another resolution,
# `mpirun -n 2 .venv/bin/python -m comparison.report run --output OUT --config
# coarse|full|FILE.toml`.
#
# **Run:** open it with `bash .ci/lab`; execute every notebook into `results/notebooks/`
# with `bash .ci/notebooks` (`--short` for the short mode).  The main job writes its HTML
# export next to the report (`results/main/notebooks/`).

# %%
import json
import os
import pathlib
import tempfile

import matplotlib.pyplot as plt
import numpy as np

import fullmodel
from comparison.report.compute import compute_all
from comparison.report.config import load
from comparison.report.render import chute_numbers, load_inputs, paper_discrepancies, render

SHORT = os.environ.get("CHUTEFLOW_SHORT") == "1"
root = pathlib.Path(fullmodel.__file__).resolve().parents[1]  # the repository of this venv
out = pathlib.Path(os.environ.get("REPORT_DIR", root / "results" / "main"))
# Short mode computes the tiny preset unless REPORT_DIR names a report (the tests pass theirs).
if (SHORT and "REPORT_DIR" not in os.environ) or not (out / "config.json").exists():
    if not SHORT:
        print(f"*** {out} holds no report: run `bash .ci/main` first (or set REPORT_DIR). ***\n"
              "*** Computing the tiny preset instead (about 2 minutes; too coarse for "
              "conclusions). ***")
    out = pathlib.Path(tempfile.mkdtemp(prefix="report-"))
    compute_all(load("tiny"), out)
    render(out)  # report.md and its figures in the temporary folder
inp = load_inputs(out)  # checked: every section made with one configuration
cfg, data = inp["config"], inp["data"]
print(f"report '{cfg.name}' in {out} (report.md: {out / 'report.md'})")
print(json.dumps(cfg.point.to_dict()))

# %% [markdown]
# ## 1. Is the ansatz right?  ρ(z) of full flat-layer columns
#
# The full column is the 1D steady order-parameter problem; the ansatz is
# $1 - A \sin(\pi z / 2h)$ with $A$ the projection of the full profile.

# %%
res = data["columns"]["result"]
fig, ax = plt.subplots(figsize=(5, 4))
for pr in res["profiles"]:
    line, = ax.plot(pr["rho"], pr["zeta"], label=f"full, h/h_c = {pr['h_over_hc']}")
    ax.plot(pr["ansatz"], pr["zeta"], "--", color=line.get_color())
ax.set_xlabel("ρ")
ax.set_ylabel("z/h")
ax.legend()
plt.show()
for r in res["sweep"]["rows"]:
    if "A_full" in r:
        print(f"δ {r['delta']}, h/h_c {r['h_over_hc']} ({r['branch']}): A {r['A_full']:.4f} "
              f"(reduced {r['A_reduced'] or float('nan'):.4f}), misfit {r['ansatz_misfit']:.2e}")

# %% [markdown]
# ## 2. The flux coefficients from 3D Stokes flows

# %%
co = data["coefficients"]["result"]
print(f"μ  = {co['mu']['value']:.6f}  (thin layer {co['mu']['thin_layer']:.6f})")
print(f"α2 = {co['alpha2']['value']:.6f}  (thin layer {co['alpha2']['thin_layer']:.6f})")
for c in ("paper", "traction_free"):
    print(f"α1 [{c}] = {co['alpha1'][c]['value']:.6f}")
print(f"thin layer α1 = {co['alpha1']['thin_layer']:.6f}; α1 - 1/2 = "
      f"{co['alpha1']['traction_free_derived']:.6f}")

# %% [markdown]
# ## 3. Steady states: the fold of both models

# %%
folds = res["folds"]
d = [f["delta0"] for f in folds]
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.semilogy(d, [f["J_fold_reduced"] for f in folds], "k-o", label="reduced")
ax.semilogy(d, [f["J_fold_full"] for f in folds], "rs", mfc="none", label="full")
ax.set_xlabel("δ0")
ax.set_ylabel("fold flux J_fold")
ax.legend()
plt.show()

# %% [markdown]
# ## 4. Growth rates: transverse λ(ky) and the spatial rate of a forced inlet mode

# %%
gr, sp = data["growth"]["result"], data["spatial"]["result"]
fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.5))
for closure, dd in gr["closures"].items():
    line, = a.plot(dd["reduced_curve"]["ky"], dd["reduced_curve"]["lambda"],
                   label=f"reduced, {closure}")
    a.plot([r["ky"] for r in dd["rows"]], [r["lambda_full"] for r in dd["rows"]], "o",
           color=line.get_color(), label=f"full, {closure}")
a.set_xlabel("ky")
a.set_ylabel("λ")
a.legend(fontsize=8)
b.semilogy(sp["x"], np.abs(sp["mode"]), "k-", label=f"full κ = {sp['kappa_full']:.4f}")
b.set_xlabel("x")
b.set_ylabel("|ĥ(x)|")
b.set_title(f"reduced κ = {sp['kappa_reduced']:.4f}")
b.legend()
plt.show()

# %% [markdown]
# ## 5. The chute pattern, both models

# %%
ch = chute_numbers(inp)
for key in ("full", "thin"):
    print(key, {k: ch[key][k] for k in ("amplification_rate", "rms_h_far_end",
                                        "crest_correlation_far_end")})
fig, (a, b) = plt.subplots(2, 1, figsize=(8, 5))
a.pcolormesh(inp["full"]["x"], inp["full"]["y"], inp["full"]["h"], cmap="gray")
a.set_title("full model h(x, y)")
b.pcolormesh(inp["thin"]["x"], inp["thin"]["y"], inp["thin"]["h"].T, cmap="gray")
b.set_title("thin-layer model h(x, y)")
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 6. Where the paper's printed formulas and numbers disagree

# %%
for r in paper_discrepancies(inp):
    print(f"{r['item']} [{r['where']}]: paper {r['paper']}, project {r['project']}")

# %% [markdown]
# ## 7. The nonlinear stage: stored pattern studies
#
# The saturation studies (`benchmarks/saturation_study.py`, hours each) are read from their
# stored fields, their statistics recomputed and checked against the study's own record;
# `notebooks/saturation_study.py` explores one in depth.

# %%
for st in inp["data"]["saturation"]["result"]["studies"]:
    d, sm = st["summary"]["downstream"], st["summary"]
    print(f"{st['label']}: Gn = {st['case']['physics'].get('Gn', 0.0)}, t = {st['t_last']:.4g}, "
          f"far rms δh/h0 = {d['far_rms_h_over_h0']:.3g}, steady in t: {d['steady_in_time']}, "
          f"saturated in x: {d['saturated']}, dominant ky = {sm['spectrum']['dominant_ky']:.4g} "
          f"(exact ky_max {st['linear_theory']['ky_max']:.4g}), min h/h0 at the end "
          f"{st['ended']['h_min_last_over_h0']:.3g}")
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
    for ax, name in zip(axes, ("amplitude_x.png", "far_station_in_time.png"), strict=True):
        ax.imshow(plt.imread(out / "saturation" / st["label"] / name))
        ax.axis("off")
    plt.show()

# %% [markdown]
# The temporal records (`benchmarks/saturation_temporal.py`): x-uniform stripes grown in
# time in a layer periodic in x and y, each study's finest mesh — the linear rate λ0
# against the exact one, the Landau coefficient c (> 0: subcritical), when the thinnest
# point reached 0.5 h0, and the fate.

# %%
for rec in inp["data"]["saturation"]["result"].get("temporal", []):
    for st in rec["studies"]:
        run = st["runs"][-1]
        err = "—" if run["lambda0_error"] is None else f"{run['lambda0_error']:+.2%}"
        print(f"{rec['label']}: Gn = {st['Gn']:g}, a = {st['amplitude']:g}, ny = {run['ny']}: "
              f"λ exact {run['exact_rate']:.4g}, λ0 error {err}, c = {run['landau_c']}, "
              f"t(0.5 h0) = {run['t_first_below']['0.5']}, {run['fate']} at {run['t_end']:.4g}")
