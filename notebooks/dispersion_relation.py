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
# # The dispersion relation of both models
#
# **Shows:** the full model's exact linear theory (`fullmodel.stability`: the
# layer-resolved model linearized about its uniform flowing layer and solved as an
# eigenproblem in z by Chebyshev collocation — no thin-layer approximation) next to the
# thin-layer dispersion relation (`thinlayer.stability`), at the validation report's
# operating point (δ0 = 1.5, G = 0.2, η = 1, αy = 0.5, β = 3.14, J0 = 0.2):
#
# 1. the transverse growth rate λ(ky) of both models under both surface closures, with
#    the 3D time-dependent measurements of `benchmarks/results/report_full` as points;
# 2. the eigenfunctions of the most unstable mode (ρ perturbation and vertical velocity);
# 3. the spatial growth rate κ(k0) of a stationary inlet mode (convective instability);
# 4. the effect of the normal-gravity term Gn (the static shear of a surface slope);
# 5. the band over the δ0–J0 plane (most unstable wavelength in units of h0).
#
# **Time:** about 1 minute in full mode, about 25 s in short mode (`CHUTEFLOW_SHORT=1`, the
# tests' mode), on one core.
#
# **Reads:** computes everything here except the 3D points of section 1, which it reads
# from the committed `benchmarks/results/report_full/data/growth.json` (the `--full`
# validation report); if that file is missing it says so and draws the theory alone —
# run `bash .ci/main benchmarks/results/report_full --full` (about 8 minutes on 2 cores)
# to remake it.
#
# **Run:** open it with `bash .ci/lab`; execute every notebook into `results/notebooks/`
# with `bash .ci/notebooks` (`--short` for the short mode).

# %%
import json
import math
import os
import pathlib

import matplotlib.pyplot as plt
import numpy as np

import fullmodel
from common.ansatz import ansatz_integrals
from fullmodel import stability as st
from fullmodel.params import Physics
from thinlayer import stability as thin
from thinlayer.coefficients import ModelCoefficients
from thinlayer.params import ThinLayerParams
from thinlayer.steady import stable_uniform_state

SHORT = os.environ.get("CHUTEFLOW_SHORT") == "1"
POINT = dict(delta0=1.5, G=0.2, eta=1.0, alpha_y=0.5, beta=3.14)
J0 = 0.2
MU = ansatz_integrals().mu
layers = {c: st.layer_for(Physics(**POINT, closure=c), J0=J0, N=24)
          for c in ("paper", "traction_free")}
h0 = layers["paper"].base.h0
p = ThinLayerParams(delta0=1.5, beta=3.14, flux_coeff=MU * 0.2, alpha_y=0.5, eta=1.0, J0=J0)
state = stable_uniform_state(p)
print(f"full model: h0 = {h0:.5f}, A0 = {layers['paper'].base.A:.5f}; "
      f"reduced: h0 = {state.h0:.5f}, A0 = {state.A0:.5f}")


def reduced_rate(ky, closure):
    """The thin-layer slow mode at kx = 0; under traction_free α1 - αy/(2η)."""
    import dataclasses

    c = ModelCoefficients.from_params(p)
    if closure == "traction_free":
        c = dataclasses.replace(c, alpha1=c.alpha1 - 0.25)
    M = thin._matrix(thin._lin(p, state.h0, state.A0, c), 0.0, ky)
    return np.linalg.eigvals(M).real.max(axis=-1)


# %% [markdown]
# ## 1. Transverse growth rate
# Lines: the exact theory of each model; points: 3D runs (walls, nz = 6, 12 cells per half
# wavelength, `report_full`). With Gn = 0 the full model's band has no upper edge: the rate
# decays like ky⁻² but stays positive, while the thin-layer band closes.

# %%
ky = np.linspace(0.01, 1.2 if SHORT else 2.0, 40 if SHORT else 120)
fig, ax = plt.subplots(figsize=(6, 4))
for (closure, layer), color in zip(layers.items(), ("C0", "C3"), strict=True):
    ax.plot(ky * h0, st.transverse_growth(layer, ky), "-", color=color,
            label=f"full, exact ({closure})")
    ax.plot(ky * h0, reduced_rate(ky, closure), ":", color=color,
            label=f"thin layer ({closure})")
root = pathlib.Path(fullmodel.__file__).resolve().parents[1]  # the repository of this venv
data = root / "benchmarks" / "results" / "report_full" / "data" / "growth.json"
if data.exists():
    growth = json.loads(data.read_text())["result"]
    for (closure, d), color in zip(growth["closures"].items(), ("C0", "C3"), strict=True):
        ax.plot([r["ky_h0"] for r in d["rows"]], [r["lambda_full"] for r in d["rows"]], "o",
                color=color, mfc="none", label=f"3D runs ({closure})")
