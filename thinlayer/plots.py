"""Figures of a thin-layer run (PNG files): the paper's Figs. 3 and 4 and the downstream
growth of the transverse modulation.  Drawn on ``matplotlib.figure.Figure`` without pyplot,
so writing them neither selects a backend nor touches the caller's figures (a notebook's
inline ones)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure


def snapshot(x, y, h, path, title=""):
    """Grey-scale h(x, y), white = thick (paper Fig. 3); x downhill to the right."""
    fig = Figure(figsize=(10, 2.8), constrained_layout=True)
    ax = fig.subplots()
    im = ax.imshow(np.asarray(h).T, origin="lower", aspect="auto", cmap="gray",
                   extent=(x[0], x[-1], y[0], y[-1]), interpolation="nearest")
    ax.set_xlabel("x (downhill)")
    ax.set_ylabel("y")
    ax.set_title(title or "h(x, y)")
    fig.colorbar(im, ax=ax, label="h")
    fig.savefig(path, dpi=110)


def profiles(y, h, A, path, x_at):
    """h(y) and A(y) at one station (paper Fig. 4), with the crest correlation."""
    corr = crest_correlation(h, A)
    fig = Figure(figsize=(7, 3.2), constrained_layout=True)
    ax = fig.subplots()
    ax.plot(y, h, color="k", label="h")
    ax.set_xlabel("y")
    ax.set_ylabel("h")
    ax2 = ax.twinx()
    ax2.plot(y, A, color="tab:red", label="A")
    ax2.set_ylabel("A", color="tab:red")
    ax.set_title(f"profiles at x = {x_at:.4g}; corr(h, A) = {corr:.3f}")
    fig.savefig(path, dpi=110)


def amplitude(x, rms_h, path, expected_rate=None, x_ref=None):
    """rms over y of h - mean_y h against x (log scale), optionally with exp(rate x)."""
    fig = Figure(figsize=(7, 3.2), constrained_layout=True)
    ax = fig.subplots()
    ax.semilogy(x, np.maximum(rms_h, 1e-300), color="k", label="solver")
    if expected_rate is not None and x_ref is not None:
        i = int(np.argmin(np.abs(x - x_ref)))
        ax.semilogy(x, rms_h[i] * np.exp(expected_rate * (x - x[i])), "--", color="tab:blue",
                    label=f"linear theory, max spatial rate {expected_rate:.3g}")
        good = rms_h[np.isfinite(rms_h) & (rms_h > 0)]
        if good.size:  # a run that blew up has no finite profile to scale to
            ax.set_ylim(max(good.min() * 0.5, 1e-16), good.max() * 3)
    ax.set_xlabel("x")
    ax.set_ylabel("rms_y (h - <h>_y)")
    ax.legend()
    fig.savefig(path, dpi=110)


def crest_correlation(h, A) -> float:
    """Pearson correlation of h(y) and A(y) (1: crests of h on crests of A)."""
    dh, dA = np.asarray(h) - np.mean(h), np.asarray(A) - np.mean(A)
    denom = np.sqrt(np.sum(dh * dh) * np.sum(dA * dA))
    return float(np.sum(dh * dA) / denom) if denom > 0 else float("nan")
