"""Benchmark: the paper-size thin-layer chute (2000 x 200), thinlayer.solver2d vs py-pde.

    flock /tmp/heavy.lock python benchmarks/thinlayer_chute.py [--output FILE]
    python benchmarks/thinlayer_chute.py --short          # seconds, for CI (no py-pde)

What it measures (results as JSON, default benchmarks/results/thinlayer_chute.json):

1. ``full_run``: the paper's Fig. 3 case (``thinlayer/cases/paper_fig3.toml``: 2000 x 200
   cells, dt = 0.5, t_end = 2000) with noise at the inlet: wall time of the whole run,
   time per step (after the first two steps, which factorize), the time in the explicit
   part, the implicit solves and the factorizations, peak memory (getrusage).
2. ``accuracy``: a short window (t = 0 … T_w) from a smooth bump on the uniform state,
   clean inlet, on the same grid.  Reference: ``solver2d`` on 4x the cells in x (Fourier
   in y is already exact for the bump) with dt = 0.05.  Error = relative L2 distance
   to the reference of the perturbation (h - h0, A - A0), the larger of the two.
   ``solver2d`` runs with dt in ``--dts`` (T_w/dt steps: the octaves 4 … 0.25 and, between
   1 and 0.5, dt = 0.8 and 2/3, so that "the largest dt at py-pde's accuracy" is not
   rounded down by a factor of 2 while py-pde's adaptive step lands where it likes); py-pde
   (0.52, expression PDE, numba backend, second-order central differences, adaptive
   Runge-Kutta) with tolerances ``--tolerances`` on the same grid and the same physics and
   inlet/outlet conditions.
3. ``comparison``: equal accuracy = py-pde at the loosest tolerance whose error is within
   10 % of its error floor on this grid (its spatial error); solver2d at the largest dt
   whose error is not larger than that (``solver2d_choice``; ``octave_ladder`` repeats the
   choice among the octaves 4, 2, 1, 0.5, 0.25 alone, the ladder of earlier results).  The
   speed ratio is py-pde's wall time over solver2d's for the same window, and per simulated
   time unit for the whole run (solver2d's measured time per step over its chosen dt).  A
   smooth window lets py-pde's adaptive Runge-Kutta take steps beyond its stability limit
   for grid-scale content, which the noisy run always has; ``pypde_rough_run`` measures
   its step (and cost per time unit) from grid-scale noise, the fairer estimate.
   py-pde's numba compilation (about a minute per tolerance) is excluded (warm-up).  Every
   window runs ``--repeats`` times for both codes and ``wall_s`` is the fastest run (a
   fraction of a second to two seconds each: one run is at the mercy of the machine;
   ``wall_s_runs`` lists them all).

Threads: both codes run on ONE core.  solver2d's kernels are serial and its transforms
single-threaded (``thinlayer.kernels.RealFFT``: FFTW, one thread, or scipy.fft with
``FFT_WORKERS = 1``); py-pde is told ``config["numba.multithreading"] = "never"`` (by
default it compiles its stencils with ``parallel=True`` on grids of more than 256² points,
i.e. on this one, and would use every core numba sees).  The JSON records both
(``machine.threads``).  A two-core comparison would have to give both codes two cores.

``--short``: 200 x 32 cells, 100 steps of the full run, a 5-unit window, py-pde skipped.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import platform
import resource
import sys
import time

import numpy as np

from common.cli import add_output_option
from common.logs import get_logger
from thinlayer.coefficients import ModelCoefficients
from thinlayer.runcase import load_case
from thinlayer.solver2d import ChuteSolver, Domain, InletFluctuations
from thinlayer.steady import stable_uniform_state

ROOT = pathlib.Path(__file__).resolve().parents[1]  # for the default paths of the arguments

log = get_logger("benchmarks.thinlayer_chute")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def full_run(case, n_steps=None) -> dict:
    """The case's whole run (or its first n_steps), timed by region."""
    solver = ChuteSolver(case.physics, case.domain, case.inlet, dt=case.time.dt)
    t0 = time.perf_counter()
    solver.step(check=True)
    solver.step(check=True)
    warm = time.perf_counter() - t0
    steps = (round(case.time.t_end / case.time.dt) if n_steps is None else n_steps) - 2
    rec0 = dict(solver.record.to_dict())
    t1 = time.perf_counter()
    solver.advance(solver.t + steps * case.time.dt, log_interval=30.0)
    loop = time.perf_counter() - t1
    rec = solver.record.to_dict()
    return {
        "grid": [case.domain.nx, case.domain.ny], "dt": case.time.dt,
        "t_end": solver.t, "steps": rec["steps"],
        "wall_s_total": warm + loop, "wall_s_first_two_steps_with_factorization": warm,
        "s_per_step": loop / steps,
        "s_per_step_explicit": (rec["wall_explicit"] - rec0["wall_explicit"]) / steps,
        "s_per_step_implicit_solves": (rec["wall_solve"] - rec0["wall_solve"]) / steps,
        "s_factorizations": rec["wall_factorize"],
        "timing_regions": "implicit_solves: the A-solve (and, without the row pipeline, the "
                          "h-solve); explicit: transforms + explicit terms, and with the row "
                          "pipeline (FFTW) the h-solve interleaved with them",
        "row_pipeline": solver._rows,
        "max_linear_solve_residual": rec["max_solve_residual"],
        "mass_defect_relative": solver.mass_defect() / solver.mass0,
        "max_abs_h_minus_h0": float(np.max(np.abs(solver.h - solver.h0))),
        "peak_rss_MB": peak_rss_mb(),
    }


