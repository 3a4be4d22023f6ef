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
# # The thin-layer model of Aranson & Tsimring: coefficients, stability, pattern run
#
# **Shows:** the reduced model's coefficients (quadrature against the printed closed forms),
# its phase diagram in the δ0–J0 plane, the transverse dispersion relation against growth
# rates measured with the 2D solver, the downstream (spatial) growth rate, a pattern run on
# the default chute, and a periodic box where the transverse instability does not saturate.
#
# **Time:** about 1 minute in full mode, about 25 s in short mode (`CHUTEFLOW_SHORT=1`, the
# tests' mode), on one core.
#
# **Reads:** nothing: it computes everything (the reduced model only; no dolfinx).  Figures
# of the pattern run are written to a temporary folder (printed) and shown here.
#
# **Run:** open it with `bash .ci/lab`; execute every notebook into `results/notebooks/`
# with `bash .ci/notebooks` (`--short` for the short mode).
#
# The reduced model (paper eqs. 12, 14-16):
#
# $$\partial_t A = \Lambda A + \nabla^2 A + \tfrac{8(2-\delta)}{3\pi} A^2 - \tfrac34 A^3
#   - \bar\mu h^2 A\,\partial_x A,\qquad \Lambda = \delta - 1 - \frac{\pi^2}{4h^2},\quad
#   \delta = \delta_0 - \beta\,\partial_x h,$$
# $$\partial_t h = -\partial_x(\mu h^3 A)
#   - \partial_y\!\left(-\alpha_1 h^2 A\,\partial_y h + \alpha_2 h^3 \partial_y A\right).$$

# %%
import os
import pathlib
import tempfile

import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

from thinlayer import coefficients, phase, runcase, stability
from thinlayer.params import ThinLayerParams
from thinlayer.solver2d import ChuteSolver, Domain
from thinlayer.steady import stable_uniform_state

SHORT = os.environ.get("CHUTEFLOW_SHORT") == "1"
OUT = pathlib.Path(tempfile.mkdtemp(prefix="thinlayer-notebook-"))
print("short mode:", SHORT, "; run folders in", OUT)

# %% [markdown]
# ## 1. Coefficients: each one a definite integral of the ansatz ρ = 1 - A sin(πz/2h)
# Quadrature of the defining integrals against the printed closed forms.

# %%
table = coefficients.comparison()
print(f"{'coefficient':18s} {'quadrature':>18s} {'closed form':>18s} {'|diff|':>9s}")
for name, row in table.items():
    print(f"{name:18s} {row['quadrature']:18.14f} {row['closed_form']:18.14f} "
          f"{row['abs_diff']:9.1e}")
assert max(row["abs_diff"] for row in table.values()) < 1e-10

# %% [markdown]
# ## 2. Phase diagram in the δ0-J0 plane
# The transverse instability lives between the fold of the uniform states (existence) and
# B = 0.  The paper's caption point (δ0 = 1.5, J0 = 1.75, star) lies above the band.

# %%
paper = ThinLayerParams()  # the caption: δ0 = 1.5, μ = 0.025, β = 3.14, J0 = 1.75, αy = 0.04
n = 9 if SHORT else 31
diagram = phase.phase_diagram(paper, n_delta=n, n_J=n)
fig, ax = plt.subplots(figsize=(6, 4.5))
phase.draw(fig, ax, diagram)
ax.plot([paper.delta0], [paper.J0], "k*", ms=10, label="paper's Fig. 3 caption")
ax.plot([phase.RECOMMENDED["delta0"]], [phase.RECOMMENDED["J0"]], "wo", mec="k",
        label="recommended pattern run")
ax.legend(loc="lower left", fontsize=8)
plt.show()
b = phase.boundaries(paper, 1.5)
print(f"δ0 = 1.5: band {b['J_fold']:.4g} < J0 < {b['J_B']:.4g}; caption J0 = {paper.J0}")
caption_state = stable_uniform_state(paper)
print("caption point: h0 =", round(caption_state.h0, 4), "(paper: 4.45), B =",
      round(stability.longwave(paper, caption_state.h0, caption_state.A0)["B"], 4),
      "(< 0: transversely stable)")

# %% [markdown]
# ## 3. Dispersion relation against the solver
# Periodic box, x-uniform layer, one transverse mode seeded: the measured growth rate of
# the solver (SBDF2, Fourier in y) against Re λ(kx = 0, ky) from `stability.growth_rates`.

# %%
band = ThinLayerParams(**phase.RECOMMENDED)
state = stable_uniform_state(band)
edge = stability.ky_band(band, state)
ky_all = np.linspace(0.0, 1.5 * edge, 200)
theory = stability.growth_rates(band, state, 0.0, ky_all)[:, 0].real
ky_meas = np.linspace(0.15, 1.35, 4 if SHORT else 10) * edge
T = 150.0 if SHORT else 400.0
measured = []
for ky in ky_meas:
    s = ChuteSolver(band, Domain(Lx=8, Ly=2 * np.pi / ky, nx=4, ny=8, x_boundary="periodic"),
                    dt=0.5, state=state)
    _, Y = np.meshgrid(s.grid.x, s.grid.y, indexing="ij")
    s.set_fields(np.full(s.A.shape, s.A0), s.h0 + 1e-7 * np.cos(ky * Y))
    amp = []
    s.advance(T, callback=lambda sv, amp=amp: amp.append((sv.t, abs(sv.grid.rfft(sv.h)[0, 1]))),
              every=10.0)
    t, a = np.array(amp).T
    measured.append(np.polyfit(t[t >= 60], np.log(a[t >= 60]), 1)[0])
