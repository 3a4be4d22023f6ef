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
# # Do the stripes saturate? The nonlinear stage in both models
#
# **Shows:** the pattern chute of issue #12 — periodic sides three of the full model's
# most unstable wavelengths wide, inlet noise, three transit times — in the layer-resolved
# model and in the thin-layer model on the same chute:
#
# 1. h(x, y) maps at several times, and the space–time diagram of δh(y) at the far
#    station (x = 0.9 Lx);
# 2. the modulation rms δh/h0 and rms δA/A0 against x, with the exact linear theory's
#    spatial rate κ(ky_max) as the reference slope: onset, growth, saturation;
# 3. the far-end transverse spectrum against the exact ky_max;
# 4. the secondary flow (v_y, v_z) in the far station's y–z section;
# 5. the a-priori test: the thin-layer fluxes evaluated on the full model's own h and A;
# 6. the amplitude equation on the same states; 7. the quench at Gn = 0.35 (hydrostatics
#    switched on in the grown pattern); 8. the temporal problem: x-uniform stripes grown in
#    time in a layer periodic in x and y, at four Gn, on three meshes, and beyond the
#    band's edge.
#
# **Time:** a few seconds in full mode (it reads the committed study); about a minute in
# short mode (`CHUTEFLOW_SHORT=1`, the tests' mode), which runs the study's tiny chute
# (`benchmarks/saturation_study.py --short`; `SATURATION_DIR` set: reads that study
# instead, as the tests do): every step runs, no conclusion holds.
#
# **Reads:** `benchmarks/results/saturation/report_point_dx1.5/` (`saturation.json`,
# `pattern_full.h5`, `pattern_thin.h5`), written by
# `python benchmarks/saturation_study.py CASE --full-run RUN --output DIR` after the full
# model's run `mpirun -n 2 python -m fullmodel run
# benchmarks/saturation/report_point_dx1.5.toml --output RUN` (hours on 2 cores: it
# slows as the stripes grow; see the results folder's README).  `SATURATION_DIR=DIR`
# reads another study.  Sections 7 and 8 read the committed `quench_gn0.35/quench.json` and
# `temporal/temporal.json` in both modes.
#
# **Run:** open it with `bash .ci/lab`; execute every notebook into `results/notebooks/`
# with `bash .ci/notebooks` (`--short` for the short mode).

# %%
import json
import os
import pathlib
import subprocess
import sys
import tempfile

import matplotlib.pyplot as plt
import numpy as np

from comparison import saturation, saturation_plots

ROOT = pathlib.Path(saturation.__file__).resolve().parents[1]  # the repository of this venv
SHORT = os.environ.get("CHUTEFLOW_SHORT") == "1"
if SHORT and "SATURATION_DIR" not in os.environ:  # the tests pass the study they ran
    study = pathlib.Path(tempfile.mkdtemp(prefix="saturation-short-"))
    subprocess.run([sys.executable, str(ROOT / "benchmarks" / "saturation_study.py"),
                    "--short", "--output", str(study)], check=True, cwd=ROOT,
                   capture_output=True)
else:
    study = pathlib.Path(os.environ.get(
        "SATURATION_DIR", ROOT / "benchmarks" / "results" / "saturation" / "report_point_dx1.5"))
data = json.loads((study / "saturation.json").read_text())
full, sections = saturation.load_pattern_data(study / "pattern_full.h5")
thin = (saturation.load_pattern_data(study / "pattern_thin.h5")[0]
        if (study / "pattern_thin.h5").exists() else None)
theory = data["linear_theory"]
print(f"study: {study}{'  (short mode: a tiny chute, no conclusions)' if SHORT else ''}")
print(f"exact linear theory: h0 = {theory['h0']:.4f}, c = {theory['wave_speed']:.4f}, "
      f"ky_max = {theory['ky_max']:.4f} (wavelength {theory['wavelength_max']:.2f}), "
      f"growth {theory['growth_max']:.4f}, κ(ky_max) = {theory['kappa_at_ky_max']:.4f}; "
      f"reduced ky_max = {theory['thinlayer']['ky_max']:.4f}")
