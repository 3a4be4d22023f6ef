r"""Parallel efficiency of the Stokes solve from 1 to 2 ranks, in interleaved runs.

The machine's memory bandwidth drifts within the hour (VecAXPY on 2 ranks measured
64-128 GB/s), and the iterative Stokes solve is bandwidth-bound, so one pair of runs an
hour apart says more about the machine than about the solver.  This driver runs
``benchmarks/stokes_solver.py`` (one method, ``--sizes``) alternately on 1 and 2 ranks,
``--pairs`` times, reversing the order in every other pair (1, 2, 2, 1, 1, 2, …) so
that a slow drift does not favour either count, and records per pair and size

- the efficiency ``t_solve(1) / (2 t_solve(2))`` of the solve and of set-up + solve,
- the iterations on 1 and 2 ranks,
- the efficiency of one product with the operator (``efficiency_matvec``: what a solve
  made of such products would reach on the machine in that pair),
- the VecAXPY bandwidth each run measured, and their ratio (the speed-up a purely
  bandwidth-bound code could reach in that pair),

and the median, minimum and maximum over the pairs.  Each run's own JSON is kept next
to the summary (``runs/``).

    python benchmarks/stokes_efficiency.py \
        --output benchmarks/results/stokes_solver_efficiency_interleaved.json
    python benchmarks/stokes_efficiency.py --short --output /tmp/e.json   # CI: seconds

Runs ``mpirun`` itself: start it with plain ``python``, not under ``mpirun``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import statistics
import subprocess
import sys
import time

from common.cli import add_output_option

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCHEMA = "stokes_efficiency/1"
RANKS = (1, 2)


def run_order(pairs: int) -> list[int]:
    """1, 2, 2, 1, 1, 2, …: every other pair reversed."""
    order: list[int] = []
    for k in range(pairs):
        order += list(RANKS if k % 2 == 0 else RANKS[::-1])
    return order


def run_benchmark(ranks: int, out: pathlib.Path, args) -> dict:
    cmd = ["mpirun", "-n", str(ranks), sys.executable,
           str(ROOT / "benchmarks" / "stokes_solver.py"), "--methods", args.method,
           "--sizes", *map(str, args.sizes), "--repeats", str(args.repeats),
           "--aspect", str(args.aspect), "--partition", args.partition, "--output", str(out)]
    env = os.environ | {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stderr[-3000:]}")
    return json.loads(out.read_text())


def pair_record(one: dict, two: dict) -> dict:
    """The efficiency of each size in one pair of runs (1 and 2 ranks)."""
    bw1 = one["bandwidth"]["gb_per_s_total"]
    bw2 = two["bandwidth"]["gb_per_s_total"]
    sizes = {}
    for c1 in one["cases"]:
        c2 = next(c for c in two["cases"] if c["nz"] == c1["nz"])
        if c1.get("skipped") or c2.get("skipped"):
            continue
        sizes[str(c1["nz"])] = {
            "dofs": c1["dofs"],
            "solve_s": [c1["time_solve"], c2["time_solve"]],
            "setup_plus_solve_s": [c1["time_setup"] + c1["time_solve"],
                                   c2["time_setup"] + c2["time_solve"]],
            "iterations": [c1["iterations"], c2["iterations"]],
            "efficiency_solve": c1["time_solve"] / (2 * c2["time_solve"]),
            "efficiency_setup_plus_solve": (c1["time_setup"] + c1["time_solve"])
            / (2 * (c2["time_setup"] + c2["time_solve"])),
        }
        # The operator product's own efficiency: the ceiling of a solve made of products
        sizes[str(c1["nz"])]["efficiency_matvec"] = c1["time_matvec"] / (2 * c2["time_matvec"])
        if "time_ksp_solve_all" in c1 and "time_ksp_solve_all" in c2:
            # the Krylov solve alone (without the RHS assembly and the residual check)
            sizes[str(c1["nz"])]["efficiency_ksp_solve"] = (
                min(c1["time_ksp_solve_all"]) / (2 * min(c2["time_ksp_solve_all"])))
    return {"bandwidth_gb_per_s": [bw1, bw2], "bandwidth_ratio": bw2 / bw1, "sizes": sizes}


def summary(pairs: list[dict]) -> dict:
    out = {}
    for nz in pairs[0]["sizes"]:
        rows = [p["sizes"][nz] for p in pairs if nz in p["sizes"]]
        out[nz] = {"dofs": rows[0]["dofs"]}
        for key in ("efficiency_solve", "efficiency_setup_plus_solve", "efficiency_ksp_solve",
                    "efficiency_matvec"):
            values = [r[key] for r in rows if key in r]
            if not values:
                continue
            out[nz][key] = {"median": statistics.median(values), "min": min(values),
                            "max": max(values)}
    ratios = [p["bandwidth_ratio"] for p in pairs]
    out["bandwidth_ratio"] = {"median": statistics.median(ratios), "min": min(ratios),
                              "max": max(ratios)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_output_option(ap, "summary JSON (each run's JSON goes to runs/ beside it)",
                      type=pathlib.Path,
                      default=ROOT / "benchmarks/results/stokes_solver_efficiency_interleaved.json")
    ap.add_argument("--pairs", type=int, default=5, help="pairs of runs (1 and 2 ranks)")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 14],
                    help="stokes_solver.py sizes nz (2.2e5 and 5.9e5 DOFs at aspect 2)")
    ap.add_argument("--method", default="gmres", help="a stokes_solver.py variant")
    ap.add_argument("--repeats", type=int, default=3, help="timed solves per run (best kept)")
    ap.add_argument("--aspect", type=float, default=2.0)
    ap.add_argument("--partition", choices=["graph", "columns"], default="graph",
                    help="stokes_solver.py's --partition")
    ap.add_argument("--note", default="", help="what else ran on the machine (recorded)")
    ap.add_argument("--short", action="store_true", help="one pair, tiny sizes (CI)")
    args = ap.parse_args(argv)
    if args.pairs < 1 or args.repeats < 1:
        ap.error("--pairs and --repeats must be at least 1")
    if args.short:
        args.pairs, args.sizes, args.repeats = 1, [3], 1
    runs_dir = args.output.parent / (args.output.stem + "_runs")
    runs_dir.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    docs: dict[int, list[dict]] = {n: [] for n in RANKS}
    written = []
    for i, ranks in enumerate(run_order(args.pairs)):
        path = runs_dir / f"run{i:02d}_np{ranks}.json"
        docs[ranks].append(run_benchmark(ranks, path, args))
        written.append(path.name)
        print(f"run {i + 1}/{2 * args.pairs}: {ranks} rank(s), "
              f"{time.perf_counter() - t0:.0f} s so far", flush=True)
    pairs = [pair_record(one, two) for one, two in zip(docs[1], docs[2], strict=True)]
    doc = {
        "schema": SCHEMA,
        "benchmark": "stokes_efficiency",
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "host": platform.node(),
        "cpus": os.cpu_count(),
        "note": args.note,
        "short": args.short,
        "method": args.method,
        "aspect": args.aspect,
        "partition": args.partition,
        "repeats": args.repeats,
        "order": run_order(args.pairs),
        "efficiency": "t_solve(1 rank) / (2 t_solve(2 ranks)), best of --repeats solves "
                      "(efficiency_ksp_solve: of the Krylov solve alone)",
        "pairs": pairs,
        "summary": summary(pairs),
        "runs": written,
        "wall_s": time.perf_counter() - t0,
    }
    args.output.write_text(json.dumps(doc, indent=1) + "\n")
    for nz, s in doc["summary"].items():
        if nz != "bandwidth_ratio":
            e = s["efficiency_solve"]
            print(f"nz = {nz} ({s['dofs']} DOFs): solve efficiency median {e['median']:.1%} "
                  f"[{e['min']:.1%}, {e['max']:.1%}]")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
