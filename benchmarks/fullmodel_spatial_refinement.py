r"""The 3D spatial growth rate of a forced inlet mode under refinement, against the exact
linear theory (``fullmodel.stability``).

The report's 3D measurement (k0 = 0.215, Lx = 80, 80 × 8 × 4, walls) gives κ = 0.0518
from one exponential and 0.0558 from two, against the exact 0.05826; the exact theory has
no nearly neutral downstream root (the next ones decay at 0.57 per unit x), so the 3D
profile's slowly rising local rate is not a mode of the continuous layer.  This script
runs ``fullmodel.growth.spatial_growth`` at k0 = 0.432 (k0 h0 = 1, κ ≈ 0.097, the other
downstream and upstream roots decaying at ≥ 0.72: a window x ∈ [8, 32] of a chute of
length 40 is clean) on a sequence of meshes, and records κ (one- and two-exponential fits),
the local rate d ln|ĥ|/dx and the exact κ.

    mpirun -n 2 python benchmarks/fullmodel_spatial_refinement.py [--short] [--out FILE]
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np
from mpi4py import MPI

from fullmodel import stability as st
from fullmodel.cli import json_dumps
from fullmodel.growth import spatial_growth
from fullmodel.params import Physics

ROOT = pathlib.Path(__file__).resolve().parents[1]
POINT = dict(delta0=1.5, G=0.2, beta=3.14, alpha_y=0.5, J0=0.2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="one coarse mesh, short run")
    ap.add_argument("--k0", type=float, default=0.432)
    ap.add_argument("--Lx", type=float, default=40.0)
    ap.add_argument("--t-end", type=float, default=200.0)
    ap.add_argument("--meshes", default="40x8x4,80x8x4,40x16x4,40x8x8",
                    help="comma-separated nx x ny x nz")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/"
                                          "fullmodel_spatial_refinement.json"))
    ap.add_argument("--directory", default="runs/spatial-refinement")
    ap.add_argument("--note", default="")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    meshes = ["20x4x2"] if args.short else args.meshes.split(",")
    t_end = 40.0 if args.short else args.t_end
    ph = Physics(G=POINT["G"], eta=1.0, alpha_y=POINT["alpha_y"], delta0=POINT["delta0"],
                 beta=POINT["beta"])
    layer = st.layer_for(ph, J0=POINT["J0"], N=24)
    kappa_exact = st.spatial_growth(layer, args.k0)[0]
    roots = [complex(r) for r in layer.spatial_roots(0.0, args.k0)
             if abs(r) * layer.base.h0 < 3]
    runs = []
    for spec in meshes:
        nx, ny, nz = (int(v) for v in spec.split("x"))
        t0 = time.perf_counter()
        res = spatial_growth(args.k0, "paper", J0=POINT["J0"], G=POINT["G"], beta=POINT["beta"],
                             delta0=POINT["delta0"], alpha_y=POINT["alpha_y"], Lx=args.Lx,
                             nx=nx, ny=ny, nz=nz, eps=2e-4, t_end=t_end, fit=(0.2, 0.8),
                             solver="iterative", directory=f"{args.directory}/{spec}",
                             comm=comm)
        x, mode = np.array(res["x"]), np.abs(np.array(res["mode"]))
        local = np.gradient(np.log(np.maximum(mode, 1e-300)), x)
        runs.append({"mesh": spec, "kappa_one_exponential": res["kappa_full"],
                     "kappa_two_exponentials": res["kappa_two_mode"],
                     "kappa_change_last_20_percent": res["kappa_change"],
                     "relative_to_exact": res["kappa_full"] / kappa_exact - 1,
                     "x": x.tolist(), "local_rate": local.tolist(), "mode": res["mode"],
                     "steps": res["steps"], "wall_s": time.perf_counter() - t0,
                     "mass_error_max": res["mass_error_max"]})
        if comm.rank == 0:
            print(f"{spec}: κ = {res['kappa_full']:.5g} (two: {res['kappa_two_mode']}), "
                  f"exact {kappa_exact:.5g}, {runs[-1]['wall_s']:.0f} s", flush=True)
    if comm.rank == 0:
        out = {"benchmark": "fullmodel_spatial_refinement", "point": POINT, "k0": args.k0,
               "Lx": args.Lx, "t_end": t_end, "eps": 2e-4, "fit": [0.2, 0.8],
               "sides": "walls (Ly = π/k0)", "ranks": comm.size, "note": args.note,
               "kappa_exact": kappa_exact, "exact_roots_within_3_over_h0": roots,
               "runs": runs}
        pathlib.Path(args.out).write_text(json_dumps(out) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
