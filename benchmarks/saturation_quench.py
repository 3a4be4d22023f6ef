"""Quench runs of the saturation study (#12): a grown pattern continued with other physics
(the normal-gravity term Gn switched on), set beside the run it was taken from.

    python benchmarks/saturation_quench.py --reference RUN0 --quench RUN1 [RUN2 ...] \\
        --t-from T --output DIR

Each run folder is a full-model run (``series.h5``); the reference is the run the
quenches restarted from.  For every record at t >= T: the thinnest and thickest points
of the chute (h_min/h0 and where it is, h_max/h0), and at the far station (x = 0.9 Lx)
the rms and mean of h/h0 and the deepest trough, and the largest amplitude of the
transverse modes shorter than 3 dy (how much of h the mesh shapes; ``--short-wavelength``
sets one length for runs on different meshes).  The troughs' rate
d(h_min/h0)/dt is fitted over each run's last half.  Writes ``quench.json`` (every
array, each run's Gn and case) and ``quench.png``; there is no ``--short``: it only
reads runs.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

from common.cli import add_output_option
from common.serialize import json_dumps
from comparison.saturation import FAR_STATION, grid_scale, load_fullmodel


def far_profile(rec, k: int) -> dict:
    """The far station's h(y)/h0 of record ``k``."""
    return {"t": float(rec.t[k]), "y": rec.y,
            "h_over_h0": rec.h[k, :, rec.station(FAR_STATION)] / rec.h0}


def history(rec, t_from: float, short_wavelength: float | None = None) -> dict:
    """The quench statistics of one run's record (see the module docstring); the short
    modes are those below ``short_wavelength`` (default: 3 dy of the run's own grid; give
    one length to compare meshes on the same band)."""
    keep = rec.t >= t_from - 1e-9
    dy = float(rec.y[1] - rec.y[0])
    if keep.sum() < 2:
        raise ValueError(f"{rec.directory}: fewer than two records at t >= {t_from:g}")
    t, h = rec.t[keep], rec.h[keep] / rec.h0
    far = h[:, :, rec.station(FAR_STATION)]
    h_min = h.min(axis=(1, 2))
    where = [np.unravel_index(np.argmin(frame), frame.shape) for frame in h]
    half = t >= t[0] + 0.5 * (t[-1] - t[0])
    slope = float(np.polyfit(t[half], h_min[half], 1)[0]) if half.sum() >= 2 else None
    return {"directory": str(rec.directory), "Gn": float(rec.params.get("physics.Gn", 0.0)),
            "h0": rec.h0, "t": t, "h_min_over_h0": h_min,
            "h_min_x": np.array([rec.x[j] for _, j in where]),
            "h_min_y": np.array([rec.y[i] for i, _ in where]),
            "h_max_over_h0": h.max(axis=(1, 2)),
            "far_rms_over_h0": far.std(axis=1), "far_mean_over_h0": far.mean(axis=1),
            "far_trough_over_h0": far.min(axis=1),
            # modes shorter than 3 dy (comparison.saturation.grid_scale): the mesh's share
            "short_wavelength": 3 * dy if short_wavelength is None else short_wavelength,
            "short_mode_amplitude_over_h0": grid_scale(
                rec, (3 * dy if short_wavelength is None else short_wavelength) / dy
            )["max_short_mode_amplitude"][keep] if rec.periodic else None,
            "h_min_rate_last_half": slope,
            "far_profile_last": far_profile(rec, len(rec.t) - 1),
            "case": {k: v for k, v in rec.params.items() if k.split(".")[0] in
                     ("mesh", "physics", "inlet", "time", "solver")}}