print(f"full run to t = {full.t[-1]:.1f}; thin-layer run: {data['thin_run']}")

# %% [markdown]
# ## 1. The surface and the far station's space–time diagram

# %%
records = {"full": full} | ({"thin": thin} if thin is not None else {})
fig, axes = plt.subplots(len(records), 3, figsize=(12, 2.4 * len(records)), squeeze=False)
for row, (name, rec) in zip(axes, records.items(), strict=True):
    picks = [rec.t.size // 3, 2 * rec.t.size // 3, rec.t.size - 1]
    for ax, k in zip(row, picks, strict=True):
        im = ax.pcolormesh(rec.x, rec.y, rec.h[k] / rec.h0, cmap="gray", shading="gouraud")
        ax.set_title(f"{name}: h/h0 at t = {rec.t[k]:.0f}", fontsize=9)
        fig.colorbar(im, ax=ax)
fig.tight_layout()

# %%
fig, axes = plt.subplots(1, len(records), figsize=(6 * len(records), 3), squeeze=False)
for ax, (name, rec) in zip(axes[0], records.items(), strict=True):
    i = rec.station()
    dh = rec.h[:, :, i] - rec.h[:, :, i].mean(axis=1, keepdims=True)
    lim = np.abs(dh).max() / rec.h0 or 1.0
    im = ax.pcolormesh(rec.t, rec.y, dh.T / rec.h0, cmap="RdBu_r", vmin=-lim, vmax=lim,
                       shading="auto")
    ax.set_xlabel("t")
    ax.set_ylabel("y")
    s = data["results"][name]["stripes"]
    ax.set_title(f"{name}: δh/h0 at x = {rec.x[i]:.1f} ({s['merges']} merges, "
                 f"{s['splits']} splits)", fontsize=9)
    fig.colorbar(im, ax=ax)
fig.tight_layout()

# %% [markdown]
# ## 2. Onset, growth and saturation downstream
#
# The time mean over the analysis window (from one transit time Lx/c on; a window in
# which the far field still grows is reported as not saturated).  The dotted
# line has the exact linear theory's spatial rate κ(ky_max).

# %%
fig, ax = plt.subplots(figsize=(7, 3.5))
for name, style in (("full", "k"), ("thin", "r")):
    res = data["results"].get(name, {})
    d = res.get("downstream")
    if not d:
        continue
    x = np.asarray(d["x"])
    ax.semilogy(x, d["rms_h_over_h0"], style + "-", label=f"{name}: rms δh/h0")
    ax.semilogy(x, d["rms_A_over_A0"], style + "--", label=f"{name}: rms δA/A0")
d = data["results"]["full"]["downstream"]
x = np.asarray(d["x"])
ref = np.asarray(d["rms_h_over_h0"])
x0 = d["onset_x"] or x[len(x) // 3]
j = int(np.argmin(np.abs(x - x0)))
ax.semilogy(x, ref[j] * np.exp(theory["kappa_at_ky_max"] * (x - x[j])), "k:", lw=0.8,
            label="exact κ(ky_max)")
ax.set_ylim(max(1e-7, 0.3 * ref.min()), 3 * max(ref.max(), 1e-6))
ax.set_xlabel("x")
ax.legend(fontsize=7)
plt.show()
for name in records:
    d = data["results"][name]["downstream"]
    print(f"{name}: far rms δh/h0 = {d['far_rms_h_over_h0']:.3g}, onset x = {d['onset_x']}, "
          f"linear-part rate {d['linear_part_rate']}, far-field rate {d['far_field_rate']:.3g}"
          f" -> nonlinear {d['nonlinear']}, saturated {d['saturated']}")

# %% [markdown]
# ## 3. The far-end spectrum

# %%
fig, ax = plt.subplots(figsize=(6, 3.2))
for name, style in (("full", "ko-"), ("thin", "rs-")):
    s = data["results"].get(name, {}).get("spectrum")
    if s:
        ax.semilogy(np.asarray(s["ky"][1:]), np.asarray(s["power"][1:]), style, ms=3,
                    label=f"{name}: dominant ky = {s['dominant_ky']:.3f}")
ax.axvline(theory["ky_max"], color="k", lw=0.6, label="exact ky_max")
ax.axvline(theory["thinlayer"]["ky_max"], color="r", lw=0.6, ls="--", label="reduced ky_max")
ax.set_xlabel("ky")
ax.set_ylabel("power of δh")
ax.legend(fontsize=7)
plt.show()

# %% [markdown]
# ## 4. The secondary flow in the far station's y–z section

# %%
sec = sections[-1]
fig, ax = plt.subplots(figsize=(9, 2.8))
im = ax.pcolormesh(sec["y"], sec["z"], sec["vx"], cmap="viridis", shading="gouraud")
speed = np.hypot(sec["vy"], sec["vz"]).max() or 1.0
ax.quiver(sec["y"], sec["z"], sec["vy"], sec["vz"], color="w", scale=10 * speed)
fig.colorbar(im, ax=ax, label="v_x")
ax.set_xlabel("y")
ax.set_ylabel("z")
ax.set_title(f"x = {sec['x']:.1f}, t = {sec['t']:.0f}; arrows (v_y, v_z), "
             f"max {speed:.2g}", fontsize=9)
plt.show()
print(json.dumps({k: v for k, v in data["results"]["full"].get(
    "secondary_flow_window", {}).items() if k.startswith("mean_")}, indent=1))

# %% [markdown]
# ## 5. The thin-layer fluxes on the full model's states (a priori)

# %%
ap = data["results"]["full"]["a_priori_fluxes"]
saturation_plots.draw_fluxes(plt.figure(figsize=(6, 3.2)), ap)
plt.show()
print("best-fit factors of Jy's two thin-layer terms:", ap["Jy_best_fit_factors"])

# %% [markdown]
# ## 6. The amplitude equation (eq. 14) on the full model's states (a priori)
#
# Left: is the full model's A (the projection of 1 − ρ on sin(πz/2h)) the local
# equilibrium of its own h and δ = δ0 − β∂x h — eq. 14's root, or that of an exact flat
# column of the 3D equations? Right: the measured ∂t A against eq. 14's tendency
# R + D + S and its two big terms. (Runs analysed before this section existed have no
# such record; rerun the study with `--full-run`.)

# %%
am = data["results"]["full"].get("a_priori_amplitude")
if am is None:
    print("this study has no a_priori_amplitude record")
else:
    saturation_plots.draw_amplitude_equation(plt.figure(figsize=(10, 3.4)), am)
    plt.show()
    print(json.dumps({k: am[k] for k in ("A_minus_thin_equilibrium_rms_over_A0",
                                         "A_minus_column_equilibrium_rms_over_A0",
                                         "tendency_error_rms_over_rms_tendency",
                                         "term_rms", "solid_fraction")}, indent=1))

# %% [markdown]
# ## 7. Hydrostatics switched on: the quench at Gn = 0.35
#
# The report-point run continued from t = 269.2 (troughs at 0.25 h0 and draining) with the
# normal-gravity term Gn = G cot 30° (`benchmarks/saturation/quench_gn0.35.toml`), beside
# the run it came from. Read from the committed
# `benchmarks/results/saturation/quench_gn0.35/quench.json` in both modes (made by
# `benchmarks/saturation_quench.py`; its README says what the quench is and is not).

# %%
quench_file = ROOT / "benchmarks" / "results" / "saturation" / "quench_gn0.35" / "quench.json"
quench = json.loads(quench_file.read_text())
runs = [("Gn = 0 (the pattern run)", quench["reference"])] + [
    (f"Gn = {q['Gn']:g} (quench)", q) for q in quench["quenches"]]
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.4))
for label, r in runs:
    line, = ax1.semilogy(r["t"], r["h_min_over_h0"], label=f"{label}: thinnest point")
    ax1.semilogy(r["t"], r["h_max_over_h0"], "--", color=line.get_color())
    ax2.plot(r["t"], r["far_rms_over_h0"], color=line.get_color(), label=label)