def bump(x, y, Lx, Ly, h0, A0):
    """Smooth initial perturbation of the uniform state: width Lx/20 downhill, waves of
    length ≈ 25 across (the scale of the stripes, 2π/ky_max ≈ 13-26 in the band)."""
    X, Y = np.meshgrid(x, y, indexing="ij")
    g = np.exp(-((X - 0.5 * Lx) / (0.05 * Lx)) ** 2)
    k = 2 * np.pi * max(round(Ly / 25.0), 1) / Ly
    return A0 * (1 + 0.05 * g * np.sin(k * Y)), h0 * (1 + 0.05 * g * (1 + np.cos(k * Y)))


def mine_window(p, dom, dt, T, repeats=1):
    """solver2d over the window, ``repeats`` times from a new solver (the solver's set-up
    untimed, its factorizations timed); the fields of the last run and every wall time."""
    walls = []
    for _ in range(repeats):
        s = ChuteSolver(p, dom, InletFluctuations(eps=0.0), dt=dt)
        s.set_fields(*bump(s.grid.x, s.grid.y, dom.Lx, dom.Ly, s.h0, s.A0))
        t0 = time.perf_counter()
        s.advance(T, log_interval=1e9)
        walls.append(time.perf_counter() - t0)
    return s.A.copy(), s.h.copy(), walls, s