def draw(result: dict, path) -> None:
    from matplotlib.figure import Figure  # pyplot-free: no backend chosen here

    runs = [("reference", result["reference"])] + [
        (f"quench {k + 1}", q) for k, q in enumerate(result["quenches"])]
    fig = Figure(figsize=(14, 4))
    axes = fig.subplots(1, 3)
    for label, r in runs:
        name = f"{label}: Gn = {r['Gn']:g}, ny = {r['case'].get('mesh.ny')}"
        line, = axes[0].plot(r["t"], r["h_min_over_h0"], label=f"{name}, h_min")
        axes[0].plot(r["t"], r["far_trough_over_h0"], ":", color=line.get_color())
        axes[0].plot(r["t"], r["h_max_over_h0"], "--", color=line.get_color())
        axes[1].plot(r["t"], r["far_rms_over_h0"], color=line.get_color(), label=name)
        axes[1].plot(r["t"], r["far_mean_over_h0"] - 1, "--", color=line.get_color())
        if r.get("short_mode_amplitude_over_h0") is not None:
            axes[1].plot(r["t"], r["short_mode_amplitude_over_h0"], ":",
                         color=line.get_color())
        p = r["far_profile_last"]
        axes[2].plot(p["y"], p["h_over_h0"], color=line.get_color(),
                     label=f"{name}, t = {p['t']:.1f}")
    ref_then = result["reference_at_quench_end"]  # drawn unless it is the last record
    if ref_then["t"] != result["reference"]["far_profile_last"]["t"]:
        axes[2].plot(ref_then["y"], ref_then["h_over_h0"], "k:",
                     label=f"reference, t = {ref_then['t']:.1f}")
    axes[0].set(xlabel="t", ylabel="h / h0", yscale="log",
                title="thinnest (solid), far trough (dotted), thickest (dashed)")
    axes[1].set(xlabel="t", ylabel="far station",
                title="far rms δh/h0 (solid), far mean h/h0 - 1 (dashed),\n"
                      "largest short transverse mode (dotted)")
    axes[2].set(xlabel="y", ylabel="h / h0", title="far station h(y), last record")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="benchmarks/saturation_quench.py",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", required=True, help="the run the quenches restarted from")
    ap.add_argument("--quench", nargs="+", required=True, help="the quench run folders")
    ap.add_argument("--t-from", type=float, required=True, help="the quenches' start time")
    ap.add_argument("--short-wavelength", type=float,
                    help="transverse wavelength below which modes count as the mesh's "
                    "(default: 3 dy of each run's grid; one length compares meshes)")
    add_output_option(ap, "results folder (quench.json, quench.png)", old=(), required=True)
    args = ap.parse_args(argv)
    try:
        ref_rec = load_fullmodel(args.reference)
        reference = history(ref_rec, args.t_from, args.short_wavelength)
        quenches = [history(load_fullmodel(q), args.t_from, args.short_wavelength)
                    for q in args.quench]
    except (OSError, ValueError, KeyError) as exc:
        print(f"{ap.prog}: {exc}", file=sys.stderr)
        return 2
    end = max(float(q["t"][-1]) for q in quenches)
    nearest = int(np.argmin(np.abs(ref_rec.t - end)))
    result = {"t_from": args.t_from, "reference": reference, "quenches": quenches,
              "reference_at_quench_end": far_profile(ref_rec, nearest)}
    out = pathlib.Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    (out / "quench.json").write_text(json_dumps(result, indent=1) + "\n")
    draw(result, out / "quench.png")
    for label, r in [("reference", reference)] + [(f"quench {k + 1}", q)
                                                  for k, q in enumerate(quenches)]:
        rate = r["h_min_rate_last_half"]
        print(f"{label} (Gn = {r['Gn']:g}): t {r['t'][0]:.1f}-{r['t'][-1]:.1f}, h_min/h0 "
              f"{r['h_min_over_h0'][0]:.3f} -> {r['h_min_over_h0'][-1]:.3f} (rate last half "
              f"{'-' if rate is None else f'{rate:.4g}'}), h_max/h0 -> "
              f"{r['h_max_over_h0'][-1]:.3f}, "
              f"far rms {r['far_rms_over_h0'][-1]:.3f}, far mean {r['far_mean_over_h0'][-1]:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
