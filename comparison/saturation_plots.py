"""Figures of the saturation study (``comparison.saturation``); matplotlib without pyplot."""

from __future__ import annotations

import pathlib

import numpy as np
from matplotlib.figure import Figure


def _title(rec) -> str:
    p = rec.params
    keys = ("physics.delta0", "inlet.J0", "physics.alpha_y", "physics.beta", "physics.Gn",
            "inlet.eps", "mesh.nx", "mesh.ny", "mesh.nz")
    return ", ".join(f"{k.split('.')[-1]}={p[k]}" for k in keys if k in p)


def _save(fig, out: pathlib.Path, name: str, tight: bool = True) -> pathlib.Path:
    if tight:
        fig.tight_layout()
    path = out / name
    fig.savefig(path, dpi=110)
    return path


def surface_maps(rec, out: pathlib.Path, panels: int = 4) -> pathlib.Path:
    picks = np.unique(np.linspace(0, rec.t.size - 1, panels).round().astype(int))
    fig = Figure(figsize=(8, 1.6 * len(picks) + 0.6))
    axes = np.atleast_1d(fig.subplots(len(picks), 1, sharex=True))
    vmin, vmax = rec.h[picks].min(), rec.h[picks].max()
    for ax, k in zip(axes, picks, strict=True):
        im = ax.pcolormesh(rec.x, rec.y, rec.h[k], cmap="gray", shading="gouraud",
                           vmin=vmin, vmax=vmax)
        ax.set_ylabel("y")
        ax.set_title(f"t = {rec.t[k]:.4g}", fontsize=8)
    axes[-1].set_xlabel("x (downhill)")
    fig.colorbar(im, ax=list(axes), label="h")
    fig.suptitle(f"{rec.model} model h(x, y) ({_title(rec)})", fontsize=8)
    return _save(fig, out, f"{rec.model}_h_maps.png", tight=False)


def space_time(rec, out: pathlib.Path) -> pathlib.Path:
    i = rec.station()
    dh = rec.h[:, :, i] - rec.h[:, :, i].mean(axis=1, keepdims=True)
    fig = Figure(figsize=(7, 3))
    ax = fig.subplots()
    lim = np.abs(dh).max() or 1.0
    im = ax.pcolormesh(rec.t, rec.y, dh.T, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="auto")
    fig.colorbar(im, ax=ax, label="h - <h>_y")
    ax.set_xlabel("t")
    ax.set_ylabel("y")
    ax.set_title(f"{rec.model} model, x = {rec.x[i]:.4g}: space-time diagram", fontsize=8)
    return _save(fig, out, f"{rec.model}_space_time.png")


def downstream(results: dict, out: pathlib.Path) -> pathlib.Path:
    fig = Figure(figsize=(6.5, 3.5))
    ax = fig.subplots()
    styles = {"full": "k", "thin": "r"}
    for model, res in results.items():
        d = res["downstream"]
        ax.semilogy(d["x"], d["rms_h_over_h0"], styles.get(model, "b") + "-",
                    label=f"{model}: rms δh/h0")
        ax.semilogy(d["x"], d["rms_A_over_A0"], styles.get(model, "b") + "--",
                    label=f"{model}: rms δA/A0")
        if d["onset_x"] is not None:
            ax.axvline(d["onset_x"], color=styles.get(model, "b"), lw=0.5)
    ax.set_xlabel("x")
    ax.set_ylim(bottom=1e-6)  # the inlet's column has no modulation (h held there)
    ax.legend(fontsize=7)
    ax.set_title("modulation against x (time mean over the analysis window)", fontsize=8)
    return _save(fig, out, "amplitude_x.png")


def far_station_in_time(records: dict, results: dict, out: pathlib.Path) -> pathlib.Path:
    """The far station's modulation and the chute's thinnest and thickest h against t."""
    fig = Figure(figsize=(9, 3.2))
    left, right = fig.subplots(1, 2)
    styles = {"full": "k", "thin": "r"}
    for model, rec in records.items():
        res = results.get(model, {})
        style = styles.get(model, "b")
        d = res.get("downstream", {})
        if "far_rms_h_over_h0_against_t" in d:  # one value per record
            left.plot(rec.t, d["far_rms_h_over_h0_against_t"], style + "-", label=model)
        mm = res.get("mass_and_mesh", {})
        if "h_min_over_h0_against_t" in mm:
            right.plot(rec.t, mm["h_min_over_h0_against_t"], style + "-", label=f"{model}: min h")
            right.plot(rec.t, mm["h_max_over_h0_against_t"], style + "--", label=f"{model}: max h")
    left.set_ylabel("far station: rms δh/h0")
    right.set_ylabel("h/h0")
    for ax in (left, right):
        ax.set_xlabel("t")
        ax.legend(fontsize=7)
    return _save(fig, out, "far_station_in_time.png")


def spectra(results: dict, out: pathlib.Path, h0: float) -> pathlib.Path:
    fig = Figure(figsize=(5.5, 3.2))
    ax = fig.subplots()
    for model, res in results.items():
        s = res.get("spectrum")
        if s is None:
            continue
        ax.semilogy(s["ky"][1:] * h0, s["power"][1:], "o-", ms=3, label=model)
    ax.set_xlabel("ky h0")
    ax.set_ylabel("power of δh at the far station")
    ax.legend(fontsize=7)
    return _save(fig, out, "far_end_spectra.png")


