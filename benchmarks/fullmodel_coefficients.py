"""The validation tables of the full model against the thin-layer theory.

    python benchmarks/fullmodel_coefficients.py [--short] [--output DIR]
    mpirun -n 2 .venv/bin/python benchmarks/fullmodel_coefficients.py   # same numbers

Writes ``fullmodel_coefficients.json`` (every number, with the ranks and mesh
sizes that made it) and ``fullmodel_coefficients.md`` (the tables) to ``--output``
(default ``benchmarks/results``).  ``--short`` uses coarse meshes (seconds).
Full mode takes about a minute on 2 cores.
"""

import argparse
import json
import pathlib
import sys
import time

from mpi4py import MPI

from common.cli import add_output_option
from comparison.validation import alpha_table, column_sweep, mu_convergence


def markdown(result) -> str:
    lines = ["# Full model against the thin-layer theory", "",
             f"ranks: {result['ranks']}, mode: {result['mode']}, {result['seconds']:.1f} s", "",
             "## μ = ⟨Jx⟩/(h³A), exact ansatz, flat layer (units G/η)", "",
             "| nz | μ measured | error | rate |", "|---|---|---|---|"]
    mu = result["mu"]
    rates = [None] + mu["rate"]
    for nz, v, e, r in zip(mu["nz"], mu["value"], mu["error"], rates, strict=False):
        lines.append(f"| {nz} | {v:.9f} | {e:.2e} | {'' if r is None else f'{r:.2f}'} |")
    lines += ["", f"thin-layer integral μ = {mu['thin_layer']:.9f}", "",
              "## α2 and α1 (units αy/η), long-wave limits", "",
              "| coefficient | mesh | by k " + str(result["alpha"]["k"]) + " | k → 0 | expected |",
              "|---|---|---|---|---|"]
    al = result["alpha"]
    for name in ("alpha2", "alpha1/paper", "alpha1/traction_free"):
        for mesh, row in al[name]["by_mesh"].items():
            ks = ", ".join(f"{v:.5f}" for v in row["by_k"])
            lines.append(f"| {name} | {mesh} | {ks} | {row['long_wave_limit']:.5f} | "
                         f"{al['expected'][name]:.5f} |")
    lines += ["", al["expected_note"], "",
              "## Flat-layer columns: full model against the reduced cubic", "",
              "| δ | h/h_c | branch | A full | A reduced | misfit | Jx/(h³A)/μ - 1 |",
              "|---|---|---|---|---|---|---|"]
    for r in result["columns"]["rows"]:
        if "error" in r:
            lines.append(f"| {r['delta']} | {r['h_over_hc']} | {r['branch']} | — | — | "
                         f"no fluidized column | |")
            continue
        red = "—" if r["A_reduced"] is None else f"{r['A_reduced']:.4f}"
        lines.append(f"| {r['delta']} | {r['h_over_hc']} | {r['branch']} | {r['A_full']:.4f} | "
                     f"{red} | {r['ansatz_misfit']:.2e} | {r['flux_ratio_deviation']:+.2e} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--short", action="store_true", help="coarse meshes (CI)")
    add_output_option(parser, "output directory", default="benchmarks/results")
    args = parser.parse_args(argv)
    comm = MPI.COMM_WORLD
    t0 = time.perf_counter()
    if args.short:
        result = {"mu": mu_convergence((4, 8, 16), comm=comm),
                  "alpha": alpha_table((0.2, 0.1), ((2, 8), (4, 16)), comm=comm),
                  "columns": column_sweep((1.5,), (1.2, 2.0), (0.95, 0.99), n=32)}
    else:
        result = {"mu": mu_convergence(comm=comm), "alpha": alpha_table(comm=comm),
                  "columns": column_sweep()}
    result |= {"ranks": comm.size, "mode": "short" if args.short else "full",
               "seconds": time.perf_counter() - t0}
    if comm.rank == 0:
        out = pathlib.Path(args.output)
        out.mkdir(parents=True, exist_ok=True)
        (out / "fullmodel_coefficients.json").write_text(json.dumps(result, indent=1))
        (out / "fullmodel_coefficients.md").write_text(markdown(result))
        print(markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
