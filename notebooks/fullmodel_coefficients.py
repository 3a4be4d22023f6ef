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
# # The full model measures the thin-layer theory
#
# **Shows:** the thin-layer flux coefficients μ, α1 (both free-surface closures) and α2
# measured by the layer-resolved model (3D Stokes with the ρ-dependent stress on a layered
# gmsh chute, P2–P1), with mesh convergence, and the self-consistent flat-layer column
# against the reduced cubic and the ansatz.
#
# **Time:** about 45 s in full mode, about 20 s in short mode (`CHUTEFLOW_SHORT=1`, coarse
# meshes, the tests' mode), on one core.
#
# **Reads:** computes every number itself (serially, dolfinx); section 4 compares them with
# the recorded benchmark `benchmarks/results/fullmodel_coefficients.json` (committed; if it
# is missing, run `python benchmarks/fullmodel_coefficients.py` first to record it).
#
# **Run:** open it with `bash .ci/lab`; execute every notebook into `results/notebooks/`
# with `bash .ci/notebooks` (`--short` for the short mode).
#
# The thin-layer model of Aranson & Tsimring rests on the ansatz
# $\rho = 1 - A \sin(\pi z / 2h)$ and on three flux coefficients,
# $J_x = \mu h^3 A$ and $J_y = -\alpha_1 h^2 A\, \partial_y h + \alpha_2 h^3 \partial_y A$.
# The layer-resolved model measures each of them:
#
# 1. $\mu$ from the exact ansatz on a flat layer, under layer refinement;
# 2. $\alpha_2$ and $\alpha_1$ from prescribed $A(y)$ and $h(y)$ modes, extrapolated to
#    $k \to 0$, under both free-surface closures (`paper`, `traction_free`);
# 3. the self-consistent flat-layer column: $A$ against the reduced cubic, and the
#    ansatz misfit as $A \to 0$.

# %%
import json
import os
import pathlib

import matplotlib.pyplot as plt
import numpy as np

import fullmodel
from common.ansatz import ansatz_integrals, closed_forms
from comparison.validation import alpha_table, column_sweep, mu_convergence

SHORT = os.environ.get("CHUTEFLOW_SHORT") == "1"
ref, printed = ansatz_integrals(), closed_forms()
print(f"thin-layer integrals (quadrature) μ={ref.mu:.6f} α1={ref.alpha1:.6f} α2={ref.alpha2:.6f}")
print(f"printed closed forms            μ={printed.mu:.6f} α1={printed.alpha1:.6f} "
      f"α2={printed.alpha2:.6f}")

# %% [markdown]
# ## 1. μ under layer refinement
# One column of cells (the flow is x, y-uniform), $n_z$ layers of P2 elements.

# %%
mu = mu_convergence((4, 8, 16) if SHORT else (4, 8, 16, 32, 64))
fig, ax = plt.subplots(figsize=(4.5, 3.2))
ax.loglog(mu["nz"], np.abs(mu["error"]), "o-", label="|μ_full − μ_thin|")
nz = np.array(mu["nz"], float)
ax.loglog(nz, abs(mu["error"][0]) * (nz / nz[0]) ** -3, "k--", lw=0.8, label="slope −3")
ax.set_xlabel("layers $n_z$")
ax.set_ylabel("error (G/η)")
ax.legend()
fig.tight_layout()
plt.show()
print("observed rates:", [round(r, 2) for r in mu["rate"]])

# %% [markdown]
# ## 2. α2 and α1, both closures
# Each is measured at several $k$ and extrapolated to $k \to 0$ with an even
# polynomial. Under `traction_free` the surface stress $(1-\rho)\alpha_y \partial_y h$
# adds $J_y = A \alpha_y h^2 \partial_y h / 2\eta$: $\alpha_1$ becomes $\alpha_1 - 1/2 < 0$,
# and the stabilizing $-\alpha_1 h_0^2 A_0$ term of the paper's $B$ turns destabilizing.

