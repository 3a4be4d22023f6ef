"""The full model as the judge of the thin-layer one: the tables of the validation.

Shared by ``benchmarks/fullmodel_coefficients.py`` (JSON + Markdown) and the
notebook ``notebooks/fullmodel_coefficients.py`` (plots):

- ``mu_convergence``: ⟨Jx⟩/(h³A) of the exact ansatz against μ under layer
  refinement, with observed rates;
- ``alpha_table``: α2 and α1 (both closures) by wavenumber and mesh, their
  long-wave limits and what each α1 does to the sign of the paper's B;
- ``column_sweep``: the self-consistent flat-layer column across δ and h —
  A against the reduced cubic, the ansatz misfit and Jx/(h³A) against A,
  down to A → 0 on the lower branch.
"""

from __future__ import annotations

import math

import numpy as np
from mpi4py import MPI

from common.ansatz import TRACTION_FREE_ALPHA1_SHIFT, amplitude_roots, ansatz_integrals
from fullmodel.coefficients import long_wave_limit, measure_alpha1, measure_alpha2, measure_mu
from fullmodel.column import ColumnError, solve_column
from fullmodel.params import CLOSURES


def observed_rates(sizes, errors) -> list[float]:
    """log(E[i]/E[i+1]) / log(n[i+1]/n[i]) for refinement numbers n."""
    e, n = np.abs(np.asarray(errors, float)), np.asarray(sizes, float)
    return [float(r) for r in np.log(e[:-1] / e[1:]) / np.log(n[1:] / n[:-1])]


def mu_convergence(nzs=(4, 8, 16, 32), comm=MPI.COMM_WORLD) -> dict:
    ref = ansatz_integrals().mu
    rows = [measure_mu(nz, nx=1, ny=1, comm=comm) for nz in nzs]
    errors = [m.value - ref for m in rows]
    return {"thin_layer": ref, "nz": list(nzs), "value": [m.value for m in rows],
            "error": errors, "rate": observed_rates(nzs, errors),
            "dofs": [m.dofs for m in rows]}


def alpha_table(ks=(0.2, 0.1, 0.05), meshes=((4, 16), (8, 32)), comm=MPI.COMM_WORLD) -> dict:
    """α2 (paper closure; flat surface: both closures agree) and α1 per closure."""
    ref = ansatz_integrals()
    expected = {"alpha2": ref.alpha2, "alpha1/paper": ref.alpha1,
                "alpha1/traction_free": ref.alpha1 + TRACTION_FREE_ALPHA1_SHIFT}
    out = {"k": list(ks), "meshes": [list(m) for m in meshes], "expected": expected,
           "expected_note": "alpha1/traction_free = alpha1 - 1/2: the surface stress "
                            "(1-rho) alpha_y dh/dy of the traction-free closure adds "
                            "Jy = A alpha_y h^2 dh/dy / (2 eta)"}
    for name, measure, closure in (("alpha2", measure_alpha2, "paper"),
                                   *((f"alpha1/{c}", measure_alpha1, c) for c in CLOSURES)):
        by_mesh = {}
        for nz, ny in meshes:
            values = [measure(k, nz, ny=ny, closure=closure, comm=comm).value for k in ks]
            limit, extrapolation_error = long_wave_limit(ks, values)
            by_mesh[f"nz={nz},ny={ny}"] = {"by_k": values, "long_wave_limit": limit,
                                           "extrapolation_error": extrapolation_error}
        limits = [v["long_wave_limit"] for v in by_mesh.values()]
        out[name] = {"by_mesh": by_mesh, "value": limits[-1],
                     "mesh_error": abs(limits[-1] - limits[-2]) if len(limits) > 1 else None,
                     "deviation": limits[-1] - expected[name]}
    return out


def column_sweep(deltas=(1.2, 1.5, 1.8), h_factors=(1.05, 1.2, 1.5, 2.0, 3.0),
                 lower_factors=(0.9, 0.95, 0.99, 0.998), n=64) -> dict:
    """Flat-layer columns: full A against the reduced cubic, misfit and flux against A.

    h is given as multiples of h_c = π / (2√(δ-1)), where ρ ≡ 1 loses stability
    (Λ = 0); the lower branch (A → 0 as h → h_c⁻) exists below h_c.
    """
    mu = ansatz_integrals().mu
    rows = []
    for delta in deltas:
        h_c = math.pi / (2 * math.sqrt(delta - 1))
        for branch, factors in (("upper", h_factors), ("lower", lower_factors)):
            for f in factors:
                h = f * h_c
                roots = [A for A in amplitude_roots(h, delta) if A > 0]
                try:
                    c = solve_column(h, delta, n=n, branch=branch)
                except ColumnError as exc:
                    rows.append({"delta": delta, "h": h, "h_over_hc": f, "branch": branch,
                                 "error": str(exc)})
                    continue
                reduced = (roots[-1] if branch == "upper" else roots[0]) if roots else None
                if branch == "lower" and len(roots) < 2:
                    reduced = None
                rows.append({"delta": delta, "h": h, "h_over_hc": f, "branch": branch,
                             "A_full": c.A, "A_reduced": reduced,
                             "A_relative_difference": (c.A - reduced) / c.A if reduced else None,
                             "ansatz_misfit": c.ansatz_misfit,
                             "ansatz_misfit_max": c.ansatz_misfit_max,
                             "Jx_over_h3A": c.Jx_over_h3A, "mu_thin_layer": mu,
                             "flux_ratio_deviation": c.Jx_over_h3A / mu - 1})
    return {"n": n, "rows": rows}