def restrict_x(f, r):
    """Fine cells → coarse centres (the fine face between cells r/2 - 1 and r/2)."""
    return 0.5 * (f[r // 2 - 1::r] + f[r // 2::r])


def shift_y(f, ny, frac):
    """Fourier interpolation to y + frac·dy (py-pde's cells are centred at (j + 1/2) dy)."""
    fh = np.fft.rfft(f, axis=-1)
    k = np.fft.rfftfreq(ny) * 2 * np.pi  # per grid step
    return np.fft.irfft(fh * np.exp(1j * k * frac), n=ny, axis=-1)


def rel_error(A, h, Aref, href, h0, A0):
    eh = np.linalg.norm(h - href) / np.linalg.norm(href - h0)
    eA = np.linalg.norm(A - Aref) / np.linalg.norm(Aref - A0)
    return float(max(eh, eA)), float(eh), float(eA)


def pypde_single_thread() -> dict:
    """py-pde's numba code on one thread (see the docstring); what it then reports."""
    import numba
    import pde
    from pde.backends.numba import numba_backend

    pde.config["numba.multithreading"] = "never"
    return {"numba.multithreading": pde.config["numba.multithreading"],
            "parallel_stencils": bool(numba_backend.use_multithreading()),
            "numba_threads_available": numba.config.NUMBA_NUM_THREADS}


def solver2d_threads() -> dict:
    import numba

    from thinlayer import kernels, solver2d

    backend = "fftw" if (solver2d.FFT_BACKEND == "fftw" and kernels.fftw() is not None) \
        else "scipy"
    return {"fft_backend": backend, "fft_threads": 1 if backend == "fftw" else
            solver2d.FFT_WORKERS, "numba_kernels": "serial (no prange)",
            "numba_threads_available": numba.config.NUMBA_NUM_THREADS}


def pypde_setup(p, state, dom):
    """The same equations and end conditions in py-pde (expression PDE, numba)."""
    import pde

    c = ModelCoefficients.from_params(p)
    grid = pde.CartesianGrid([[0, dom.Lx], [0, dom.Ly]], [dom.nx, dom.ny],
                             periodic=[False, True])
    consts = dict(d0=p.delta0, beta=p.beta, cl=c.linear, cq=c.quadratic, c3=c.cubic,
                  mub=c.mubar, mu=c.mu, a1=c.alpha1, a2=c.alpha2)
    rhs = {"A": "(d0 - beta*d_dx(h) - 1 - cl/h**2)*A + laplace(A)"
                " + cq*(2 - d0 + beta*d_dx(h))*A**2 - c3*A**3 - mub*h**2*A*d_dx(A)",
           "h": "-d_dx(mu*h**3*A) - d_dy(a2*h**3*d_dy(A) - a1*h**2*A*d_dy(h))"}
    # Inlet: A = A0 and the flux μh³A = J0 (the ghost values); outlet: zero gradient.
    bc_ops = {"A:laplace": {"x-": {"value": state.A0}, "x+": {"derivative": 0},
                            "y": "periodic"},
              "A:d_dx": {"x": {"derivative": 0}, "y": "periodic"},
              "h:d_dx": {"x-": {"value": c.mu * state.h0**3 * state.A0},
                         "x+": {"derivative": 0}, "y": "periodic"}}
    eq = pde.PDE(rhs, bc={"x": {"derivative": 0}, "y": "periodic"}, bc_ops=bc_ops,
                 consts=consts)
    x, y = grid.axes_coords
    A, h = bump(x, y, dom.Lx, dom.Ly, state.h0, state.A0)
    fields = pde.FieldCollection([pde.ScalarField(grid, A, label="A"),
                                  pde.ScalarField(grid, h, label="h")])
    return eq, fields


def pypde_window(eq, fields, T, tol, repeats=1):
    """py-pde over the window after its compilation; the fields, steps and dt statistics of
    the first run, the wall times of ``repeats`` runs (each later run starts from the step
    size the previous one ended with, as a reused stepper does: if anything, a help)."""
    import pde

    solver = pde.RungeKuttaSolver(eq, backend="numba", adaptive=True, tolerance=tol)
    t0 = time.perf_counter()
    stepper = solver.make_stepper(fields, dt=0.05)
    warm = fields.copy()
    stepper(warm, 0.0, 0.05)  # numba compilation happens here (excluded)
    compile_s = time.perf_counter() - t0
    state = fields.copy()
    t1 = time.perf_counter()
    stepper(state, 0.0, T)
    walls = [time.perf_counter() - t1]
    st = solver.info.get("dt_statistics")
    dt_stats = {k: float(v) for k, v in st.to_dict().items()} if hasattr(st, "to_dict") else {}
    steps = int(solver.info.get("steps", 0))
    for _ in range(repeats - 1):
        again = fields.copy()
        t1 = time.perf_counter()
        stepper(again, 0.0, T)
        walls.append(time.perf_counter() - t1)
    return (state.data[0].copy(), state.data[1].copy(), walls, compile_s, dt_stats, steps)


def pypde_rough_run(eq, fields, T, tol, seed=1):
    """py-pde from the uniform state plus grid-scale noise (1e-3): with content at every
    wavenumber, as in the noisy run, its adaptive step settles at its stability limit."""
    import pde

    rng = np.random.default_rng(seed)
    rough = fields.copy()
    for f in rough:
        f.data[:] = np.mean(f.data) * (1 + 1e-3 * rng.standard_normal(f.data.shape))
    solver = pde.RungeKuttaSolver(eq, backend="numba", adaptive=True, tolerance=tol)
    stepper = solver.make_stepper(rough, dt=0.05)
    stepper(rough.copy(), 0.0, 0.05)  # compilation (excluded)
    t1 = time.perf_counter()
    stepper(rough, 0.0, T)
    wall = time.perf_counter() - t1
    st = solver.info.get("dt_statistics")
    dt_stats = {k: float(v) for k, v in st.to_dict().items()} if hasattr(st, "to_dict") else {}
    return {"T": T, "tolerance": tol, "wall_s": wall, "s_per_time_unit": wall / T,
            "steps": int(solver.info.get("steps", 0)), "dt_statistics": dt_stats,
            "finite": bool(np.all(np.isfinite(rough.data)))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--short", action="store_true", help="small grid, seconds, no py-pde")
    add_output_option(ap, "JSON file of the results",
                      default=str(ROOT / "benchmarks/results/thinlayer_chute.json"))
    ap.add_argument("--case", default=str(ROOT / "thinlayer/cases/paper_fig3.toml"))
    ap.add_argument("--window", type=float, default=8.0,
                    help="accuracy window T_w (a multiple of every dt)")
    ap.add_argument("--dts", type=float, nargs="+",
                    default=[4.0, 2.0, 1.0, 0.8, 2.0 / 3.0, 0.5, 0.25])
    ap.add_argument("--tolerances", type=float, nargs="+", default=[1e-3, 1e-4, 1e-5, 1e-6])
    ap.add_argument("--rough-window", type=float, default=40.0,
                    help="py-pde run from grid-scale noise, to see its long-run time step")
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs of every window (both codes); wall_s is the fastest")
    ap.add_argument("--skip-full", action="store_true", help="skip the whole paper run")
    ap.add_argument("--skip-pypde", action="store_true")
    args = ap.parse_args(argv)

    case = load_case(args.case)
    if args.short:
        case = case.shortened()
        args.window, args.dts, args.skip_pypde, args.repeats = 5.0, [1.0, 0.5], True, 1
    p, dom = case.physics, case.domain
    state = stable_uniform_state(p)
    threads = {"solver2d": solver2d_threads()}
    if not args.skip_pypde:
        threads["pypde"] = pypde_single_thread()
    result = {"benchmark": "thinlayer_chute", "short": args.short,
              "machine": {"python": platform.python_version(), "cores_used": 1,
                          "threads": threads, "node": platform.node()},
              "case": case.to_dict(), "uniform_state": {"h0": state.h0, "A0": state.A0}}

    if not args.skip_full:
        log.info("full run %d x %d, dt = %g, t_end = %g", dom.nx, dom.ny, case.time.dt,
                 case.time.t_end)
        result["full_run"] = full_run(case, n_steps=100 if args.short else None)
        log.info("full run: %.1f s, %.4f s/step", result["full_run"]["wall_s_total"],
                 result["full_run"]["s_per_step"])

    # Accuracy window.
    T = args.window
    ref_dom = Domain.from_dict({**dom.to_dict(), "nx": 4 * dom.nx})
    log.info("reference: %d x %d, dt = 0.05, T = %g", ref_dom.nx, ref_dom.ny, T)
    Aref_f, href_f, (wall_ref,), _ = mine_window(p, ref_dom, 0.05, T)
    Aref, href = restrict_x(Aref_f, 4), restrict_x(href_f, 4)
    mine = []
    for dt in args.dts:
        A, h, walls, _ = mine_window(p, dom, dt, T, args.repeats)
        err, eh, eA = rel_error(A, h, Aref, href, state.h0, state.A0)
        wall = min(walls)
        mine.append({"dt": dt, "error": err, "error_h": eh, "error_A": eA, "wall_s": wall,
                     "wall_s_runs": walls})
        log.info("solver2d dt = %g: error %.3e, %.2f s", dt, err, wall)
    acc = {"window": T, "grid": [dom.nx, dom.ny],
           "reference": {"grid": [ref_dom.nx, ref_dom.ny], "dt": 0.05, "wall_s": wall_ref},
           "error_definition": "max over h, A of ||f - f_ref||_2 / ||f_ref - f0||_2",
           "solver2d": mine}
    if not args.skip_pypde:
        eq, fields = pypde_setup(p, state, dom)
        # py-pde's cells sit at y = (j + 1/2) dy: the reference interpolated there.
        Aref_p, href_p = shift_y(Aref, dom.ny, 0.5), shift_y(href, dom.ny, 0.5)
        runs = []
        for tol in args.tolerances:
            A, h, walls, comp, dts, steps = pypde_window(eq, fields, T, tol, args.repeats)
            wall = min(walls)
            err, eh, eA = rel_error(A, h, Aref_p, href_p, state.h0, state.A0)
            runs.append({"tolerance": tol, "error": err, "error_h": eh, "error_A": eA,
                         "wall_s": wall, "wall_s_runs": walls,
                         "compile_s_excluded": comp, "steps": steps,
                         "dt_statistics": dts})
            log.info("py-pde tol = %g: error %.3e, %.2f s (+ %.0f s compile)", tol, err, wall,
                     comp)
        acc["pypde"] = runs
        floor = min(r["error"] for r in runs)
        chosen = next(r for r in runs if r["error"] <= 1.1 * floor)

        def choose(candidates):
            ok = [m for m in candidates if m["error"] <= chosen["error"]]
            best = max(ok, key=lambda m: m["dt"]) if ok else min(candidates,
                                                                 key=lambda m: m["error"])
            return best, bool(ok)

        mine_choice, reached = choose(mine)
        ratio = chosen["wall_s"] / mine_choice["wall_s"]
        octaves = [m for m in mine if math.log2(m["dt"]).is_integer()]
        comp = {
            "pypde_choice": chosen, "solver2d_choice": mine_choice,
            "equal_accuracy_reached": reached,
            "speed_ratio_window": ratio,
            "rule": "py-pde: loosest tolerance within 10% of its error floor; solver2d: "
                    "largest dt with error <= py-pde's",
        }
        if octaves:
            octave_choice, octave_ok = choose(octaves)
            comp["octave_ladder"] = {
                "solver2d_choice": octave_choice, "equal_accuracy_reached": octave_ok,
                "speed_ratio_window": chosen["wall_s"] / octave_choice["wall_s"]}
        rough = pypde_rough_run(eq, fields, args.rough_window, chosen["tolerance"])
        comp["pypde_rough_run"] = rough
        log.info("py-pde from grid-scale noise, tol %g: %.3f s per time unit, mean dt %.3g",
                 chosen["tolerance"], rough["s_per_time_unit"],
                 rough["dt_statistics"].get("mean", float("nan")))
        if "full_run" in result:
            fr = result["full_run"]
            # solver2d: its measured whole run (noisy inlet), rescaled to the chosen dt.
            per_unit_mine = fr["s_per_step"] / mine_choice["dt"]
            comp["solver2d_full_run_s_at_chosen_dt"] = per_unit_mine * case.time.t_end
            for label, per_unit_pde in (("smooth_window", chosen["wall_s"] / T),
                                        ("rough_start", rough["s_per_time_unit"])):
                comp[f"pypde_estimated_full_run_s_{label}"] = per_unit_pde * case.time.t_end
                comp[f"speed_ratio_full_run_{label}"] = per_unit_pde / per_unit_mine
                if "octave_ladder" in comp:
                    per_unit_oct = fr["s_per_step"] / comp["octave_ladder"]["solver2d_choice"]["dt"]
                    comp["octave_ladder"][f"speed_ratio_full_run_{label}"] = (per_unit_pde
                                                                            / per_unit_oct)
        acc["comparison"] = comp
    else:
        acc["pypde"] = None
        acc["comparison"] = {"skipped": "py-pde not run (--short or --skip-pypde): its numba "
                                        "compilation alone takes about a minute per tolerance"}
    result["accuracy"] = acc
    result["peak_rss_MB"] = peak_rss_mb()
    out = pathlib.Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(json.dumps({k: result[k] for k in ("full_run", "accuracy") if k in result},
                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
