r"""Transverse growth rate of a small mode cos(ky y) of an x-uniform layer: full model
against the reduced (thin-layer) dispersion relation, under both surface closures.

Set-up: G = 0 (no downhill flow: an x-uniform layer then has no x-flux to begin with,
and the kx = 0 thin-layer problem does not involve μ), closed smooth ends and side
walls, one cell in x, the chute half a wavelength wide (Ly = π/ky), the layer the
full model's column state of thickness h0 with the surface perturbed to
h = h0 (1 + a cos(ky y)).  The run lasts ``t_end``; after the fast relaxation of the
amplitude (rate σ) the mode evolves as exp(λ t): λ is the slope of ln|ĥ(t)| fitted
over the second half, ĥ = ∫ (h - h̄) cos(ky y) dA / ∫ cos² dA.

Reduced: the largest eigenvalue of the kx = 0 linear matrix (``thinlayer.stability``)
at the same h0 and δ0, with A0 the reduced cubic's upper root and, second, with the
full column's A0.  Under ``traction_free`` the full model's α1 is the paper's minus
αy/(2η) (measured in ``benchmarks/fullmodel_coefficients.py``: -0.3684 against
-0.36875 αy/η), so the reduced rate is given with that α1 too.

    python benchmarks/fullmodel_growth.py --ky 0.1 0.2 0.3 --json out.json
    mpirun -n 2 python benchmarks/fullmodel_growth.py ...

``--spatial``: the downstream growth of a steady inlet mode cos(k0 y) in a chute
(``comparison.growth.spatial_growth``), against the reduced spatial growth rate -Im kx*
and the reduced solver on the same chute.  The point must be longitudinally stable:
with β = 0 the reduced model has C > 0 (and growth at finite kx) on the whole stable
branch (at δ0 = 1.7, h0 = 1.9, G = 1 the waves grew to 0.25 h0 … 1.4 h0 by t = 50);
β = 3.14 and G = 0.2 (μ = 0.0241) give C < 0 above J_C.  Results
(``benchmarks/results/fullmodel_growth_spatial.json``, δ0 = 1.5, αy = 0.5, J0 = 0.2068,
h0 = 2.33, k0 = 0.215 (k0 h0 = 0.5), Lx = 80, ε = 2e-4, t = 300, 2 ranks):

| mesh (nx × ny × nz) | κ, fit over x/Lx in [0.4, 0.9] | two-exponential fit κ1, κ2 | wall |
|---|---|---|---|
| 80 × 8 × 4 | 0.0494 | 0.0540, -0.0052 | 1021 s |
| 40 × 8 × 4 | 0.0504 | 0.0573, +0.0087 | 494 s |

Reduced: κ = 0.0600 (0.0610 at the full model's h0, A0); the reduced solver on the same
chute measures 0.06005 with a constant local rate from x ≈ 5 on.  The full model's local
rate rises from 0.02 (x = 10) to 0.053 (x = 70): its inlet (flux and 1 - ρ modulated)
also excites a second, nearly neutral spatial mode that the reduced A-forcing does not.
The stationary response is 15-18 % below the reduced rate at k0 h0 = 0.5, the size of
the O((k h0)²) corrections of the transverse rates.

Not yet measured: κ as k0 → 0.  At k0 = 0.129 (Lx = 100, 50 × 6 × 4) the grid's imprint
(mode m = ny/2 = 3, k = 0.39, in the band) grew in time everywhere and reached 0.25 h0
at t = 346 before the inflow swept it out; choose ny with π ny/(2 Ly) outside the band.

Writes a JSON object (stdout, or --json FILE): parameters, and per closure and ky the
measured λ, the fit's residual, the reduced λ's, steps and seconds.
"""

from __future__ import annotations

import argparse
import json
import sys

from mpi4py import MPI

from common.cli import add_output_option
from comparison.growth import reduced_transverse_growth, spatial_growth, transverse_growth