def section(flow: dict, out: pathlib.Path) -> pathlib.Path:
    fig = Figure(figsize=(7, 2.8))
    ax = fig.subplots()
    Y, Z = flow["y"], flow["z"]
    speed = np.hypot(flow["vy"], flow["vz"])
    im = ax.pcolormesh(Y, Z, flow["vx"], cmap="viridis", shading="gouraud")
    fig.colorbar(im, ax=ax, label="v_x")
    ax.quiver(Y, Z, flow["vy"], flow["vz"], color="w", scale=8 * speed.max() or 1.0)
    ax.set_xlabel("y")
    ax.set_ylabel("z")
    ax.set_title(f"secondary flow at x = {flow['x']:.4g}, t = {flow['t']:.4g}: "
                 f"corr(v_z mid, δh) = {flow['corr_vz_mid_h']}", fontsize=8)
    return _save(fig, out, "secondary_flow.png")


def draw_fluxes(fig, apriori: dict) -> None:
    """The a priori flux errors by local amplitude, into ``fig`` (also the notebook's)."""
    rows = apriori["by_amplitude"]
    mid = [0.5 * sum(r["dh_over_h0"]) for r in rows]
    ax = fig.subplots()
    ax.semilogx(mid, [r["Jx_rms_error_over_J0"] for r in rows], "ko-",
                label="Jx: rms error / J0")
    ax.semilogx(mid, [r["Jy_rms_error_over_rms_Jy"] for r in rows], "rs-",
                label="Jy: rms error / rms Jy")
    ax.set_xlabel("local |δh|/h0")
    ax.set_ylabel("thin-layer flux error")
    ax.legend(fontsize=7)
    ax.set_title("a priori test on the full model's states", fontsize=8)


def fluxes(apriori: dict, out: pathlib.Path) -> pathlib.Path:
    fig = Figure(figsize=(5.5, 3.2))
    draw_fluxes(fig, apriori)
    return _save(fig, out, "a_priori_fluxes.png")


def draw_amplitude_equation(fig, apriori: dict) -> None:
    """Eq. 14 on the full model's states, into ``fig`` (also the notebook's): A against
    its local equilibria, and the measured ∂t A against eq. 14's tendency."""
    rows = apriori["by_amplitude"]
    mid = [0.5 * sum(r["dh_over_h0"]) for r in rows]
    left, right = fig.subplots(1, 2)
    left.plot(mid, [r["A_minus_thin_equilibrium_rms_over_A0"] for r in rows], "rs-",
              label="eq. 14's local root")
    left.plot(mid, [r["A_minus_column_equilibrium_rms_over_A0"] for r in rows], "ko-",
              label="exact flat column")
    left.set_ylabel("rms(A − A_eq(h, δ)) / A0")
    left.set_title("is A the local equilibrium?", fontsize=8)
    for key, style, label in (("measured_dA_dt_rms", "ko-", "measured ∂t A"),
                              ("eq14_tendency_rms", "rs-", "eq. 14: R + D + S"),
                              ("reaction_rms", "b^--", "R (reaction)"),
                              ("diffusion_rms", "gv--", "D (∇²A)")):
        right.plot(mid, [r[key] for r in rows], style, label=label, ms=4)
    right.set_yscale("log")
    right.set_ylabel("rms")
    right.set_title("eq. 14's tendency on the full model's states", fontsize=8)
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_xlabel("local |δh|/h0")
        ax.legend(fontsize=7)


def amplitude_equation(apriori: dict, out: pathlib.Path) -> pathlib.Path:
    fig = Figure(figsize=(9, 3.2))
    draw_amplitude_equation(fig, apriori)
    return _save(fig, out, "a_priori_amplitude.png")


def plot_all(records: dict, results: dict, out) -> list[pathlib.Path]:
    out = pathlib.Path(out)
    paths = []
    for rec in records.values():
        paths += [surface_maps(rec, out), space_time(rec, out)]
    paths.append(downstream(results, out))
    paths.append(far_station_in_time(records, results, out))
    paths.append(spectra(results, out, records["full"].h0))
    flow = results["full"].get("secondary_flow", {})
    if "vy" in flow:
        paths.append(section(flow, out))
    if "a_priori_fluxes" in results["full"]:
        paths.append(fluxes(results["full"]["a_priori_fluxes"], out))
    if "a_priori_amplitude" in results["full"]:
        paths.append(amplitude_equation(results["full"]["a_priori_amplitude"], out))
    return paths


def thinning(record: dict, out: pathlib.Path) -> pathlib.Path:
    """A temporal record (``comparison.report.compute.temporal_record``): h_min/h0 against
    t, one panel per study (Gn, initial amplitude), one line per mesh, with the levels
    0.5 and 0.2 h0 and the floor."""
    studies = record["studies"]
    cols = min(4, len(studies))
    rows = -(-len(studies) // cols)
    fig = Figure(figsize=(3.4 * cols, 2.6 * rows))
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax, st in zip(axes, studies, strict=False):
        for run in st["runs"]:
            ax.plot(run["t"], run["h_min_over_h0"], lw=1,
                    label=f"ny {run['ny']}: {run['fate']} ({run['t_end']:.4g})")
        for level in (0.5, 0.2):
            ax.axhline(level, color="0.6", lw=0.5, ls="--")
        ax.axhline(record["floor_over_h0"], color="k", lw=0.6, ls=":")
        ax.set_ylim(0, 1.05)
        ax.set_title(f"Gn = {st['Gn']:g}, a = {st['amplitude']:g}, Ly = {st['Ly']:.4g}: "
                     f"λ = {st['box_rate']:.3g}", fontsize=8)
        ax.set_xlabel("t", fontsize=8)
        ax.set_ylabel("h_min / h0", fontsize=8)
        ax.legend(fontsize=6)
    for ax in axes[len(studies):]:
        ax.set_visible(False)
    fig.suptitle(f"{record['label']}: the thinnest point of x-uniform stripes grown in time",
                 fontsize=9)
    return _save(fig, out, f"temporal_{record['label']}.png")
