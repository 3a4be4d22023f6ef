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

``--spatial`` (experimental): the downstream growth of a steady inlet mode cos(k0 y)
in a chute, against the reduced spatial growth rate -Im kx*.  At δ0 = 1.7, h0 = 1.9
(k0 = 0.3, Lx = 60) it is not a clean measurement: that state is longitudinally
unstable (reduced C = 26 > 0, temporal growth 0.11 at kx = 0.45), large waves form in
the downstream half (h from 0.25 h0 to 1.4 h0 by t = 50) and the fitted rate (0.072
against the reduced 0.058) is contaminated by them.  A state with C < 0 is needed.

Writes a JSON object (stdout, or --json FILE): parameters, and per closure and ky the
measured λ, the fit's residual, the reduced λ's, steps and seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
import types

import numpy as np
from mpi4py import MPI


def mode_amplitude(sim, ky: float) -> float:
    g = sim.grid
    c = np.cos(ky * g.y)
    h = sim.surface.h
    hbar = g.integral(h) / g.mass.sum()
    return float(np.sum(g.mass * (h - hbar) * c) / np.sum(g.mass * c * c))


def measure(ky: float, closure: str, *, h0: float, delta0: float, alpha_y: float, nz: int,
            ny: int, amplitude: float, t_end: float, dt_max: float, comm=MPI.COMM_WORLD):
    """λ of the full model (fitted) and the mode's history."""
    from fullmodel.case import Case
    from fullmodel.simulation import Simulation

    case = Case.from_dict({
        "mesh": {"Lx": 1.0, "Ly": math.pi / ky, "nx": 1, "ny": ny, "nz": nz, "ends": "walls"},
        "physics": {"G": 0.0, "eta": 1.0, "alpha_y": alpha_y, "delta0": delta0,
                    "closure": closure},
        "initial": {"h0": h0, "amplitude": amplitude, "mode_x": 0, "mode_y": 1},
        "time": {"t_end": t_end, "dt_initial": 0.1, "dt_max": dt_max,
                 "reaction_safety": 2.0},
        "solver": {"stokes": "direct"},
        "output": {"log_interval": 1000000}})
    t0 = time.perf_counter()
    sim = Simulation(case, comm=comm)
    ts, amps = [0.0], [mode_amplitude(sim, ky)]
    while sim.t < t_end * (1 - 1e-12):
        sim.advance(t_end)
        ts.append(sim.t)
        amps.append(mode_amplitude(sim, ky))
    ts, amps = np.array(ts), np.array(amps)
    late = ts >= t_end / 2
    slope, intercept = np.polyfit(ts[late], np.log(np.abs(amps[late])), 1)
    fit = np.log(np.abs(amps[late])) - (slope * ts[late] + intercept)
    # Two half-window slopes: how constant the rate is (the estimate's error).
    mid = ts[late][len(ts[late]) // 2]
    first, second = late & (ts <= mid), late & (ts >= mid)
    s1 = np.polyfit(ts[first], np.log(np.abs(amps[first])), 1)[0]
    s2 = np.polyfit(ts[second], np.log(np.abs(amps[second])), 1)[0]
    return {"lambda": float(slope), "fit_rms": float(np.sqrt(np.mean(fit**2))),
            "lambda_change": float(abs(s2 - s1)), "steps": sim.step_count,
            "seconds": time.perf_counter() - t0, "column_A": sim.column.A, "h0": sim.h0,
            "sign_kept": bool(np.all(np.sign(amps) == np.sign(amps[0]))),
            "history": {"t": ts[:: max(1, len(ts) // 50)].tolist(),
                        "mode": amps[:: max(1, len(ts) // 50)].tolist()}}


def reduced(ky: float, *, h0: float, A0: float, delta0: float, alpha_y: float,
            alpha1_shift: float = 0.0) -> float:
    """Largest real part of the kx = 0 thin-layer eigenvalues at (h0, A0); α1 shifted by
    ``alpha1_shift`` αy/η (the traction-free closure: -1/2)."""
    from thinlayer import stability
    from thinlayer.coefficients import ModelCoefficients
    from thinlayer.params import ThinLayerParams

    p = ThinLayerParams(delta0=delta0, beta=0.0, flux_coeff=1e-12, alpha_y=alpha_y, eta=1.0)
    coeffs = ModelCoefficients.from_params(p)
    coeffs = dataclasses.replace(coeffs, alpha1=coeffs.alpha1 + alpha1_shift * alpha_y)
    M = stability._matrix(stability._lin(p, h0, A0, coeffs), 0.0, ky)
    return float(np.max(np.linalg.eigvals(M).real))


def run(kys, closures, *, h0, delta0, alpha_y, nz, ny, amplitude, t_end, dt_max,
        comm=MPI.COMM_WORLD) -> dict:
    from thinlayer.steady import amplitude_roots

    A_thin = max(amplitude_roots(h0, delta0))
    out = {"parameters": {"h0": h0, "delta0": delta0, "alpha_y": alpha_y, "eta": 1.0,
                          "G": 0.0, "nz": nz, "ny_per_half_wavelength": ny,
                          "amplitude": amplitude, "t_end": t_end, "dt_max": dt_max,
                          "ranks": comm.size},
           "A0_thin_layer": A_thin, "results": {}}
    for closure in closures:
        rows = []
        for ky in kys:
            full = measure(ky, closure, h0=h0, delta0=delta0, alpha_y=alpha_y, nz=nz, ny=ny,
                           amplitude=amplitude, t_end=t_end, dt_max=dt_max, comm=comm)
            shift = -0.5 if closure == "traction_free" else 0.0
            row = {"ky": ky, "ky_h0": ky * h0, **full,
                   "reduced": reduced(ky, h0=h0, A0=A_thin, delta0=delta0, alpha_y=alpha_y,
                                      alpha1_shift=shift),
                   "reduced_at_full_A0": reduced(ky, h0=h0, A0=full["column_A"],
                                                 delta0=delta0, alpha_y=alpha_y,
                                                 alpha1_shift=shift),
                   "reduced_paper_alpha1": reduced(ky, h0=h0, A0=A_thin, delta0=delta0,
                                                   alpha_y=alpha_y)}
            rows.append(row)
            if comm.rank == 0:
                print(f"{closure} ky={ky:g}: full {row['lambda']:.5g} "
                      f"(±{row['lambda_change']:.1g}),"
                      f" reduced {row['reduced']:.5g}, at full A0 {row['reduced_at_full_A0']:.5g}"
                      f" [{row['steps']} steps, {row['seconds']:.1f} s]", file=sys.stderr)
        out["results"][closure] = rows
    return out


def spatial(k0: float, closure: str, *, h0: float, delta0: float, alpha_y: float, Lx: float,
            nx: int, nz: int, ny: int, eps: float, t_end: float, fit: tuple[float, float],
            comm=MPI.COMM_WORLD) -> dict:
    """Spatial growth rate of the forced mode: the inlet carries f = 1 + ε cos(k0 y)
    (steady), G = η = 1 and J0 the full column flux at h0; after t_end the mode
    amplitude of h along x, ĥ(x), is fitted by exp(κ x) over x/Lx in ``fit``.  Reduced:
    -Im kx* of the causal downstream root at λ = 0 (``thinlayer.stability``), at the
    reduced model's own state for that J0 and at the full (h0, A0)."""
    from fullmodel.case import Case
    from fullmodel.column import solve_column
    from fullmodel.simulation import Simulation
    from thinlayer import stability
    from thinlayer.params import ThinLayerParams
    from thinlayer.steady import stable_uniform_state

    J0 = solve_column(h0, delta0, G=1.0, eta=1.0, n=64).Jx
    Ly = math.pi / k0
    case = Case.from_dict({
        "mesh": {"Lx": Lx, "Ly": Ly, "nx": nx, "ny": ny, "nz": nz},
        "physics": {"G": 1.0, "eta": 1.0, "alpha_y": alpha_y, "delta0": delta0,
                    "closure": closure},
        "inlet": {"J0": J0, "eps": eps, "forcing": "mode", "forcing_mode": 1},
        "time": {"t_end": t_end, "dt_initial": 0.2, "dt_max": 2.0},
        "solver": {"stokes": "direct"}, "output": {"log_interval": 20}})
    t0 = time.perf_counter()
    sim = Simulation(case, comm=comm)
    sim.run()
    g = sim.grid
    H = g.as_grid(sim.surface.h)  # [j, i]
    y = g.y[:: g.nx + 1]
    w = np.full(len(y), g.dy)
    w[[0, -1]] /= 2  # trapezoid in y (the lumped mass along a grid line)
    c = np.cos(k0 * y)
    mean = (w @ H) / w.sum()
    mode = (w * c) @ (H - mean) / (w @ (c * c))
    x = g.x[: g.nx + 1]
    sel = (x >= fit[0] * Lx) & (x <= fit[1] * Lx)
    kappa, _ = np.polyfit(x[sel], np.log(np.abs(mode[sel])), 1)
    p = ThinLayerParams(delta0=delta0, beta=0.0,
                        flux_coeff=2 * (math.pi**2 - 8) / math.pi**3, alpha_y=alpha_y,
                        eta=1.0, J0=J0)
    def reduced_kappa(state):
        # thinlayer.stability builds α1 from αy (the paper closure's); the traction-free
        # α1 cannot be passed there, so only the paper closure has a reduced value.
        if closure != "paper":
            return None
        return float(stability.spatial_growth(p, state, k0))

    thin = stable_uniform_state(p)
    full_state = types.SimpleNamespace(h0=sim.h0, A0=sim.column.A)
    return {"k0": k0, "closure": closure, "J0": J0, "h0_full": sim.h0, "A0_full": sim.column.A,
            "h0_reduced": thin.h0, "A0_reduced": thin.A0, "kappa_full": float(kappa),
            "kappa_reduced": reduced_kappa(thin),
            "kappa_reduced_at_full_state": reduced_kappa(full_state),
            "x": x.tolist(), "mode": mode.tolist(), "fit": list(fit), "steps": sim.step_count,
            "seconds": time.perf_counter() - t0, "mass_error_max": sim.mass_error_max,
            "mesh": {"Lx": Lx, "Ly": Ly, "nx": nx, "ny": ny, "nz": nz}, "eps": eps,
            "t_end": t_end}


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
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    if args.spatial:
        rows = [spatial(k, c, h0=args.h0, delta0=args.delta0, alpha_y=args.alpha_y,
                        Lx=args.Lx, nx=args.nx, nz=args.nz, ny=args.ny, eps=args.eps,
                        t_end=args.t_end, fit=(0.25, 0.75), comm=comm)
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
