"""Do the stripes saturate? (#12)  One pattern chute in both models, and its statistics.

    mpirun -n 2 python benchmarks/saturation_study.py CASE.toml [--full-run DIR] \
        [--output OUT] [--t-from T] [--short]

* The full model runs the case (``fullmodel.case``; ``--full-run DIR`` analyses a run made
  before, e.g. with ``python -m fullmodel run CASE --wall-time ...`` and ``--restart``).
* The exact linear theory of the full model (``fullmodel.stability``) at the case's point:
  ky_max, its temporal rate, the spatial rate κ(ky_max) — the reference of the onset and
  of the saturation test — and the reduced model's ky_max.
* The thin-layer model on the same chute (periodic sides, same ε relative to A0, same t_end
  or until it fails), on rank 0.
* ``comparison.saturation`` on both: OUT/saturation.json (with the case, the linear theory,
  the machine's load) and the figures; ``comparison.amplitude_a_priori`` on the full
  model's states (eq. 14 against the measured ∂t A, A against its local equilibria; the
  exact columns' table takes about 2 minutes).

``--short`` shrinks the chute (24 × 8, coarse) and the run (t = 12): seconds, for CI; it
checks the pipeline, not the physics.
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
from comparison.amplitude_a_priori import amplitude_a_priori
from comparison.parameters import thin_layer_params
from fullmodel import stability
from fullmodel.case import Case, load_case
from fullmodel.runner import run_case
from thinlayer import runcase
from thinlayer import stability as thin_stability
from thinlayer.steady import stable_uniform_state

SHORT = {"mesh": {"Lx": 24.0, "nx": 8, "ny": 6, "nz": 3},
         "time": {"t_end": 12.0}, "inlet": {"eps": 0.05, "modes": 3},
         "output": {"xdmf_interval": 6.0, "series_interval": 1.0, "checkpoint_interval": 5}}


def linear_theory(case: Case) -> dict:
    ph = case.physics
    layer = stability.layer_for(ph, J0=case.inlet.J0)
    band = stability.transverse_band(layer)
    k = band["ky_max"]
    spatial = stability.spatial_growth(layer, k) if k else None
    thin = thin_layer_params(delta0=ph.delta0, beta=ph.beta, G=ph.G, eta=ph.eta,
                             alpha_y=ph.alpha_y, J0=case.inlet.J0)
    state = stable_uniform_state(thin)
    return {"h0": layer.base.h0, "A0": layer.base.A, "wave_speed": stability.wave_speed(layer),
            "ky_max": k, "growth_max": band["growth_max"],
            "wavelength_max": 2 * np.pi / k if k else None,
            "kappa_at_ky_max": None if spatial is None else spatial[0],
            "ky_band": band["ky_band"],
            "thinlayer": {"ky_max": thin_stability.ky_max(thin, state),
                          "growth_max": thin_stability.growth_max(thin, state),
                          "A0": state.A0}}


def thin_case(case: Case, directory, t_end: float, A0: float, short: bool) -> dict:
    """The reduced model's case of the same chute (as the report's chute section)."""
    ph, m = case.physics, case.mesh
    dt = 0.125
    out_every = max(dt, dt * round(case.output.series_interval / dt))
    return {"physics": thin_layer_params(delta0=ph.delta0, beta=ph.beta, G=ph.G, eta=ph.eta,
                                         alpha_y=ph.alpha_y, J0=case.inlet.J0).to_dict(),
            "domain": {"Lx": m.Lx, "Ly": m.Ly, "nx": max(4, round(m.Lx / 0.25)),
                       "ny": 32 if short else 128, "x_boundary": "chute"},
            "inlet": {"eps": min(1.0, case.inlet.eps * A0), "seed": case.inlet.seed,
                      "correlation_time": case.inlet.correlation_time},
            "time": {"t_end": dt * max(1, round(t_end / dt)), "dt": dt,
                     "output_interval": out_every, "log_interval": 30.0},
            "output": {"directory": str(directory), "snapshots": True, "plots": False}}


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default=str(pathlib.Path(__file__).parent
                                                    / "saturation" / "report_point_dx1.5.toml"))
    ap.add_argument("--full-run", help="analyse this full-model run instead of running the case")
    add_output_option(ap, "folder of the study (default benchmarks/results/saturation)",
                      default="benchmarks/results/saturation")
    ap.add_argument("--t-from", type=float, help="start of the analysis window "
                    "(default: one transit time Lx/c, or the last half of a shorter run)")
    ap.add_argument("--short", action="store_true")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    out = pathlib.Path(args.output)
    case = load_case(args.case)
    if args.short:
        d = case.to_dict()
        case = Case.from_dict({k: d[k] | SHORT.get(k, {}) for k in d})
    t0 = time.perf_counter()
    theory = linear_theory(case) if comm.rank == 0 else None
    theory = comm.bcast(theory, root=0)
    full_dir = pathlib.Path(args.full_run) if args.full_run else out / "fullmodel"
    record = {"benchmark": "saturation_study", "case_file": args.case, "short": args.short,
              "ranks": comm.size, "load_average_at_start": load_average(),
              "linear_theory": theory}
    if not args.full_run:
        d = case.to_dict()
        d["output"]["directory"] = str(full_dir)
        code, summary, error = run_case(Case.from_dict(d), overwrite=True, comm=comm)
        if code != 0:
            if comm.rank == 0:
                print(f"error: the full-model run failed: {error}", file=sys.stderr)
            return 1
        record["full_run"] = {"summary": summary, "wall_s": time.perf_counter() - t0}
    if comm.rank != 0:
        return 0
    full = saturation.load_fullmodel(full_dir)
    record["case"] = case.to_dict()
    t_from = args.t_from
    if t_from is None:
        transit = full.Lx / theory["wave_speed"]
        t_from = transit if full.t[-1] >= 1.5 * transit else 0.5 * full.t[-1]
    record["t_from"] = t_from
    t1 = time.perf_counter()
    tc = thin_case(case, out / "thinlayer", float(full.t[-1]), theory["thinlayer"]["A0"],
                   args.short)
    try:
        thin_summary = runcase.run(runcase.ThinLayerCase.from_dict(tc), out / "thinlayer")
        record["thin_run"] = {k: thin_summary.get(k) for k in
                              ("completed", "error", "t_reached", "timing")}
    except Exception as exc:  # a blow-up is a result here, not a crash of the study
        record["thin_run"] = {"completed": False, "error": f"{type(exc).__name__}: {exc}"}
    record["thin_run"]["wall_s"] = time.perf_counter() - t1
    records = {"full": full}
    results = {"full": saturation.summarize(full, t_from, theory["kappa_at_ky_max"])}
    sections = saturation.secondary_flow_series(full_dir, saturation.FAR_STATION * full.Lx,
                                                periodic=full.periodic)
    if sections:
        results["full"]["secondary_flow"] = sections[-1]
        results["full"]["secondary_flow_window"] = saturation.secondary_flow_window(
            sections, t_from)
    else:
        results["full"]["secondary_flow"] = {"error": f"{full_dir}: no XDMF snapshot"}
    results["full"]["a_priori_amplitude"] = amplitude_a_priori(
        full, t_from, table_points=(3, 2) if args.short else (24, 5),
        column_cells=24 if args.short else 48)
    out.mkdir(parents=True, exist_ok=True)
    saturation.write_pattern_data(full, out / "pattern_full.h5", sections=sections)
    try:
        thin = saturation.load_thinlayer(out / "thinlayer")
        records["thin"] = thin
        saturation.write_pattern_data(thin, out / "pattern_thin.h5", every=2, stride=(4, 2))
        results["thin"] = saturation.summarize(thin, min(t_from, 0.5 * thin.t[-1]),
                                               theory["kappa_at_ky_max"])
    except (OSError, ValueError, KeyError) as exc:
        results["thin"] = {"error": f"{type(exc).__name__}: {exc}"}
    record["results"] = results
    record["load_average_at_end"] = load_average()
    record["wall_s"] = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    from comparison.saturation_plots import plot_all
    record["figures"] = [p.name for p in plot_all(
        records, {k: v for k, v in results.items() if "error" not in v}, out)]
    (out / "saturation.json").write_text(json_dumps(record, indent=1))
    print(json_dumps({"linear_theory": theory, "t_from": t_from,
                      "thin_run": record["thin_run"],
                      "results": {k: saturation.scalars(v) for k, v in results.items()}},
                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
