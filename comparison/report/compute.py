"""The computations behind the validation report, one function per section.

Each returns a JSON-ready dict; ``compute_all`` runs them under MPI (every rank takes
part in the 3D solves; the 1D columns and the thin-layer run are repeated on every rank
or done on rank 0) and writes ``DATA/<section>.json`` on rank 0 with the report config,
the number of ranks and the wall time.  The chute runs go to ``OUT/fullmodel`` (the
full model's run folder, ``fullmodel.output``) and ``OUT/thinlayer``
(``thinlayer.runcase``).
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib
import time

import h5py
import numpy as np
from mpi4py import MPI
from scipy.optimize import brentq

from common.ansatz import TRACTION_FREE_ALPHA1_SHIFT, ansatz_integrals
from common.logs import get_logger
from common.serialize import json_dumps
from comparison import saturation as saturation_stats
from comparison import temporal as temporal_stats
from comparison.growth import (
    reduced_forced_profile,
    reduced_transverse_growth,
    spatial_growth,
    transverse_growth,
)
from comparison.parameters import thin_layer_params
from comparison.validation import column_sweep
from fullmodel import stability as exact_stability
from fullmodel.case import Case
from fullmodel.coefficients import measure_all
from fullmodel.column import ColumnError, solve_column
from fullmodel.inlet import inflow_column
from fullmodel.params import Physics
from fullmodel.runner import run_case
from thinlayer import phase, runcase, stability, steady

from .config import ReportConfig

log = get_logger(__name__)

SECTIONS = ("columns", "coefficients", "growth", "spatial", "chute", "saturation")
FORMAT = 2  # of the data files; the renderer refuses others (recompute them)


# --- 1 and 3: flat-layer columns --------------------------------------------------------

def columns(cfg: ReportConfig, comm=MPI.COMM_WORLD) -> dict:
    """ρ(z) of full columns against the ansatz, A0(h0) of both models, the full model's
    fold flux J_fold(δ) and the reduced phase diagram (rank-local 1D solves)."""
    P, C = cfg.point, cfg.columns
    sweep = column_sweep(deltas=C.deltas, h_factors=C.h_factors, n=C.cells)
    for row in sweep["rows"]:  # the sweep is at G = η = 1; fluxes scale with G/η
        row["G"], row["eta"] = 1.0, 1.0

    # ρ(z) at the operating δ0 for three thicknesses of the upper branch.
    h_c = math.pi / (2 * math.sqrt(P.delta0 - 1))
    profiles = []
    for f in (1.05, 1.5, 3.0):
        c = solve_column(f * h_c, P.delta0, G=P.G, eta=P.eta, n=C.cells)
        zeta = c.z / c.h
        profiles.append({"h": c.h, "h_over_hc": f, "A": c.A, "zeta": zeta.tolist(),
                         "rho": c.rho.tolist(),
                         "ansatz": (1 - c.A * np.sin(np.pi * zeta / 2)).tolist(),
                         "ansatz_misfit": c.ansatz_misfit})

    # The full model's fold: the upper branch followed down in h until it ends.
    p = thin_layer_params(**P.to_dict())
    mine = []
    for delta in C.fold_deltas[comm.rank::comm.size]:  # 1D solves: the ranks share δ's
        red = steady.fold(delta, p.flux_coeff)
        if red is None:
            mine.append({"delta0": delta, "J_fold_full": None, "J_fold_reduced": None})
            continue
        last = _follow_upper_branch(1.5 * red.h, delta, P, C.cells)
        mine.append({"delta0": delta, "J_fold_full": last.Jx, "h_fold_full": last.h,
                     "A_fold_full": last.A, "J_fold_reduced": red.J0, "h_fold_reduced": red.h,
                     "A_fold_reduced": red.A})
    folds = sorted((f for part in comm.allgather(mine) for f in part),
                   key=lambda f: f["delta0"])

    # A0(h0) curves of the reduced cubic (dense) for the plot.
    curves = []
    for delta in C.deltas:
        hc = math.pi / (2 * math.sqrt(delta - 1)) if delta > 1 else 1.0
        hs = np.linspace(0.5 * hc, 3.2 * hc, 200)
        roots = [[A for A in steady.amplitude_roots(h, delta) if A > 0] for h in hs]
        curves.append({"delta0": delta, "h": hs.tolist(),
                       "A_upper": [max(r) if r else None for r in roots],
                       "A_lower": [min(r) if len(r) > 1 else None for r in roots]})
    diagram = phase.phase_diagram(p, n_delta=C.phase_points, n_J=C.phase_points)
    J_range = (min(diagram["grid"]["J0"]), max(diagram["grid"]["J0"]))
    exact_lines = comm.bcast(_exact_B_line(cfg, J_range) if comm.rank == 0 else None, root=0)
    return {"sweep": sweep, "profiles": profiles, "folds": folds, "reduced_curves": curves,
            "phase_diagram": diagram, "exact_B_line": exact_lines}


def _exact_B_line(cfg: ReportConfig, J_range, samples: int = 16) -> list[dict]:
    """Where the full model's exact long-wave coefficient B changes sign on its upper branch
    (paper closure, Gn = 0), for each of the fold δ's: J_B(δ0), the full model's B = 0 line
    of the phase diagram (None where B keeps one sign over the diagram's J0 range)."""
    P = cfg.point
    out = []
    for delta in cfg.columns.fold_deltas:
        ph = Physics(G=P.G, eta=P.eta, alpha_y=P.alpha_y, delta0=delta, beta=P.beta)
        try:
            branch = exact_stability.FluxBranch(ph, 16)
        except exact_stability.StabilityError:
            out.append({"delta0": delta, "J_B_full": None})
            continue

        def B(J, branch=branch, ph=ph):
            layer = exact_stability.LinearLayer(branch.state(J), ph)
            return exact_stability.longwave_B(layer)

        lo = max(J_range[0], 1.0001 * branch.J_fold)
        Js = np.geomspace(lo, J_range[1], samples) if lo < J_range[1] else []
        values = [B(J) for J in Js]
        J_B = None
        for i in range(len(values) - 1):
            if values[i] * values[i + 1] < 0:
                J_B = brentq(B, Js[i], Js[i + 1], rtol=1e-8)
                break
        out.append({"delta0": delta, "J_B_full": J_B, "B_full_at_low_J": values[0] if values
                    else None, "B_full_at_high_J": values[-1] if values else None})
    return out


def _follow_upper_branch(h_start, delta, P, cells, rel_step=0.03, rel_tol=1e-4):
    """The last upper-branch column before the fold, by continuation downward in h with
    step halving; a step that fails or lands on the lower branch is retried shorter."""
    last = solve_column(h_start, delta, G=P.G, eta=P.eta, n=cells)
    dh = rel_step * h_start
    while dh > rel_tol * last.h:
        h = last.h - dh
        try:
            c = solve_column(h, delta, G=P.G, eta=P.eta, n=cells, A_guess=last.A)
            if c.A < 0.8 * last.A:  # a big drop: is it the lower branch?
                low = solve_column(h, delta, G=P.G, eta=P.eta, n=cells, branch="lower")
                if abs(low.A - c.A) < 1e-6 * c.A:
                    raise ColumnError("landed on the lower branch")
        except ColumnError:
            dh /= 2
            continue
        last = c
    return last


# --- 2: flux coefficients ---------------------------------------------------------------

def coefficients(cfg: ReportConfig, comm=MPI.COMM_WORLD) -> dict:
    C = cfg.coefficients
    out = measure_all(C.nz, k=C.k, ny=C.ny, levels=C.levels, comm=comm)
    ref = ansatz_integrals()
    out["alpha1"]["traction_free_derived"] = ref.alpha1 + TRACTION_FREE_ALPHA1_SHIFT
    return out


# --- 4: growth rates --------------------------------------------------------------------

def _operating_state(cfg):
    P = cfg.point
    col = inflow_column(P.J0, P.delta0, G=P.G, eta=P.eta, n=cfg.columns.cells)
    red = steady.stable_uniform_state(thin_layer_params(**P.to_dict()))
    return col, red


def growth(cfg: ReportConfig, comm=MPI.COMM_WORLD) -> dict:
    """λ(ky) at the full model's inlet thickness h0, both closures; the reduced curve."""
    P, Gr = cfg.point, cfg.growth
    col, red = _operating_state(cfg)
    A_red = max(steady.amplitude_roots(col.h, P.delta0))
    ky_dense = np.linspace(0.0, 1.2 * max(Gr.ky), 61)[1:]
    out = {"h0": col.h, "A0_full": col.A, "A0_reduced_at_h0": A_red, "closures": {}}
    for closure in ("paper", "traction_free"):
        shift = TRACTION_FREE_ALPHA1_SHIFT if closure == "traction_free" else 0.0
        rows = []
        for ky in Gr.ky:
            full = transverse_growth(ky, closure, h0=col.h, delta0=P.delta0,
                                     alpha_y=P.alpha_y / P.eta, nz=Gr.nz, ny=Gr.ny,
                                     amplitude=Gr.amplitude, t_end=Gr.t_end, dt_max=2.0,
                                     comm=comm)
            full.pop("history")
            rows.append({"ky": ky, "ky_h0": ky * col.h, "lambda_full": full["lambda"],
                         "lambda_full_change": full["lambda_change"],
                         "sign_kept": full["sign_kept"], "steps": full["steps"],
                         "lambda_reduced": reduced_transverse_growth(
                             ky, h0=col.h, A0=A_red, delta0=P.delta0,
                             alpha_y=P.alpha_y / P.eta, alpha1_shift=shift)})
            log.info("growth %s ky=%g: full %.5g, reduced %.5g", closure, ky,
                     rows[-1]["lambda_full"], rows[-1]["lambda_reduced"])
        curve = [reduced_transverse_growth(k, h0=col.h, A0=A_red, delta0=P.delta0,
                                           alpha_y=P.alpha_y / P.eta, alpha1_shift=shift)
                 for k in ky_dense]
        # The full model's exact linear theory at the same h0 (G = 0 as in the 3D runs; at
        # kx = 0 G does not enter).
        layer = exact_layer(cfg, closure, h0=col.h)
        for row in rows:
            row["lambda_exact"] = layer.growth(0.0, row["ky"]).real
        out["closures"][closure] = {
            "rows": rows, "reduced_curve": {"ky": ky_dense.tolist(), "lambda": curve},
            "exact_curve": {"ky": ky_dense.tolist(),
                            "lambda": exact_stability.transverse_growth(layer, ky_dense)
                            .tolist()},
            "exact_band": exact_stability.transverse_band(layer)}
    return out


def exact_layer(cfg: ReportConfig, closure: str, *, h0=None, N: int = 24):
    """The full model's linearized layer (``fullmodel.stability``) at the report's point:
    of thickness ``h0`` with G = 0 (the transverse runs), or carrying J0."""
    P = cfg.point
    kw = dict(eta=P.eta, alpha_y=P.alpha_y, delta0=P.delta0, closure=closure)
    if h0 is not None:
        return exact_stability.layer_for(Physics(G=0.0, **kw), h0=h0, N=N)
    return exact_stability.layer_for(Physics(G=P.G, beta=P.beta, **kw), J0=P.J0, N=N)


def spatial(cfg: ReportConfig, out_dir, comm=MPI.COMM_WORLD) -> dict:
    """κ of a forced inlet mode in the full model's chute; the reduced κ(k0) curve."""
    P, S = cfg.point, cfg.spatial
    res = spatial_growth(S.k0, "paper", J0=P.J0, G=P.G, beta=P.beta, delta0=P.delta0,
                         alpha_y=P.alpha_y / P.eta, Lx=S.Lx, nx=S.nx, ny=S.ny, nz=S.nz,
                         eps=S.eps, t_end=S.t_end, fit=tuple(S.fit), solver=cfg.stokes,
                         directory=str(pathlib.Path(out_dir) / "spatial"), comm=comm)
    p = thin_layer_params(**P.to_dict())
    red = steady.stable_uniform_state(p)
    band = stability.ky_band(p, red)
    top = band if band is not None and np.isfinite(band) else 2 * S.k0
    k0s = np.linspace(0.05, 0.95, 19) * top
    res["reduced_curve"] = {"k0": k0s.tolist(),
                            "kappa": stability.spatial_growth(p, red, k0s).tolist()}
    res["absolute_growth_reduced"] = stability.absolute_growth(p, red, S.k0)
    # The exact theory: κ at k0 and over the same k0 range (rank 0; every rank gets it).
    exact = None
    if comm.rank == 0:
        layer = exact_layer(cfg, "paper")
        k0_exact = np.linspace(0.05, 0.95, 10) * top
        def kappa(k):
            root = exact_stability.spatial_growth(layer, float(k))
            return None if root is None else root[0]

        exact = {"kappa_exact": kappa(S.k0),
                 "absolute_growth_exact": exact_stability.absolute_growth(layer, S.k0),
                 "exact_curve": {"k0": k0_exact.tolist(),
                                 "kappa": [kappa(k) for k in k0_exact]}}
    res.update(comm.bcast(exact, root=0))
    res["reduced_solver"] = reduced_forced_profile(S.k0, p, Lx=S.Lx, eps=S.eps,
                                                   t_end=S.t_end, fit=tuple(S.fit))
    return res


# --- 5: the pattern chute, both models ----------------------------------------------------

def full_chute_case(cfg: ReportConfig, directory) -> dict:
    """The full model's case (``fullmodel.case.Case`` dict) of the report's chute."""
    P, Ch = cfg.point, cfg.chute
    return {
        "mesh": {"Lx": Ch.Lx, "Ly": Ch.Ly, "nx": Ch.nx, "ny": Ch.ny, "nz": Ch.nz,
                 "ends": "inflow", "sides": "walls"},
        "physics": {"G": P.G, "eta": P.eta, "alpha_y": P.alpha_y, "delta0": P.delta0,
                    "beta": P.beta, "closure": "paper"},
        "inlet": {"J0": P.J0, "eps": Ch.eps, "seed": Ch.seed, "modes": 8,
                  "correlation_time": 2.0},
        "time": {"t_end": Ch.t_end, "dt_initial": 0.2, "dt_max": 2.0},
        "solver": {"stokes": cfg.stokes},
        "output": {"directory": str(directory), "xdmf_interval": Ch.t_end,
                   "series_interval": Ch.t_end / 48, "checkpoint_interval": 50,
                   "log_interval": 10},
    }


def thin_chute_case(cfg: ReportConfig, directory, A0: float) -> dict:
    """The reduced model's case (``thinlayer.runcase.ThinLayerCase`` dict) of the same chute."""
    Ch = cfg.chute
    p = thin_layer_params(**cfg.point.to_dict())
    nx = max(4, round(Ch.Lx / Ch.thin_dx))
    t_end = Ch.thin_dt * round(Ch.t_end / Ch.thin_dt)
    return {"physics": p.to_dict(),
            "domain": {"Lx": Ch.Lx, "Ly": Ch.Ly, "nx": nx, "ny": Ch.thin_ny,
                       "x_boundary": "chute"},
            "inlet": {"eps": min(1.0, Ch.eps * A0), "seed": Ch.seed, "correlation_time": 2.0},
            "time": {"t_end": t_end, "dt": Ch.thin_dt,
                     "output_interval": Ch.thin_dt * max(1, round(t_end / 48 / Ch.thin_dt)),
                     "log_interval": 10.0},
            "output": {"directory": str(directory), "snapshots": True, "plots": True}}


def chute(cfg: ReportConfig, out_dir, comm=MPI.COMM_WORLD) -> dict:
    out_dir = pathlib.Path(out_dir)
    full_case = Case.from_dict(full_chute_case(cfg, out_dir / "fullmodel"))
    code, summary, error = run_case(full_case, overwrite=True, comm=comm)
    if code != 0:
        raise RuntimeError(f"the full model's chute run failed: {error}")
    thin, error = None, None
    if comm.rank == 0:  # the thin-layer solver is serial; an error must reach every rank
        try:
            red = steady.stable_uniform_state(thin_layer_params(**cfg.point.to_dict()))
            case = runcase.ThinLayerCase.from_dict(
                thin_chute_case(cfg, out_dir / "thinlayer", red.A0))
            thin = runcase.run(case, out_dir / "thinlayer")
            thin = {k: thin[k] for k in ("uniform_state", "linear_theory", "completed",
                                         "error", "t_reached", "far_end", "timing")}
        except Exception as exc:
            error = f"{type(exc).__name__}: {exc}"
    thin, error = comm.bcast((thin, error), root=0)
    if error:
        raise RuntimeError(f"the thin-layer chute run failed: {error}")
    return {"fullmodel": {"directory": "fullmodel", "summary": summary},
            "thinlayer": {"directory": "thinlayer", "summary": thin}}


# --- 7: the nonlinear stage, from stored studies -------------------------------------------

ROOT = pathlib.Path(__file__).resolve().parents[2]
STUDY_CONSISTENCY = 1e-3  # the stored fields are float32: their statistics move by ~1e-6


def study_folder(path) -> pathlib.Path:
    """A study folder of the configuration: absolute, or relative to the repository."""
    path = pathlib.Path(path)
    return path if path.is_absolute() else ROOT / path


def sha256(path) -> str:
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def _scalar_leaves(d: dict, prefix="") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_scalar_leaves(v, f"{prefix}{k}."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[f"{prefix}{k}"] = float(v)
    return out


def saturation_study(path) -> dict:
    """One stored study (``benchmarks/saturation_study.py``): its statistics recomputed
    from ``pattern_full.h5`` and checked against its ``saturation.json``; the far
    station's y–z sections' roll measures from the same file.  Raises ValueError for a
    study that is not one, or whose stored numbers do not follow from its fields."""
    folder = study_folder(path)
    record_path, data_path = folder / "saturation.json", folder / "pattern_full.h5"
    for f in (record_path, data_path):
        if not f.exists():
            raise ValueError(f"{f}: missing (a study folder holds saturation.json and "
                             f"pattern_full.h5: benchmarks/saturation_study.py CASE "
                             f"--full-run RUN --output {path})")
    record = json.loads(record_path.read_text())
    missing = [k for k in ("case", "linear_theory", "t_from", "results") if k not in record]
    if missing:
        raise ValueError(f"{record_path}: not a saturation study's record (no {missing}; "
                         f"made by benchmarks/saturation_study.py)")
    rec, sections = saturation_stats.load_pattern_data(data_path)
    theory, t_from = record["linear_theory"], float(record["t_from"])
    summary = saturation_stats.scalars(
        saturation_stats.summarize(rec, t_from, theory["kappa_at_ky_max"]))
    stored = _scalar_leaves(record["results"]["full"])
    now = _scalar_leaves(summary)
    worst, where = 0.0, None
    for key in sorted(set(now) & set(stored)):
        a, b = now[key], stored[key]
        rel = abs(a - b) / max(abs(a), abs(b), 1e-6)
        if rel > worst:
            worst, where = rel, key
    if worst > STUDY_CONSISTENCY:
        raise ValueError(f"{folder}: its saturation.json does not follow from its "
                         f"pattern_full.h5 ({where}: relative difference {worst:.2g}); "
                         f"remake the study")
    flow = saturation_stats.secondary_flow_window(sections, t_from)
    amplitude = record["results"]["full"].get("a_priori_amplitude")
    summary["directory"] = str(path)  # not this machine's absolute path
    ended = {"h_min_last_over_h0": float(rec.h[-1].min() / rec.h0),
             "h_max_last_over_h0": float(rec.h[-1].max() / rec.h0),
             "floor_over_h0": float(record["case"]["time"]["h_min_factor"]),
             "t_end_of_case": float(record["case"]["time"]["t_end"])}
    return {"folder": str(path), "label": folder.name,
            "sha256": {"saturation.json": sha256(record_path),
                       "pattern_full.h5": sha256(data_path)},
            "case": record["case"], "linear_theory": theory, "t_from": t_from,
            "t_first": float(rec.t[0]), "t_last": float(rec.t[-1]), "records": int(rec.t.size),
            "consistency": {"largest_relative_difference": worst, "where": where,
                            "compared": len(set(now) & set(stored))},
            "ended": ended, "summary": summary, "secondary_flow": flow,
            # eq. 14 against the full model's states needs the exact columns' table
            # (minutes): the stored numbers, not recomputed
            "a_priori_amplitude_stored": None if amplitude is None else
            saturation_stats.scalars(amplitude),
            "thin_run": record.get("thin_run")}


def _temporal_numbers(run: dict) -> dict:
    """The numbers of a temporal run (a record's, or recomputed) that follow from its
    stored fields, h on the line x = 0; a decayed run's late rate too."""
    out = {"linear.rate": run["linear"]["rate"], "landau.lambda0": run["landau"]["lambda0"],
           "landau.c": run["landau"]["c"],
           **{f"t_first_below.{k}": v for k, v in run["history"]["t_first_below"].items()}}
    if run.get("decay"):
        out["decay.rate"] = run["decay"]["rate"]
    return out


def _box_rate(attrs: dict, Ly: float, cache: dict) -> float:
    """The exact λ of the box's mode (``fullmodel.stability``) for a run's parameters."""
    physics = Physics.from_dict({k.split(".", 1)[1]: v for k, v in attrs.items()
                                 if k.startswith("physics.")})
    key = (json.dumps(physics.to_dict(), sort_keys=True), float(attrs["inlet.J0"]), Ly)
    if key not in cache:
        layer = exact_stability.layer_for(physics, J0=float(attrs["inlet.J0"]))
        cache[key] = float(exact_stability.transverse_growth(layer, [2 * np.pi / Ly])[0])
    return cache[key]


def temporal_record(path, cache: dict | None = None) -> dict:
    """One stored temporal record (``benchmarks/saturation_temporal.py --store-fields``):
    per run, the mode's growth (linear rate, λ0 + c a²) and the thinning times recomputed
    from ``NAME_fields.h5`` and checked against ``NAME.json``, the box's exact λ
    recomputed (``fullmodel.stability``).  The fates and end times are the record's (the
    runs' summaries are not in the fields file), as is the reduced model's run.  Raises
    ValueError for a file that is not such a record, or whose numbers do not follow from
    its fields."""
    cache = {} if cache is None else cache
    record_path = study_folder(path)
    if not record_path.is_file():
        raise ValueError(f"{record_path}: missing (made by benchmarks/saturation_temporal.py "
                         f"--store-fields --record NAME)")
    record = json.loads(record_path.read_text())
    if record.get("benchmark") != "saturation_temporal" or not record.get("fields"):
        raise ValueError(f"{record_path}: not a temporal record with stored fields (made by "
                         f"benchmarks/saturation_temporal.py --store-fields)")
    fields_path = record_path.parent / record["fields"]
    if not fields_path.is_file():
        raise ValueError(f"{fields_path}: missing (the fields of {record_path.name})")
    worst, where, compared, studies = 0.0, None, 0, []
    with h5py.File(fields_path, "r") as f:
        for st in record["studies"]:
            if not st["runs"]:
                continue
            runs = []
            for run in st["runs"]:
                if run["folder"] not in f:
                    raise ValueError(f"{fields_path}: no run {run['folder']!r}, which "
                                     f"{record_path.name} lists")
                rec = temporal_stats.record_from_fields(f[run["folder"]])
                growth = temporal_stats.growth_statistics(rec)
                decay = (temporal_stats.late_decay(rec.t, growth["mode_amplitude_over_h0"])
                         if run.get("decay") else None)
                now = _temporal_numbers({"linear": growth["linear"], "landau": growth["landau"],
                                         "history": {"t_first_below":
                                                     temporal_stats.thinning_times(rec)},
                                         "decay": decay})
                stored = _temporal_numbers(run)
                # c against its part of the rate, c a² at the fit's largest amplitude vs λ0: a
                # small c (Gn = 0) moves by 2e-3 of itself with the float32 fields
                fit = growth["landau"]
                c_scale = (abs(fit["lambda0"]) / fit["amplitude_range"][1] ** 2
                           if fit.get("lambda0") is not None else 0.0)
                for key in stored:
                    a, b = now[key], stored[key]
                    floor = c_scale if key == "landau.c" else 1e-12
                    rel = (0.0 if a is None and b is None else math.inf if a is None or b is None
                           else abs(a - b) / max(abs(a), abs(b), floor))
                    compared += 1
                    if rel > worst:
                        worst, where = rel, f"{run['folder']}: {key}"
                exact = _box_rate(rec.params, rec.Ly, cache)
                hist = run["history"]
                decay = now.get("decay.rate")
                h_min = rec.h.min(axis=(1, 2)) / rec.h0
                runs.append({
                    "folder": run["folder"], "ny": run["ny"], "dy": run["dy"],
                    "exact_rate": exact, "exact_rate_stored": run["exact_rate"],
                    "linear_rate": now["linear.rate"], "lambda0": now["landau.lambda0"],
                    "landau_c": now["landau.c"],
                    "a_nonlinear": growth["landau"].get("a_nonlinear"),
                    "linear_rate_error": None if now["linear.rate"] is None
                    else now["linear.rate"] / exact - 1,
                    "lambda0_error": None if now["landau.lambda0"] is None
                    else now["landau.lambda0"] / exact - 1,
                    "decay_rate": decay,
                    "decay_rate_error": None if decay is None else decay / exact - 1,
                    "t_first_below": {k.removeprefix("t_first_below."): v
                                      for k, v in now.items() if k.startswith("t_first")},
                    "fate": hist["fate"], "t_end": hist["t_end"], "status": hist["status"],
                    "h_max_over_h0_end": hist["h_max_over_h0_end"],
                    "t": rec.t, "h_min_over_h0": h_min})
            levels = list(runs[0]["t_first_below"])
            attrs = f[st["runs"][0]["folder"]].attrs
            red = st.get("reduced_model") or {}
            studies.append({
                "Gn": st["theory"]["Gn"], "J0": float(attrs["inlet.J0"]),
                "amplitude": st["amplitude"], "Ly": float(attrs["mesh.Ly"]),
                "h0": float(attrs["h0"]), "box_rate": runs[0]["exact_rate"], "runs": runs,
                "convergence": {level: temporal_stats.convergence(
                    [r["dy"] for r in runs], [r["t_first_below"][level] for r in runs])
                    for level in levels},
                "reduced_model": {k: red.get(k) for k in ("fate", "t_fate", "exact_rate")}
                | {"landau_c": (red.get("landau") or {}).get("c")}})
    if worst > STUDY_CONSISTENCY:
        raise ValueError(f"{record_path}: does not follow from its {fields_path.name} "
                         f"({where}: relative difference {worst:.2g}); remake the record")
    return {"record": str(path), "label": record_path.stem,
            "sha256": {record_path.name: sha256(record_path), fields_path.name:
                       sha256(fields_path)},
            "fields": str(fields_path.relative_to(record_path.parent)),
            "case": record["case"], "floor_over_h0": record["floor_over_h0"],
            "consistency": {"largest_relative_difference": worst, "where": where,
                            "compared": compared},
            "studies": studies}


def saturation(cfg: ReportConfig, comm=MPI.COMM_WORLD) -> dict:
    result, error = None, None
    if comm.rank == 0:  # reading files: one process
        try:
            cache = {}
            result = {"studies": [saturation_study(p) for p in cfg.saturation.studies],
                      "temporal": [temporal_record(p, cache) for p in cfg.saturation.temporal]}
        except (OSError, ValueError, KeyError) as exc:
            error = f"{type(exc).__name__}: {exc}"
    result, error = comm.bcast((result, error), root=0)
    if error:
        raise RuntimeError(f"the saturation section: {error}")
    return result


# --- driver --------------------------------------------------------------------------------

def compute_all(cfg: ReportConfig, out_dir, sections=SECTIONS, comm=MPI.COMM_WORLD) -> list:
    """Run ``sections`` and write ``OUT/data/<section>.json`` (rank 0)."""
    out_dir = pathlib.Path(out_dir)
    data = out_dir / "data"
    if comm.rank == 0:
        data.mkdir(parents=True, exist_ok=True)
        (out_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=1))
    comm.Barrier()
    written = []
    for name in sections:
        t0 = time.perf_counter()
        log.info("report section %s ...", name)
        if name == "columns":
            result = columns(cfg, comm)
        elif name == "coefficients":
            result = coefficients(cfg, comm)
        elif name == "growth":
            result = growth(cfg, comm)
        elif name == "spatial":
            result = spatial(cfg, out_dir, comm)
        elif name == "chute":
            result = chute(cfg, out_dir, comm)
        elif name == "saturation":
            result = saturation(cfg, comm)
        else:
            raise ValueError(f"unknown section {name!r}; sections: {', '.join(SECTIONS)}")
        wall = time.perf_counter() - t0
        log.info("report section %s done in %.1f s", name, wall)
        if comm.rank == 0:
            path = data / f"{name}.json"
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json_dumps({"section": name, "format": FORMAT,
                                       "config": cfg.to_dict(),
                                       "ranks": comm.size, "wall_s": wall, "result": result},
                                      default=str))
            tmp.replace(path)
            written.append(path)
        comm.Barrier()
    return written