ax1.set(xlabel="t", ylabel="h / h0", title="thinnest (solid) and thickest (dashed) point")
ax2.set(xlabel="t", ylabel="rms δh/h0 at x = 0.9 Lx", title="far-station amplitude")
ax1.legend(fontsize=7)
ax2.legend(fontsize=7)
plt.show()
q = quench["quenches"][0]
print(f"quench to t = {q['t'][-1]:.1f}: crests {q['h_max_over_h0'][0]:.2f} -> "
      f"{q['h_max_over_h0'][-1]:.2f} h0, far rms {q['far_rms_over_h0'][0]:.3f} -> "
      f"{q['far_rms_over_h0'][-1]:.3f}, thinnest point {q['h_min_over_h0'][-1]:.3f} h0 "
      f"at x = {q['h_min_x'][-1]:.1f}, y = {q['h_min_y'][-1]:.1f}")

# %% [markdown]
# ## 8. The temporal problem: x-uniform stripes in a layer periodic in x and y
#
# The far field's stripes are x-uniform, so they can also be grown in time in a layer
# without ends (`mesh.ends = "periodic"`), one exact most-unstable wavelength wide, from
# h0 (1 + a cos 2πy/Ly): seconds to minutes per run instead of hours, on meshes down to
# dy = 0.36. Read from the committed
# `benchmarks/results/saturation/temporal/temporal.json` and `beyond_edge.json` in both
# modes (made by `benchmarks/saturation_temporal.py`; the folder's README gives the calls,
# the load and the conclusions). Left: the
# thinnest point against t at each Gn (finest mesh); middle: beyond the band's edge
# (Gn = 1.05, linearly stable) from several amplitudes; right: the growth rate against the
# mode's amplitude, divided by the linear rate, against a² — a rising line is a positive
# Landau coefficient (subcritical: the nonlinearity speeds the growth up).