measured = np.array(measured)
expected = stability.growth_rates(band, state, 0.0, ky_meas)[:, 0].real
print("max |measured - theory| =", float(np.max(np.abs(measured - expected))))
assert np.max(np.abs(measured - expected)) < 1e-4
fig, ax = plt.subplots(figsize=(6, 3.5), constrained_layout=True)
ax.plot(ky_all, theory, label="growth_rates (analytic 2x2)")
ax.plot(ky_meas, measured, "o", label="solver2d, measured")
ax.axhline(0, color="k", lw=0.5)
ax.set_xlabel("ky")
ax.set_ylabel("Re λ at kx = 0")
ax.set_title(f"J0 = {band.J0}, δ0 = {band.delta0}")
ax.legend()
plt.show()

# %% [markdown]
# Downstream (convective) amplification: the spatial growth rate -Im kx* of the response
# to a stationary forcing cos(k0 y) at the inlet.

# %%
k0 = np.linspace(0.05, 0.98, 12) * edge
sg = stability.spatial_growth(band, state, k0)
print("max spatial growth rate", float(sg.max()), "at k0 =", float(k0[np.argmax(sg)]))

# %% [markdown]
# ## 4. The pattern run
# `thinlayer/cases/default.toml` (a 300 x 40 chute in the band; `--short` version in short
# mode).  The full paper-size runs are `paper_fig3.toml` (the caption, which stays uniform)
# and `stripes.toml` (inside the band).

# %%
case = runcase.load_case(pathlib.Path(runcase.__file__).parent / "cases" / "default.toml")
if SHORT:  # half the chute, 16 modes across, long enough for the noise to cross it
    d = case.to_dict()
    d["domain"].update(Lx=150.0, nx=150, Ly=20.0, ny=16)
    d["time"].update(t_end=450.0)
    case = runcase.ThinLayerCase.from_dict(d)
summary = runcase.run(case, OUT / "default")
far = summary["far_end"]
print("completed:", summary["completed"], "t =", summary["t_reached"])
print("rms of h - <h>_y at the far end:", far["rms_h_far_end"])
print("crest correlation corr(h, A) at the far end:", far["crest_correlation_h_A_far_end"])
print("mass defect (relative):",
      summary["mass"]["defect_vs_boundary_fluxes"] / summary["mass"]["initial"])
for name in ("snapshot_h.png", "profiles_far_end.png", "amplitude_x.png"):
    display(Image(filename=str(OUT / "default" / name)))  # the run's own figures

# %% [markdown]
# ## 5. Does the transverse instability saturate?
# An x-uniform layer in a periodic box (no downhill divergence), seeded with small noise
# across, at a point inside the band.  The modulation does not saturate: the crests keep
# thickening, the troughs freeze (A → 0) and drain; once h is small there, Λ ∝ -1/h² is
# too stiff for the explicitly treated reaction at this dt and the solver stops (with
# dt = 0.1 the drain goes on smoothly further, h_min ≈ 0.45 and h_max ≈ 4 h0 at
# J0 = 0.4, before the same happens).  The paper's saturated, non-stationary stripes
# (its Figs. 3-4) are therefore not what eqs. 14-16 as printed give at these parameters;
# on the chute (`stripes.toml`) the stripes stay in the linear regime up to x = 2000.

# %%
box_p = ThinLayerParams(**{**phase.RECOMMENDED, "J0": 0.3})
box_state = stable_uniform_state(box_p)
Ly = 4 * 2 * np.pi / stability.ky_max(box_p, box_state)
box = ChuteSolver(box_p, Domain(Lx=8, Ly=Ly, nx=4, ny=64, x_boundary="periodic"), dt=0.5,
                  state=box_state)
rng = np.random.default_rng(0)
box.set_fields(np.full(box.A.shape, box.A0),
               box.h0 * (1 + 1e-3 * rng.standard_normal(64))[None, :] * np.ones((4, 1)))
history = []
try:
    box.advance(3000.0, callback=lambda s: history.append(
        (s.t, s.h.min(), s.h.max(), s.A.min())), every=100.0, check_every=10)
except RuntimeError as exc:
    print("stopped:", exc)
for t, hmin, hmax, Amin in history:
    print(f"t = {t:6.0f}: h in [{hmin:.3f}, {hmax:.3f}], min A = {Amin:.2e}")
assert history[-1][2] > 1.5 * box.h0  # the crests have grown far beyond h0
t, hmin, hmax, Amin = np.array(history).T
fig, ax = plt.subplots(figsize=(6, 3.2), constrained_layout=True)
ax.plot(t, hmax / box.h0, "k-o", ms=3, label="max h / h0 (crests)")
ax.plot(t, hmin / box.h0, "k--s", ms=3, label="min h / h0 (troughs)")
ax.axhline(1, color="0.6", lw=0.5)
ax.set_xlabel("t")
ax.set_ylabel("h / h0")
ax.set_title(f"periodic box, J0 = {box_p.J0}: no saturation")
ax.legend()
plt.show()