def run(kys, closures, *, h0, delta0, alpha_y, nz, ny, amplitude, t_end, dt_max,
        comm=MPI.COMM_WORLD) -> dict:
    from common.ansatz import amplitude_roots

    A_thin = max(amplitude_roots(h0, delta0))
    out = {"parameters": {"h0": h0, "delta0": delta0, "alpha_y": alpha_y, "eta": 1.0,
                          "G": 0.0, "nz": nz, "ny_per_half_wavelength": ny,
                          "amplitude": amplitude, "t_end": t_end, "dt_max": dt_max,
                          "ranks": comm.size},
           "A0_thin_layer": A_thin, "results": {}}
    for closure in closures:
        rows = []
        for ky in kys:
            full = transverse_growth(ky, closure, h0=h0, delta0=delta0, alpha_y=alpha_y,
                                     nz=nz, ny=ny, amplitude=amplitude, t_end=t_end,
                                     dt_max=dt_max, comm=comm)
            shift = -0.5 if closure == "traction_free" else 0.0
            row = {"ky": ky, "ky_h0": ky * h0, **full,
                   "reduced": reduced_transverse_growth(ky, h0=h0, A0=A_thin, delta0=delta0,
                                                        alpha_y=alpha_y, alpha1_shift=shift),
                   "reduced_at_full_A0": reduced_transverse_growth(
                       ky, h0=h0, A0=full["column_A"], delta0=delta0, alpha_y=alpha_y,
                       alpha1_shift=shift),
                   "reduced_paper_alpha1": reduced_transverse_growth(
                       ky, h0=h0, A0=A_thin, delta0=delta0, alpha_y=alpha_y)}
            rows.append(row)
            if comm.rank == 0:
                print(f"{closure} ky={ky:g}: full {row['lambda']:.5g} "
                      f"(±{row['lambda_change']:.1g}),"
                      f" reduced {row['reduced']:.5g}, at full A0 {row['reduced_at_full_A0']:.5g}"
                      f" [{row['steps']} steps, {row['seconds']:.1f} s]", file=sys.stderr)
        out["results"][closure] = rows
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ky", type=float, nargs="+", default=[0.1, 0.2, 0.3])
    ap.add_argument("--closures", nargs="+", default=["paper", "traction_free"],
                    choices=["paper", "traction_free"])
    ap.add_argument("--h0", type=float, default=3.0)
    ap.add_argument("--delta0", type=float, default=1.5)
    ap.add_argument("--alpha-y", type=float, default=0.5)
    ap.add_argument("--nz", type=int, default=6)
    ap.add_argument("--ny", type=int, default=12)
    ap.add_argument("--amplitude", type=float, default=1e-3)
    ap.add_argument("--t-end", type=float, default=60.0)
    ap.add_argument("--dt-max", type=float, default=2.0)
    ap.add_argument("--json", help="write the JSON here (default: stdout)")
    ap.add_argument("--spatial", action="store_true",
                    help="instead: the spatial growth rate of a steady inlet mode in a chute")
    ap.add_argument("--Lx", type=float, default=40.0)
    ap.add_argument("--nx", type=int, default=20)
    ap.add_argument("--eps", type=float, default=1e-3)
    ap.add_argument("--G", type=float, default=1.0, help="downhill gravity (--spatial)")
    ap.add_argument("--beta", type=float, default=0.0, help="slope coupling β (--spatial)")
    add_output_option(ap, "folder of the chute runs' output (--spatial)", old=("--outdir",),
                      default="growth-spatial")
    ap.add_argument("--fit", type=float, nargs=2, default=(0.4, 0.9),
                    help="x/Lx window of the spatial fit (--spatial)")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    if args.spatial:
        rows = [spatial_growth(k, c, h0=args.h0, delta0=args.delta0, alpha_y=args.alpha_y,
                        Lx=args.Lx, nx=args.nx, nz=args.nz, ny=args.ny, eps=args.eps,
                        t_end=args.t_end, fit=tuple(args.fit), G=args.G, beta=args.beta,
                        directory=args.output,
                        comm=comm)
                for c in args.closures for k in args.ky]
        _emit({"spatial": rows}, args.json, comm)
        return 0
    result = run(args.ky, args.closures, h0=args.h0, delta0=args.delta0,
                 alpha_y=args.alpha_y, nz=args.nz, ny=args.ny, amplitude=args.amplitude,
                 t_end=args.t_end, dt_max=args.dt_max, comm=comm)
    _emit(result, args.json, comm)
    return 0


def _emit(result, path, comm):
    """Rank 0 writes the JSON to ``path`` (or stdout)."""
    if comm.rank != 0:
        return
    text = json.dumps(result, indent=1)
    if path:
        with open(path, "w") as fh:
            fh.write(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    sys.exit(main())