# %%
temporal_dir = ROOT / "benchmarks" / "results" / "saturation" / "temporal"
temporal = json.loads((temporal_dir / "temporal.json").read_text())
beyond = json.loads((temporal_dir / "beyond_edge.json").read_text())
fig, (ax1, ax3, ax2) = plt.subplots(1, 3, figsize=(14, 3.8))
rows = []
for st in temporal["studies"] + beyond["studies"]:
    if not st["runs"]:
        continue
    run = st["runs"][-1]  # the finest mesh
    hist, th = run["history"], st["theory"]
    label = f"Gn = {th['Gn']:g}, a = {st['amplitude']:g}"
    ax = ax1 if th["box_rate"] > 0 else ax3
    ax.plot(hist["t"], hist["h_min_over_h0"], label=f"{label}, ny = {run['ny']} ({hist['fate']})")
    rates, landau = run["amplitude_rates"], run["landau"]
    if th["box_rate"] > 0 and len(rates["rate"]):
        a = np.asarray(rates["amplitude"])
        ax2.plot(a**2, np.asarray(rates["rate"]) / th["box_rate"], "o-", ms=3, label=label)
    half = [r["history"]["t_first_below"]["0.5"] for r in st["runs"]]
    rows.append((th["Gn"], st["amplitude"], st["across_meshes"]["ny"],
                 st["across_meshes"]["fates"], [None if t is None else round(t, 1) for t in half],
                 landau.get("c")))
for ax, title in ((ax1, "inside the band: the thinnest point"),
                  (ax3, "Gn = 1.05, beyond the edge: from several a")):
    ax.axhline(temporal["floor_over_h0"], color="k", lw=0.6, ls=":")
    ax.set(xlabel="t", ylabel="h_min / h0", title=title)
    ax.legend(fontsize=6)
ax2.set(xlabel="a² (mode amplitude / h0, squared)", ylabel="d ln a/dt ÷ exact λ(ky)",
        title="growth rate against amplitude")
ax2.legend(fontsize=6)
plt.show()
print("Gn, a, meshes ny, fates, when h_min reached 0.5 h0 on each, Landau c (finest)")
for row in rows:
    print(row)
print("the reduced model in the same boxes:",
      [(st["theory"]["Gn"], st["reduced_model"]["fate"], st["reduced_model"]["t_fate"])
       for st in temporal["studies"]])