# %%
ks = (0.2, 0.1) if SHORT else (0.2, 0.1, 0.05)
meshes = ((2, 8), (4, 16)) if SHORT else ((4, 16), (8, 32))
alpha = alpha_table(ks, meshes)
fig, ax = plt.subplots(figsize=(5, 3.4))
finest = list(alpha["alpha2"]["by_mesh"])[-1]
for name, marker in (("alpha2", "o"), ("alpha1/paper", "s"), ("alpha1/traction_free", "^")):
    row = alpha[name]["by_mesh"][finest]
    ax.plot(np.square(ks), row["by_k"], marker + "-", label=f"{name} ({finest})")
    ax.plot([0], [alpha["expected"][name]], marker, mfc="none", color="k", ms=9)
ax.set_xlabel("$k^2$ (units $h^{-2}$)")
ax.set_ylabel("coefficient (α_y/η)")
ax.legend(fontsize=7)
fig.tight_layout()
plt.show()
for name in ("alpha2", "alpha1/paper", "alpha1/traction_free"):
    a = alpha[name]
    print(f"{name:22s} k→0: {a['value']:+.5f}  expected {alpha['expected'][name]:+.5f}  "
          f"deviation {a['deviation']:+.1e}  mesh error {a['mesh_error']:.1e}")

# %% [markdown]
# ## 3. The flat-layer column: ansatz misfit and amplitude
# On the lower branch $A \to 0$ as $h \to h_c^-$ ($\Lambda \to 0$); there the misfit
# and the flux ratio deviation vanish linearly in $A$.  On the upper branch, $A = O(1)$
# and the ansatz is off by several percent.

# %%
cols = column_sweep((1.5,), (1.2, 2.0), (0.95, 0.99), n=32) if SHORT else column_sweep()
rows = [r for r in cols["rows"] if "error" not in r]
fig, axes = plt.subplots(1, 2, figsize=(8.5, 3.3))
for branch, marker in (("upper", "o"), ("lower", "s")):
    sel = [r for r in rows if r["branch"] == branch]
    axes[0].loglog([r["A_full"] for r in sel], [r["ansatz_misfit"] for r in sel], marker,
                   label=f"{branch} branch")
    sel = [r for r in sel if r["A_reduced"] is not None]
    axes[1].plot([r["A_reduced"] for r in sel], [r["A_full"] for r in sel], marker,
                 label=f"{branch} branch")
axes[0].set_xlabel("A (full model)")
axes[0].set_ylabel("relative L2 misfit of the ansatz")
axes[0].legend()
lim = max(r["A_full"] for r in rows) * 1.05
axes[1].plot([0, lim], [0, lim], "k--", lw=0.8)
axes[1].set_xlabel("A0 reduced cubic")
axes[1].set_ylabel("A0 full column")
axes[1].legend()
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 4. Against the recorded benchmark
# `benchmarks/fullmodel_coefficients.py` records the same tables (its full mode: μ up to
# $n_z = 32$, α on meshes (4, 16) and (8, 32)) in `benchmarks/results/`.  The long-wave
# values measured here should agree with it to within the mesh error.

# %%
root = pathlib.Path(fullmodel.__file__).resolve().parents[1]
recorded_path = root / "benchmarks" / "results" / "fullmodel_coefficients.json"
if not recorded_path.exists():
    print(f"no {recorded_path}: run `python benchmarks/fullmodel_coefficients.py` first")
else:
    recorded = json.loads(recorded_path.read_text())
    print(f"recorded ({recorded['mode']} mode, {recorded['ranks']} rank(s)) against this run:")
    print(f"{'μ':22s} {recorded['mu']['value'][-1]:+.6f} (nz = {recorded['mu']['nz'][-1]})"
          f"  here {mu['value'][-1]:+.6f} (nz = {mu['nz'][-1]})")
    for name in ("alpha2", "alpha1/paper", "alpha1/traction_free"):
        r = recorded["alpha"][name]
        print(f"{name:22s} {r['value']:+.6f} ± {r['mesh_error']:.1e}  "
              f"here {alpha[name]['value']:+.6f} ± {alpha[name]['mesh_error']:.1e}")
