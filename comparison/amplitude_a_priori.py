"""The thin-layer amplitude equation evaluated on the full model's own states (#12, item 3).

The reduced model slaves A to h through (paper eq. 14, ``thinlayer.equations``)::

    ∂t A = R + D + S,   R = Λ A + q(δ) A² − c3 A³,  D = ∇²A,  S = −μ̄ h² A ∂x A,
    Λ = δ − 1 − c_lin/h²,  q = c_quad (2 − δ),  δ = δ0 − β ∂x h.

Given a full-model run's h(x, y, t) and A(x, y, t) (the projection of 1 − ρ on
sin(πz/2h), column by column: ``fullmodel.surface``), :func:`amplitude_a_priori` asks
two questions, binned by the local |δh|/h0 as the flux test is:

* **Is A the local equilibrium, and whose?**  A against the reduced model's local
  root A_eq(h, δ) (the upper root of Λ + qA − c3A² = 0, zero where there is none) and
  against the exact flat column's amplitude A_col(h, δ) (``fullmodel.column``: the same
  3D equations in one column, tabulated on the window's range of h and δ).
* **Is eq. 14's tendency the measured one?**  ∂t A from the snapshots (second-order
  differences in t) against R + D + S evaluated with centred differences, and the size
  of each term.

Derivatives: ∂x by second-order differences (one-sided at the ends), ∂y periodic
centred differences or one-sided at walls.  Only x between two cells from the inlet and
the far station (0.9 Lx) is used.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import RegularGridInterpolator

from fullmodel.column import ColumnError, solve_column
from thinlayer.equations import amplitude_reaction, amplitude_self_advection

from .saturation import FAR_STATION, PatternRecord, thin_layer_of, transverse_derivative, window

DELTA_TAIL = 0.005  # the fraction of δ on each side left out of the column table


def thin_local_amplitude(h, delta, c) -> np.ndarray:
    """The upper root of Λ + q A − c3 A² = 0 (eq. 14's local equilibrium), 0 without one."""
    lam = delta - 1.0 - c.linear / (h * h)
    q = c.quadratic * (2.0 - delta)
    disc = q * q + 4.0 * c.cubic * lam
    root = (q + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * c.cubic)
    return np.where((disc >= 0.0) & (root > 0.0), root, 0.0)


def column_amplitude_table(h_values, delta_values, *, G: float, eta: float, n: int = 48):
    """A_col(h, δ) of exact flat columns on a grid (0 where only the solid column exists);
    returns an interpolator of (h, δ)."""
    h_values, delta_values = np.asarray(h_values, float), np.asarray(delta_values, float)
    table = np.zeros((h_values.size, delta_values.size))
    for j, delta in enumerate(delta_values):
        guess = None
        for i in range(h_values.size - 1, -1, -1):  # thick to thin: continue the branch
            try:
                state = solve_column(float(h_values[i]), float(delta), G=G, eta=eta, n=n,
                                     A_guess=guess)
            except ColumnError:
                break  # below the fold only the solid column remains
            table[i, j] = guess = state.A
    return RegularGridInterpolator((h_values, delta_values), table, bounds_error=True)


def _grid(lo: float, hi: float, n: int) -> np.ndarray:
    """n points from lo to hi, or two around lo when the range is empty (an interpolator
    needs ascending points)."""
    return np.linspace(lo, hi, n) if hi > lo else lo + np.array([-1e-9, 1e-9])


def _binned(dh, fields: dict, bins: int) -> list[dict]:
    edges = np.quantile(dh, np.linspace(0, 1, bins + 1))
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (dh >= lo) & (dh <= hi)
        rows.append({"dh_over_h0": [float(lo), float(hi)], "points": int(sel.sum())}
                    | {name: float(f(sel)) for name, f in fields.items()})
    return rows


def amplitude_a_priori(rec: PatternRecord, t_from=None, bins: int = 6,
                       table_points: tuple[int, int] = (24, 5), column_cells: int = 48) -> dict:
    """Eq. 14 on the full model's states: A against both local equilibria, and the
    measured ∂t A against eq. 14's tendency, term by term (see the module docstring)."""
    p = rec.params
    thin, c = thin_layer_of(rec)
    idx = window(rec, t_from)
    if idx.size < 3:
        raise ValueError("the tendency test needs at least 3 snapshots in the window")
    t = rec.t[idx]
    h, A = rec.h[idx], rec.A[idx]
    dx, dy = float(rec.x[1] - rec.x[0]), float(rec.y[1] - rec.y[0])

    def d2dy(f):
        if rec.periodic:
            return (np.roll(f, -1, axis=1) - 2 * f + np.roll(f, 1, axis=1)) / dy**2
        return transverse_derivative(rec, transverse_derivative(rec, f))

    hx = np.gradient(h, dx, axis=2, edge_order=2)
    Ax = np.gradient(A, dx, axis=2, edge_order=2)
    Axx = np.gradient(Ax, dx, axis=2, edge_order=2)
    delta = float(p["physics.delta0"]) - float(p["physics.beta"]) * hx
    terms = {"reaction": amplitude_reaction(A, h, hx, thin, c), "diffusion": Axx + d2dy(A),
             "self_advection": amplitude_self_advection(A, h, Ax, c)}
    tendency = sum(terms.values())
    measured = np.gradient(A, t, axis=0, edge_order=2)

    keep = (rec.x >= rec.x[0] + 2 * dx) & (rec.x <= FAR_STATION * rec.Lx)
    sl = (slice(None), slice(None), keep)
    h, A, delta = h[sl], A[sl], delta[sl]
    tendency, measured = tendency[sl], measured[sl]
    terms = {k: v[sl] for k, v in terms.items()}
    A_thin = thin_local_amplitude(h, delta, c)
    # The steepest fronts (∂x h of a crest's nose) give δ beyond the columns' [0, 2):
    # the table spans the central 99 % of δ, and δ outside is clipped (and counted).
    n_h, n_d = table_points
    h_grid = _grid(h.min(), h.max(), n_h)
    d_lo, d_hi = np.quantile(delta, [DELTA_TAIL, 1 - DELTA_TAIL])
    d_grid = _grid(max(d_lo, 0.0), min(d_hi, 1.99), n_d)
    col = column_amplitude_table(h_grid, d_grid, G=float(p["physics.G"]),
                                 eta=float(p["physics.eta"]), n=column_cells)
    delta_in = np.clip(delta, d_grid[0], d_grid[-1])
    A_col = col(np.stack([h.ravel(), delta_in.ravel()], axis=1)).reshape(h.shape)

    A0 = rec.A0
    dh = np.abs(h - rec.h[idx][sl].mean(axis=1, keepdims=True)) / rec.h0
    tend_scale = float(np.sqrt((tendency**2).mean())) or 1.0

    def rms(f):
        return lambda sel: np.sqrt((f[sel] ** 2).mean())

    rows = _binned(dh, {
        "A_minus_thin_equilibrium_rms_over_A0": rms((A - A_thin) / A0),
        "A_minus_column_equilibrium_rms_over_A0": rms((A - A_col) / A0),
        "measured_dA_dt_rms": rms(measured),
        "eq14_tendency_rms": rms(tendency),
        "tendency_error_rms_over_rms_tendency": lambda sel: np.sqrt(
            ((measured - tendency)[sel] ** 2).mean() / (tendency[sel] ** 2).mean()),
        **{f"{k}_rms": rms(v) for k, v in terms.items()},
    }, bins)
    return {
        "A_minus_thin_equilibrium_rms_over_A0": float(np.sqrt(((A - A_thin) ** 2).mean()) / A0),
        "A_minus_column_equilibrium_rms_over_A0": float(np.sqrt(((A - A_col) ** 2).mean())
                                                        / A0),
        "corr_A_column_equilibrium": float(np.corrcoef(A.ravel(), A_col.ravel())[0, 1]),
        "measured_dA_dt_rms": float(np.sqrt((measured**2).mean())),
        "eq14_tendency_rms": tend_scale,
        "tendency_error_rms_over_rms_tendency": float(
            np.sqrt(((measured - tendency) ** 2).mean()) / tend_scale),
        "term_rms": {k: float(np.sqrt((v**2).mean())) for k, v in terms.items()},
        # The uniform states differ: eq. 14's root at (h0, δ0) against the full column's A0.
        "uniform_state": {"A0_full": A0, "A0_eq14": float(thin_local_amplitude(
            np.array(rec.h0), np.array(float(p["physics.delta0"])), c))},
        "solid_fraction": {"full_A_below_1pc_A0": float((A < 0.01 * A0).mean()),
                           "thin_equilibrium_zero": float((A_thin == 0).mean()),
                           "column_equilibrium_zero": float((A_col == 0).mean())},
        "table": {"h": h_grid, "delta": d_grid, "column_cells": column_cells,
                  "delta_clipped_fraction": float((delta_in != delta).mean())},
        "window": [float(t[0]), float(t[-1])], "snapshots": int(t.size),
        "by_amplitude": rows,
    }
