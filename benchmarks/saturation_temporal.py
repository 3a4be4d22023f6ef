r"""Do x-uniform stripes saturate?  The temporal problem at several Gn and meshes (#12).

    python benchmarks/saturation_temporal.py [CASE.toml] [--gn G ...] [--ny N ...] \
        [--amplitude A ...] [--ly L] [--e-foldings E] [--t-end-max T | --t-end T] \
        [--output DIR] [--note TEXT] [--from-runs] [--overwrite] [--record NAME] \
        [--store-fields] [--short]

The far field of a pattern chute is a set of x-uniform stripes; the same stripes grow
in time, without an inlet, in a layer periodic in x and y (``mesh.ends = "periodic"``,
case ``benchmarks/saturation/temporal.toml``: the report's point, Lx = 4, nx = 2, four
layers).  For each Gn the box is one exact most-unstable wavelength wide
(Ly = 2π/ky_max, ``fullmodel.stability``), the layer starts from h0 (1 + a cos 2πy/Ly),
and the run goes on until t_end = E/λ_max (capped by ``--t-end-max``) or until the
thinnest point reaches the floor 0.05 h0.  Per run (``comparison.temporal``): the
mode's growth rate against its amplitude and the fit λ0 + c a² (λ0 against the exact
λ(ky), the sign of c); h_min, h_max and rms_y(δh) against t; the fate (ruptured,
decayed, saturated, growing), when, and when h_min reached 0.5, 0.2, 0.1 h0; a decaying
box's rate; the trough's shape at the end; the 2Δy content (the mesh's own mode).  Per
study, over the meshes (ny refined by 2): the convergence of those times, or of the
saturated rms; and the reduced model in the same box from the same perturbation.
``--ly`` and ``--t-end`` run a box where no mode grows (beyond the band's edge: is the
layer stable to finite perturbations?), ``--amplitude`` several perturbations.

Writes ``temporal.json`` and ``temporal.png`` (``--record NAME``: NAME.json, NAME.png);
run folders go to DIR/gn<G>[_a<a>][_ly<L>]_ny<N> (one process each: the runs are small;
start two calls with different ``--gn`` into one DIR to use two cores, then one
``--from-runs`` call with all of them for the record; it leaves out, and lists, the
combinations that have no finished run).
``--short``: one Gn, two coarse meshes, a short t_end (seconds, CI): the pipeline, not
the physics.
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
from comparison import saturation, temporal
from comparison.parameters import thin_layer_params
from fullmodel import stability
from fullmodel.case import Case, load_case
from fullmodel.output import write_atomic
from fullmodel.runner import run_case
from thinlayer import stability as thin_stability
from thinlayer.steady import stable_uniform_state

HERE = pathlib.Path(__file__).resolve().parent
DEFAULT_CASE = HERE / "saturation" / "temporal.toml"
DEFAULT_GN = (0.0, 0.35, 0.6, 0.8)
DEFAULT_NY = (10, 20, 40)
DEFAULT_AMPLITUDE = 0.01
REDUCED_NY = 64  # the reduced model's Fourier modes across the box (dt 0.125)
SHORT = {"gn": [0.35], "ny": [6, 12], "t_end": 60.0}


def theory(case: Case, Gn: float, Ly: float | None = None) -> dict:
    """The exact linear theory at this Gn: ky_max, λ_max, the band, and the box (one
    most-unstable wavelength wide, or ``Ly``) with its mode's rate."""
    d = case.to_dict()
    d["physics"]["Gn"] = Gn
    physics = Case.from_dict(d).physics
    layer = stability.layer_for(physics, J0=case.inlet.J0)
    band = stability.transverse_band(layer)
    if Ly is None and band["ky_max"] is not None:  # without a band the caller gives --ly
        Ly = 2 * np.pi / band["ky_max"]
    box_rate = None if Ly is None else float(stability.transverse_growth(
        layer, [2 * np.pi / Ly])[0])
    return {"Gn": Gn, "h0": layer.base.h0, "A0": layer.base.A,
            "B": stability.longwave_B(layer), "ky_max": band["ky_max"],
            "growth_max": band["growth_max"], "ky_band": band["ky_band"],
            "Ly": Ly, "box_rate": box_rate}


def run_folder(out: pathlib.Path, Gn: float, ny: int, amplitude: float = DEFAULT_AMPLITUDE,
               Ly: float | None = None) -> pathlib.Path:
    tags = ([] if amplitude == DEFAULT_AMPLITUDE else [f"a{amplitude:g}"]) + (
        [] if Ly is None else [f"ly{Ly:g}"])
    return out / "_".join([f"gn{Gn:g}", *tags, f"ny{ny}"])


