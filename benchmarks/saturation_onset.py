r"""Where do the stripes appear?  The onset distance against the inlet noise (#12).

    mpirun -n 2 python benchmarks/saturation_onset.py [CASE.toml] [--eps E ...] \
        [--levels L ...] [--t-from T] [--output DIR] [--note TEXT] [--short]

A convectively unstable layer amplifies what the inlet feeds it: a transverse mode
forced with an amplitude proportional to ε grows downstream like ε e^{κx}, so the
distance at which the modulation reaches a fixed level L,

.. math:: x_L = \frac{\ln(1/\varepsilon) + \ln(L^{-1} c)}{\kappa},

is linear in ln(1/ε) with slope 1/κ for every L of the linear range, whatever the
noise's projection c on the mode.  The script runs the case (default
``benchmarks/saturation/onset_narrow.toml``: the report's point on a periodic chute one
exact most-unstable wavelength wide) at each ε, measures x_L from the time mean of
rms_y(h - <h>_y)/h0 over the window t ≥ t_from (default: the last quarter of the run,
after the front of the pattern has passed the stations that count), fits
x_L = a + b ln(1/ε) for each L, and sets κ = 1/b against the exact linear theory's
spatial rate of the chute's fundamental mode (``fullmodel.stability.spatial_growth``:
a stationary inlet mode; the noise is not stationary, which is one reason they may
differ).  Writes ``onset.json`` (the runs, the profiles, the table, the fits, the
theory, the machine's load) and ``onset.png``; the run folders go to DIR/eps_<ε>.

``--from-runs`` analyses the run folders of an earlier call again (new levels, a new
window) without running them.  ``--short``: a tiny chute and two ε (seconds, CI): checks
the pipeline, not the physics.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

import numpy as np
from mpi4py import MPI

from common.cli import add_output_option
from common.serialize import json_dumps
from comparison import saturation
from fullmodel import stability
from fullmodel.case import Case, load_case
from fullmodel.inlet import InletNoise
from fullmodel.runner import run_case

HERE = pathlib.Path(__file__).resolve().parent
DEFAULT_CASE = HERE / "saturation" / "onset_narrow.toml"
DEFAULT_EPS = (0.0025, 0.005, 0.01, 0.02, 0.04, 0.08)
DEFAULT_LEVELS = (0.003, 0.01, 0.03, 0.1)
OMEGA_MAX, OMEGA_STEPS = 0.25, 51  # κ(ω) < -0.1 beyond ω ≈ 0.17 at the report's point
SHORT = {"mesh": {"Lx": 24.0, "nx": 8, "ny": 4, "nz": 3},
         "time": {"t_end": 12.0}, "inlet": {"modes": 2},
         "output": {"series_interval": 1.0, "checkpoint_interval": 10}}


def theory(case: Case, short: bool = False) -> dict:
    """The exact linear theory of the chute's fundamental mode: its temporal and spatial
    rates, κ(ω) of the mode forced at frequency ω, and the rate at which the modulation
    driven by this inlet noise should grow over x/Lx ∈ [0.15, 0.55]: from
    rms² ∝ ∫ S(ω) e^{2κ(ω)x} dω with the noise's power spectrum S (assuming the noise
    feeds the mode equally at every frequency and the other modes are negligible)."""
    layer = stability.layer_for(case.physics, J0=case.inlet.J0)
    ky = 2 * np.pi / case.mesh.Ly  # the chute's fundamental (periodic sides)
    spatial = stability.spatial_growth(layer, ky)
    out = {"h0": layer.base.h0, "wave_speed": stability.wave_speed(layer), "ky": ky,
           "temporal_growth": float(stability.transverse_growth(layer, [ky])[0]),
           "kappa": None if spatial is None else spatial[0]}
    if spatial is None:
        return out
    omegas = np.linspace(0.0, 0.1 if short else OMEGA_MAX, 6 if short else OMEGA_STEPS)
    kappa = -stability.spatial_growth_at_frequencies(layer, ky, omegas).imag
    power = InletNoise(case.mesh.Ly, correlation_time=case.inlet.correlation_time,
                       periodic=True).power_spectrum(omegas)
    x = np.linspace(0.15, 0.55, 41) * case.mesh.Lx
    rms2 = np.trapz(power[None, :] * np.exp(2 * np.outer(x, kappa)), omegas, axis=1)
    out["frequency_response"] = {"omega": omegas, "kappa": kappa, "noise_power": power}
    out["noise_driven_rate"] = float(np.polyfit(x, 0.5 * np.log(rms2), 1)[0])
    out["noise_driven_rate_window_x"] = [float(x[0]), float(x[-1])]
    return out


def draw(eps, tables, fits, th, out: pathlib.Path) -> pathlib.Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.8))
    left, right = fig.subplots(1, 2)
    for e, t in zip(eps, tables, strict=True):
        if t is not None:
            left.semilogy(t["x"], t["rms_h_over_h0"], label=f"ε = {e:g}")
    left.set_xlabel("x")
    left.set_ylabel("time-mean rms δh/h0")
    left.set_ylim(bottom=1e-5)
    left.legend(fontsize=7)
    u = np.log(1 / np.asarray(eps))
    for key, f in fits.items():
        pts = [(np.log(1 / e), t["x_level"][key]) for e, t in zip(eps, tables, strict=True)
               if t is not None and t["x_level"][key] is not None]
        if not pts:
            continue
        pu, px = np.array(pts).T
        line = right.plot(pu, px, "o", label=f"L = {key}")[0]
        if f["slope"] is not None:
            right.plot(u, f["intercept"] + f["slope"] * u, "-", color=line.get_color(), lw=0.8)
            if th["kappa"]:  # the theory's slope through the points' centre
                right.plot(u, px.mean() + (u - pu.mean()) / th["kappa"], ":",
                           color=line.get_color(), lw=0.8)
    right.set_xlabel("ln(1/ε)")
    right.set_ylabel("x where the modulation reaches L")
    driven = th.get("noise_driven_rate")
    right.set_title(f"solid: fit; dotted: slope 1/κ, exact κ = {th['kappa']:.4g}"
                    + (f" (noise-driven {driven:.4g})" if driven else ""), fontsize=8)
    right.legend(fontsize=7)
    fig.tight_layout()
    path = out / "onset.png"
    fig.savefig(path, dpi=110)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default=str(DEFAULT_CASE))
    ap.add_argument("--eps", type=float, nargs="+", default=list(DEFAULT_EPS))
    ap.add_argument("--levels", type=float, nargs="+", default=list(DEFAULT_LEVELS))
    ap.add_argument("--t-from", type=float, help="start of the window (default 0.75 t_end)")
    ap.add_argument("--seed", type=int, help="the inlet noise's seed (default: the case's)")
    add_output_option(ap, "folder of the study", default="saturation-onset")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    ap.add_argument("--from-runs", action="store_true",
                    help="analyse the run folders OUTPUT/eps_<ε> made before instead of running")
    ap.add_argument("--short", action="store_true")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    out = pathlib.Path(args.output)
    bad = [e for e in args.eps if not 0 < e <= 0.5] + [L for L in args.levels if L <= 0]
    if bad or len(set(args.eps)) != len(args.eps):
        if comm.rank == 0:
            print(f"error: ε must be distinct and in (0, 0.5], levels > 0: {bad or args.eps}",
                  file=sys.stderr)
        return 2
    case = load_case(args.case)
    if args.seed is not None:
        d = case.to_dict()
        d["inlet"]["seed"] = args.seed
        case = Case.from_dict(d)
    eps = sorted(args.eps)
    if args.short:
        d = case.to_dict()
        case = Case.from_dict({k: d[k] | SHORT.get(k, {}) for k in d})
        eps = eps[-2:]
    t_from = args.t_from if args.t_from is not None else 0.75 * case.time.t_end
    t0 = time.perf_counter()
    th = theory(case, args.short) if comm.rank == 0 else None
    th = comm.bcast(th, root=0)
    record = {"benchmark": "saturation_onset", "case_file": args.case, "short": args.short,
              "ranks": comm.size, "note": args.note,
              "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
              "case": case.to_dict(), "eps": eps, "levels": args.levels, "t_from": t_from,
              "from_runs": args.from_runs,
              "theory": th, "runs": []}
    tables = []
    for e in eps:
        d = case.to_dict()
        d["inlet"]["eps"] = e
        d["output"]["directory"] = str(out / f"eps_{e:g}")
        t1 = time.perf_counter()
        if args.from_runs:
            code, summary, error = 0, None, None
        else:
            code, summary, error = run_case(Case.from_dict(d), overwrite=True, comm=comm)
        run = {"eps": e, "exit_code": code, "error": error, "wall_s": time.perf_counter() - t1,
               "t_reached": None if summary is None else summary.get("t"),
               "steps": None if summary is None else summary.get("steps")}
        table = None
        if comm.rank == 0:
            try:
                rec = saturation.load_fullmodel(d["output"]["directory"])
                run["t_last_record"] = float(rec.t[-1])
                if rec.t[-1] >= t_from:
                    table = saturation.onset_distances(rec, t_from, args.levels)
                else:
                    run["analysis"] = f"the run ended at t = {rec.t[-1]:.4g} < t_from"
            except (OSError, ValueError, KeyError) as exc:
                run["analysis"] = f"{type(exc).__name__}: {exc}"
            print(f"eps = {e:g}: exit {code}, {run['wall_s']:.0f} s, x_L = "
                  f"{None if table is None else table['x_level']}, profile rate "
                  f"{None if table is None else table['profile_rate']}", flush=True)
        record["runs"].append(run)
        tables.append(table)
    if comm.rank != 0:
        return 0
    record["tables"] = tables
    record["fits"] = saturation.onset_against_noise(eps, tables, args.levels)
    record["wall_s"] = time.perf_counter() - t0
    record["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    out.mkdir(parents=True, exist_ok=True)
    record["figure"] = draw(eps, tables, record["fits"], th, out).name
    (out / "onset.json").write_text(json_dumps(record, indent=1))
    print(json_dumps({"theory": th, "fits": record["fits"]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