else:
    print(f"no 3D points: {data} is missing "
          "(bash .ci/main benchmarks/results/report_full --full makes it)")
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("ky h0")
ax.set_ylabel("Re λ")
ax.set_ylim(-0.05, 0.2)
ax.legend(fontsize=7)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 2. The most unstable mode
# ρ perturbation r(z) and vertical velocity w(z) of the leading eigenvector at ky_max,
# normalized by the surface displacement ĥ.

# %%
band = st.transverse_band(layers["paper"])
lam, modes = layers["paper"].eigenmodes(0.0, band["ky_max"])
scale = modes["h"][0]
fig, (a, b) = plt.subplots(1, 2, figsize=(8, 3.2), sharey=True)
a.plot((modes["r"][:, 0] / scale).real, modes["z"], "k-")
a.set_xlabel("r / ĥ")
a.set_ylabel("z")
b.plot((modes["w"][:, 0] / scale).real, modes["z"], "k-")
b.set_xlabel("w / ĥ")
fig.suptitle(f"paper closure, ky h0 = {band['ky_max'] * h0:.3f}, λ = {lam[0].real:.4g}",
             fontsize=9)
fig.tight_layout()
plt.show()
print(f"most unstable wavelength: {2 * math.pi / (band['ky_max'] * h0):.3f} h0; "
      f"λ_max = {band['growth_max']:.4g}; band edge: {band['ky_band']}")

# %% [markdown]
# ## 3. Spatial growth of a stationary inlet mode (paper closure)
# κ = -Im kx* of the causal downstream root of λ(kx*, k0) = 0 in both models.

# %%
k0 = np.linspace(0.05, 1.0, 6 if SHORT else 16) / h0
kappa_full = [st.spatial_growth(layers["paper"], float(k))[0] for k in k0]
kappa_thin = thin.spatial_growth(p, state, k0)
fig, ax = plt.subplots(figsize=(5.5, 3.6))
ax.plot(k0 * h0, kappa_full, "k-o", ms=3, label="full, exact")
ax.plot(k0 * h0, kappa_thin, "b:", label="thin layer")
ax.set_xlabel("k0 h0")
ax.set_ylabel("κ (downstream growth per unit x)")
ax.legend()
fig.tight_layout()
plt.show()
absolute = st.absolute_growth(layers["paper"], band["ky_max"])
print(f"absolute growth rate at ky_max: {absolute:.4g} (< 0: convective)")

# %% [markdown]
# ## 4. Normal gravity closes the band
# With Gn > 0 the static shear of a surface slope drives fluid off the crests. At long
# waves its lateral flux has the depth profile of the downhill flux, so
# B(Gn) = B(0) - Gn J0/G and the band closes at Gn = B(0) G/J0.

# %%
gns = np.linspace(0.0, 1.2, 5 if SHORT else 13)
Bs = [st.longwave_B(st.layer_for(Physics(**POINT, Gn=g), J0=J0, N=24)) for g in gns]
fig, ax = plt.subplots(figsize=(5, 3.4))
ax.plot(gns, Bs, "ko", label="exact theory")
ax.plot(gns, Bs[0] - gns * J0 / POINT["G"], "k--", lw=0.8, label="B(0) - Gn J0 / G")
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("Gn")
ax.set_ylabel("B = λ / ky² (ky → 0)")
ax.legend()
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 5. The band over the δ0–J0 plane
# Most unstable wavelength over h0 of the full model (G, η, αy, β as above).

# %%
deltas = np.linspace(1.1, 1.9, 4 if SHORT else 12)
fluxes = np.geomspace(0.1, 2.0, 4 if SHORT else 12)
wavelength = np.full((len(deltas), len(fluxes)), np.nan)
for i, d in enumerate(deltas):
    ph = Physics(**(POINT | {"delta0": float(d)}))
    branch = st.FluxBranch(ph, 16)
    for j, J in enumerate(fluxes):
        if J < branch.J_fold:
            continue
        layer = st.LinearLayer(branch.state(float(J)), ph)
        b = st.transverse_band(layer, samples=24)
        if b["ky_max"]:
            wavelength[i, j] = 2 * math.pi / (b["ky_max"] * layer.base.h0)
fig, ax = plt.subplots(figsize=(5.5, 4))
mesh = ax.pcolormesh(fluxes, deltas, wavelength, shading="nearest")
ax.set_xscale("log")
ax.set_xlabel("J0")
ax.set_ylabel("δ0")
fig.colorbar(mesh, label="most unstable wavelength / h0 (blank: no fluidized state)")
fig.tight_layout()
plt.show()