def t_end_for(th: dict, args) -> float:
    """--t-end, or E e-foldings of the fastest mode capped by --t-end-max."""
    return args.t_end if args.t_end else min(args.t_end_max, args.e_foldings / th["growth_max"])


def case_for(base: Case, th: dict, ny: int, amplitude: float, args, folder) -> Case:
    d = base.to_dict()
    d["physics"]["Gn"] = th["Gn"]
    d["mesh"] |= {"Ly": th["Ly"], "ny": ny}
    d["initial"]["amplitude"] = amplitude
    d["time"]["t_end"] = t_end_for(th, args)
    d["output"]["directory"] = str(folder)
    return Case.from_dict(d)


def analyse(folder: pathlib.Path, th: dict) -> dict:
    rec = saturation.load_fullmodel(folder)
    growth = temporal.growth_statistics(rec)
    linear, landau = growth["linear"], growth["landau"]
    amplitude = growth["mode_amplitude_over_h0"] * rec.h0
    exact = float(stability.transverse_growth(
        stability.layer_for(Case.from_toml(folder / "case.toml").physics,
                            J0=float(rec.params["inlet.J0"])),
        [2 * np.pi / rec.Ly])[0])
    hist = temporal.history(rec)
    decay = None
    if hist["fate"] == "decayed":  # the linear decay of a linearly stable box, late on
        decay = temporal.late_decay(rec.t, amplitude)
        decay["relative_error"] = decay["rate"] / exact - 1
    scale = saturation.grid_scale(rec)
    h = rec.h[:, :, 0]
    ny = h.shape[1]
    nyquist = np.abs(np.fft.rfft(h, axis=1)[:, ny // 2]) / ny / rec.h0 if ny % 2 == 0 \
        else np.zeros(rec.t.size)
    return {"ny": ny, "dy": rec.Ly / ny, "exact_rate": exact,
            "linear": linear | {"relative_error": None if linear["rate"] is None
                                else linear["rate"] / exact - 1},
            "amplitude_rates": growth["amplitude_rates"],
            "landau": landau | {"lambda0_relative_error": None if landau["lambda0"] is None
                                else landau["lambda0"] / exact - 1},
            "history": hist, "decay": decay, "trough_end": temporal.trough(rec),
            "grid_scale": {"t": rec.t, "nyquist_amplitude_over_h0": nyquist,
                           "max_short_mode_amplitude": scale.get("max_short_mode_amplitude"),
                           "max_second_difference_y": scale["max_second_difference_y"]},
            "mode_amplitude_over_h0": growth["mode_amplitude_over_h0"]}


def reduced(base: Case, th: dict, amplitude: float, args) -> dict:
    """The reduced model in the same box from the same relative perturbation (its own
    uniform state carrying J0; it has no Gn term, so at Gn > 0 it is the Gn = 0 model)."""
    p = base.physics
    thin = thin_layer_params(delta0=p.delta0, beta=p.beta, G=p.G, eta=p.eta,
                             alpha_y=p.alpha_y, J0=base.inlet.J0)
    run = temporal.reduced_model_run(thin, th["Ly"], REDUCED_NY, amplitude, t_end_for(th, args))
    amplitude_t = temporal.mode_amplitude(run["h_over_h0"])
    fit = temporal.landau_fit(temporal.amplitude_rates(run["t"], amplitude_t, 1.0))
    exact = float(thin_stability.growth_rates(
        thin, stable_uniform_state(thin), 0.0, 2 * np.pi / th["Ly"])[0].real)
    fields = {k: run.pop(k) for k in ("h_over_h0", "A_over_A0")}  # the record keeps lines
    return run | {"Gn_term": "none (the paper's model)", "landau": fit, "exact_rate": exact,
                  "mode_amplitude": amplitude_t,
                  "h_min_over_h0": fields["h_over_h0"].min(axis=1) if len(run["t"]) else [],
                  "h_max_over_h0": fields["h_over_h0"].max(axis=1) if len(run["t"]) else []}


def store_fields(out: pathlib.Path, stem: str, folders: list[pathlib.Path]) -> pathlib.Path:
    """The runs' surface on the line x = 0 (the states are x-uniform: ``x_nonuniformity``
    in the record), h(t, y) and A(t, y) in float32, gzip, one group per run with its
    case's parameters as attributes: the data of the record, without the run folders."""
    import h5py

    path = out / f"{stem}_fields.h5"
    tmp = path.with_suffix(".h5.tmp")
    with h5py.File(tmp, "w") as f:
        for folder in folders:
            rec = saturation.load_fullmodel(folder)
            g = f.create_group(folder.name)
            g.create_dataset("t", data=rec.t)
            g.create_dataset("y", data=rec.y)
            for name in ("h", "A"):
                g.create_dataset(name, data=getattr(rec, name)[:, :, 0].astype(np.float32),
                                 compression="gzip", compression_opts=6)
            g.attrs.update({k: v for k, v in rec.params.items()
                            if isinstance(v, (int, float, str, np.number))})
            g.attrs["h0"], g.attrs["A0"] = rec.h0, rec.A0
    os.replace(tmp, path)
    return path


def across_meshes(runs: list[dict]) -> dict:
    """The fates and, over the meshes refined by 2, the rupture time's or the saturated
    rms's convergence."""
    fates = [r["history"]["fate"] for r in runs]
    out = {"ny": [r["ny"] for r in runs], "fates": fates}
    dys = [r["dy"] for r in runs]
    if all(f == "ruptured" for f in fates):
        out["rupture_time"] = temporal.convergence(dys, [r["history"]["t_end"] for r in runs])
    for level in temporal.THINNING_LEVELS:
        times = [r["history"]["t_first_below"][f"{level:g}"] for r in runs]
        if all(t is not None for t in times):
            out[f"t_first_below_{level:g}"] = temporal.convergence(dys, times)
    if all(f == "saturated" for f in fates):
        out["saturated_rms"] = temporal.convergence(
            dys, [r["history"]["rms_over_h0_end"] for r in runs])
    out["linear_rate_error"] = [r["linear"]["relative_error"] for r in runs]
    out["lambda0_error"] = [r["landau"]["lambda0_relative_error"] for r in runs]
    out["landau_c"] = [r["landau"]["c"] for r in runs]
    return out


def draw(record: dict, out: pathlib.Path, stem: str = "temporal") -> pathlib.Path:
    from matplotlib.figure import Figure

    studies = [st for st in record["studies"] if st["runs"]]
    fig = Figure(figsize=(13, 3.2 * len(studies)))
    axes = fig.subplots(len(studies), 3, squeeze=False)
    for row, st in zip(axes, studies, strict=True):
        th = st["theory"]
        for r in st["runs"]:
            hst = r["history"]
            label = f"ny = {r['ny']} ({hst['fate']} at t = {hst['t_end']:.4g})"
            row[0].plot(hst["t"], hst["h_min_over_h0"], label=label)
            row[1].semilogy(hst["t"], hst["rms_over_h0"], label=f"ny = {r['ny']}")
            tr = r["trough_end"]
            y = (np.arange(tr["profile_over_h0"].size) + 0.5) / tr["profile_over_h0"].size
            row[2].plot(y, tr["profile_over_h0"], ".-", ms=3,
                        label=f"ny = {r['ny']}, t = {tr['t']:.4g}")
        row[0].axhline(record["floor_over_h0"], color="k", lw=0.6, ls=":")
        row[0].set_ylabel("h_min / h0")
        row[0].set_title(f"Gn = {th['Gn']:g}, a = {st['amplitude']:g}: Ly = {th['Ly']:.4g}, "
                         f"box rate {th['box_rate']:.3g}", fontsize=9)
        row[0].legend(fontsize=7)
        row[1].set_ylabel("rms_y(δh) / h0")
        row[1].legend(fontsize=7)
        row[2].set_ylabel("h / h0 at the end (trough centred)")
        row[2].legend(fontsize=7)
        for ax in row[:2]:
            ax.set_xlabel("t")
        row[2].set_xlabel("y / Ly")
    fig.tight_layout()
    path = out / f"{stem}.png"
    fig.savefig(path, dpi=100)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", nargs="?", default=str(DEFAULT_CASE))
    ap.add_argument("--gn", type=float, nargs="+", default=list(DEFAULT_GN))
    ap.add_argument("--ny", type=int, nargs="+", default=list(DEFAULT_NY))
    ap.add_argument("--amplitude", type=float, nargs="+", default=[DEFAULT_AMPLITUDE],
                    help="initial amplitudes a of the mode, relative to h0 (one study each)")
    ap.add_argument("--ly", type=float, help="box width instead of 2π/ky_max (needed "
                    "where no band is unstable: the subcritical test beyond its edge)")
    ap.add_argument("--e-foldings", type=float, default=12.0,
                    help="t_end = E / λ_max (default 12)")
    ap.add_argument("--t-end-max", type=float, default=6000.0)
    ap.add_argument("--t-end", type=float, help="one t_end for every Gn instead")
    add_output_option(ap, "folder of the study", default="saturation-temporal")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    ap.add_argument("--from-runs", action="store_true",
                    help="analyse the run folders made before instead of running")
    ap.add_argument("--overwrite", action="store_true",
                    help="run again the runs that finished before")
    ap.add_argument("--record", default="temporal",
                    help="stem of the JSON and PNG written in the output folder")
    ap.add_argument("--store-fields", action="store_true",
                    help="also write NAME_fields.h5: h and A against (t, y) of every run")
    ap.add_argument("--short", action="store_true")
    args = ap.parse_args(argv)
    if args.short:
        args.gn, args.ny, args.t_end = SHORT["gn"], SHORT["ny"], SHORT["t_end"]
    bad = ([n for n in args.ny if n < 4 or n % 2] + [g for g in args.gn if g < 0]
           + [a for a in args.amplitude if not 0 < a < 0.5])
    if bad or (args.ly is not None and args.ly <= 0):
        print(f"error: ny must be even and ≥ 4, Gn ≥ 0, 0 < amplitude < 0.5, Ly > 0: "
              f"{bad or args.ly}", file=sys.stderr)
        return 2
    comm = MPI.COMM_SELF  # small runs, one process each
    out = pathlib.Path(args.output)
    base = load_case(args.case)
    if base.mesh.ends != "periodic" or base.initial.h0 != 0:
        print(f"error: {args.case}: the study needs mesh.ends = 'periodic' and "
              "initial.h0 = 0 (the layer carrying inlet.J0, whose linear theory it uses)",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    record = {"benchmark": "saturation_temporal", "case_file": args.case,
              "short": args.short, "note": args.note, "from_runs": args.from_runs,
              "load_average_at_start": [round(x, 2) for x in os.getloadavg()],
              "case": base.to_dict(), "amplitudes": args.amplitude, "Ly": args.ly,
              "floor_over_h0": base.time.h_min_factor, "studies": [], "left_out": []}
    for Gn in args.gn:
        th = theory(base, Gn, args.ly)
        if th["Ly"] is None or (th["growth_max"] <= 0 and not args.t_end):
            print(f"Gn = {Gn:g}: no unstable transverse band; give --ly and --t-end to run "
                  "it (skipped)", flush=True)
            record["studies"].append({"theory": th, "amplitude": None, "runs": []})
            continue
        for amplitude in args.amplitude:
            runs = []
            for ny in sorted(args.ny):
                folder = run_folder(out, Gn, ny, amplitude, args.ly)
                case = case_for(base, th, ny, amplitude, args, folder)
                info = {"t_end_asked": case.time.t_end, "folder": folder.name}
                done = (folder / "summary.json").is_file()
                if args.from_runs and not done:
                    print(f"Gn = {Gn:g}, a = {amplitude:g}, ny = {ny}: no finished run in "
                          f"{folder}; left out", flush=True)
                    record["left_out"].append(folder.name)
                    continue
                if not args.from_runs and (args.overwrite or not done):
                    t1 = time.perf_counter()
                    code, summary, error = run_case(case, overwrite=True, comm=comm)
                    write_atomic(folder / "summary.json", json_dumps(
                        (summary or {}) | {"exit_code": code, "error": error}, indent=1))
                    info["wall_s"] = time.perf_counter() - t1
                run = info | analyse(folder, th)
                hst = run["history"]
                print(f"Gn = {Gn:g}, a = {amplitude:g}, ny = {ny}: {hst['fate']} at t = "
                      f"{hst['t_end']:.5g}; rms {hst['rms_over_h0_end']:.3g}, h_min "
                      f"{hst['h_min_over_h0_end']:.3g}; λ0 error "
                      f"{run['landau']['lambda0_relative_error']}, c {run['landau']['c']}",
                      flush=True)
                runs.append(run)
            if not runs:
                continue
            record["studies"].append({"theory": th, "amplitude": amplitude, "runs": runs,
                                      "across_meshes": across_meshes(runs),
                                      "reduced_model": reduced(base, th, amplitude, args)})
    record["wall_s"] = time.perf_counter() - t0
    record["load_average_at_end"] = [round(x, 2) for x in os.getloadavg()]
    out.mkdir(parents=True, exist_ok=True)
    record["figure"] = draw(record, out, args.record).name
    if args.store_fields:
        folders = [out / r["folder"] for st in record["studies"] for r in st["runs"]]
        record["fields"] = store_fields(out, args.record, folders).name
    write_atomic(out / f"{args.record}.json", json_dumps(record, indent=1))
    print(json_dumps([{"theory": s["theory"], "across_meshes": s.get("across_meshes")}
                      for s in record["studies"]], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
