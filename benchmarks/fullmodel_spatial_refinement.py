r"""The 3D spatial growth rate of a forced inlet mode under refinement, against the exact
linear theory (``fullmodel.stability``).

The report's 3D measurement (k0 = 0.215, Lx = 80, 80 × 8 × 4, walls) gives κ = 0.0518
from one exponential and 0.0558 from two, against the exact 0.05826; the exact theory has
no nearly neutral downstream root (the next ones decay at 0.57 per unit x), so the 3D
profile's slowly rising local rate is not a mode of the continuous layer.  This script
runs ``comparison.growth.spatial_growth`` at k0 = 0.432 (k0 h0 = 1, κ ≈ 0.097, the other
downstream and upstream roots decaying at ≥ 0.72: the window x ∈ [6, 24] of a chute of
length 30 is clean to e^-4; t = 120 is two transit times) on a coarse mesh refined once in
each direction, and records κ (one- and two-exponential fits), the local rate
d ln|ĥ|/dx and the exact κ.

    mpirun -n 2 python benchmarks/fullmodel_spatial_refinement.py [--short] [--output FILE]
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np
from mpi4py import MPI

from common.cli import add_output_option
from common.serialize import json_dumps
from comparison.growth import spatial_growth
from fullmodel import stability as st
from fullmodel.params import Physics

ROOT = pathlib.Path(__file__).resolve().parents[1]
POINT = dict(delta0=1.5, G=0.2, beta=3.14, alpha_y=0.5, J0=0.2)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="one coarse mesh, short run")
    ap.add_argument("--k0", type=float, default=0.432)
    ap.add_argument("--Lx", type=float, default=30.0)
    ap.add_argument("--t-end", type=float, default=120.0)
    ap.add_argument("--meshes", default="30x4x2,30x4x4",
                    help="comma-separated nx x ny x nz")
    add_output_option(ap, "JSON file of the results", default=str(
        ROOT / "benchmarks/results/fullmodel_spatial_refinement.json"))
    ap.add_argument("--directory", default="runs/spatial-refinement")
    ap.add_argument("--eps", type=float, default=2e-3, help="inlet forcing amplitude")
    ap.add_argument("--no-background", action="store_true",
                    help="do not run ε = 0 to subtract the mesh's own steady response")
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

    def write(runs):
        out = {"benchmark": "fullmodel_spatial_refinement", "point": POINT, "k0": args.k0,
               "Lx": args.Lx, "t_end": t_end, "eps": args.eps, "fit": [0.2, 0.8],
               "sides": "walls (Ly = π/k0)", "ranks": comm.size, "note": args.note,
               "kappa_exact": kappa_exact, "exact_roots_within_3_over_h0": roots,
               "meshes_requested": meshes, "runs": runs}
        pathlib.Path(args.output).write_text(json_dumps(out) + "\n")

    def run(spec, eps):
        nx, ny, nz = (int(v) for v in spec.split("x"))
        return spatial_growth(args.k0, "paper", J0=POINT["J0"], G=POINT["G"], beta=POINT["beta"],
                              delta0=POINT["delta0"], alpha_y=POINT["alpha_y"], Lx=args.Lx,
                              nx=nx, ny=ny, nz=nz, eps=eps, t_end=t_end, fit=(0.2, 0.8),
                              solver="iterative", directory=f"{args.directory}/{spec}",
                              comm=comm)

    for spec in meshes:
        t0 = time.perf_counter()
        res = run(spec, args.eps)
        x, mode = np.array(res["x"]), np.array(res["mode"])
        entry = {"mesh": spec, "kappa_one_exponential": res["kappa_full"],
                 "kappa_two_exponentials": res["kappa_two_mode"],
                 "kappa_change_last_20_percent": res["kappa_change"], "x": x.tolist(),
                 "mode": mode.tolist(), "steps": res["steps"],
                 "mass_error_max": res["mass_error_max"]}
        if not args.no_background:
            # The tetrahedral mesh's own steady response (ε = 0) projected on the mode:
            # subtracted, the rest is the response to the forcing.
            background = np.array(run(spec, 0.0)["mode"])
            forced = mode - background
            sel = (x >= 0.2 * args.Lx) & (x <= 0.8 * args.Lx)
            entry["background_mode"] = background.tolist()
            entry["background_over_forced_max"] = float(np.max(np.abs(background[sel]))
                                                        / np.max(np.abs(forced[sel])))
            entry["kappa_forced"] = float(np.polyfit(x[sel], np.log(np.abs(forced[sel])),
                                                     1)[0])
            mode = forced
        local = np.gradient(np.log(np.maximum(np.abs(mode), 1e-300)), x)
        entry["local_rate"] = local.tolist()
        kappa = entry.get("kappa_forced", entry["kappa_one_exponential"])
        entry["relative_to_exact"] = kappa / kappa_exact - 1
        entry["wall_s"] = time.perf_counter() - t0
        runs.append(entry)
        if comm.rank == 0:  # after every mesh: a stopped study keeps what it measured
            write(runs)
            print(f"{spec}: κ = {entry['kappa_one_exponential']:.5g}, background-subtracted "
                  f"{entry.get('kappa_forced')}, exact {kappa_exact:.5g}, "
                  f"{entry['wall_s']:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
