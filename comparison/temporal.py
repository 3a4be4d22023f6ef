"""The temporal problem (#12): a flowing layer periodic in x and y, its transverse mode
grown from a small initial perturbation.

A run of ``mesh.ends = "periodic"`` (``fullmodel.case``) has no inlet: the uniform
column state of thickness h0, perturbed by a cos(2πy/Ly), evolves in time as the far
field of a pattern chute does in x, with the mass conserved exactly.  Its statistics,
each in one function, read a :class:`~comparison.saturation.PatternRecord`:

* :func:`profiles` — h(t, y) at x = 0 and how far the other columns x are from it (an
  x-uniform state stays x-uniform to rounding on ``mesh.diagonal = "right"``, up to the
  cut's asymmetry on the alternating one);
* :func:`mode_amplitude` and :func:`linear_rate` — the amplitude of the box's mode
  against t and its growth rate fitted where it is small, for the exact λ(ky);
* :func:`amplitude_rates` and :func:`landau_fit` — the growth rate against the mode's
  amplitude, and its fit λ0 + c a²: the linear rate as a → 0, and the sign of the
  Landau coefficient c (> 0: subcritical, the nonlinearity accelerates the growth);
* :func:`growth_statistics` — those three together, what the mode's amplitude says, and
  :func:`late_decay`, the rate of a mode that decays;
* :func:`history` — h_min, h_max and rms_y(h - <h>_y) against t, and the run's fate:
  ``ruptured`` (the thinnest point reached the floor ``time.h_min_factor`` h0 and the
  run stopped there), ``decayed`` (rms below a tenth of its start), ``saturated`` (rms
  steady over the last quarter) or ``growing``,
  and when h_min first falls to 0.5, 0.2 and 0.1 h0 (:func:`thinning_times`);
* :func:`trough` — the shape of the thinnest trough at the last record: its depth, its
  width at half depth and the pit's width, in grid cells and in units of h0;
* :func:`record_from_fields` — a run of a study's stored fields (``NAME_fields.h5``) as a
  record, for the statistics above without the run folders;
* :func:`convergence` — a quantity on meshes refined by 2: the differences and the
  observed order;
* :func:`reduced_model_run` — the reduced model (the paper's eqs. 14-16, which have no
  normal-gravity term) on the same temporal problem.

Everything here reads files on one process; no solve is made.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .saturation import PatternRecord

SATURATED_CHANGE = 0.01  # largest relative change of rms over the last quarter of a steady run
DECAYED = 0.1  # a run whose rms fell below this fraction of its initial rms decayed
LINEAR_WINDOW = (2.0, 20.0)  # the fit's amplitudes, in units of the initial amplitude …
LINEAR_CEILING = 0.05  # … and at most this fraction of h0 (the linear regime)
# h_min/h0 levels whose first crossing times are recorded: the thinning's course is
# mesh-converged down to about 0.4 h0 (ny = 10 … 80); below, the rims of the trough
# steepen into fronts that carry oscillations one or two cells wide, and when h_min
# reaches 0.2 h0 and the floor moves with dy (benchmarks/results/saturation/temporal).
THINNING_LEVELS = (0.5, 0.2, 0.1)
EXIT_STATUS = {0: "done", 1: "failed", 2: "invalid", 75: "checkpointed"}  # fullmodel.batch


def profiles(rec: PatternRecord) -> dict:
    """h(t, y) on the line x = 0 (periodic duplicate y = Ly dropped by the record), and
    the largest |h(t, y, x) - h(t, y, 0)| over the record, relative to the largest
    modulation (x-uniformity)."""
    h = rec.h[:, :, 0]
    delta = h - h.mean(axis=1, keepdims=True)
    spread = np.abs(rec.h - rec.h[:, :, :1]).max()
    return {"t": rec.t, "y": rec.y, "h": h,
            "x_nonuniformity": float(spread / max(np.abs(delta).max(), 1e-300))}


def mode_amplitude(h: np.ndarray, m: int = 1) -> np.ndarray:
    """The amplitude a of a cos(2πmy/Ly + φ) in each row of h (t, y) on a periodic grid."""
    ny = h.shape[1]
    return 2 * np.abs(np.fft.rfft(h, axis=1)[:, m]) / ny


def linear_rate(t: np.ndarray, amplitude: np.ndarray, h0: float,
                window=LINEAR_WINDOW, ceiling=LINEAR_CEILING) -> dict:
    """The growth rate of the mode, a least-squares fit of ln a over the records whose
    amplitude lies in [window[0], window[1]] times the initial one and below ceiling·h0
    (before the first record above that range: the linear stage)."""
    a0 = amplitude[0]
    hi = min(window[1] * a0, ceiling * h0)
    above = np.flatnonzero(amplitude > hi)
    end = above[0] if above.size else amplitude.size
    use = np.arange(end)[amplitude[:end] >= window[0] * a0]
    if use.size < 3:
        return {"rate": None, "reason": f"only {use.size} records in the linear window"}
    slope, intercept = np.polyfit(t[use], np.log(amplitude[use]), 1)
    resid = np.log(amplitude[use]) - (intercept + slope * t[use])
    return {"rate": float(slope), "t_window": [float(t[use[0]]), float(t[use[-1]])],
            "amplitude_window": [float(amplitude[use[0]] / h0), float(amplitude[use[-1]] / h0)],
            "records": int(use.size), "rms_residual_of_ln_a": float(np.sqrt(np.mean(resid**2)))}


def amplitude_rates(t: np.ndarray, amplitude: np.ndarray, h0: float, top: float = 0.2,
                    bins_per_e: float = 4.0) -> dict:
    """The mode's growth rate against its amplitude: d ln a/dt, a least-squares slope of
    ln a over the records in each of the log-spaced amplitude bins from the initial
    amplitude (after it has doubled: the initial state is not the eigenmode) up to
    ``top`` h0, before the amplitude first exceeds ``top``."""
    a = amplitude / h0
    above = np.flatnonzero(a > top)
    end = above[0] if above.size else a.size
    lo = 2 * a[0]
    if a[:end].max(initial=0.0) <= lo:
        return {"amplitude": np.array([]), "rate": np.array([])}
    edges = np.exp(np.arange(np.log(lo), np.log(min(top, a[:end].max())) + 1e-12,
                             1 / bins_per_e))
    centres, rates = [], []
    for e0, e1 in zip(edges, edges[1:], strict=False):
        use = np.flatnonzero((a[:end] >= e0) & (a[:end] < e1))
        if use.size >= 3:
            centres.append(float(np.sqrt(e0 * e1)))
            rates.append(float(np.polyfit(t[use], np.log(a[use]), 1)[0]))
    return {"amplitude": np.array(centres), "rate": np.array(rates)}


def landau_fit(rates: dict, weakly_nonlinear: float = 0.08) -> dict:
    """rate(a) = λ0 + c a² over the bins with a ≤ ``weakly_nonlinear`` (relative to h0):
    λ0 the linear rate (a → 0), c the Landau coefficient (> 0: the nonlinearity
    accelerates the growth, a subcritical bifurcation; < 0: it saturates it, at
    a ≈ (λ0/|c|)^(1/2) if supercritical), and a_nl = (λ0/|c|)^(1/2), the amplitude from
    which the cubic term is as large as the linear one."""
    a, r = rates["amplitude"], rates["rate"]
    use = a <= weakly_nonlinear
    if use.sum() < 3:
        return {"lambda0": None, "c": None, "reason": f"{int(use.sum())} bins with "
                f"a ≤ {weakly_nonlinear} (3 needed)"}
    c, lam0 = np.polyfit(a[use] ** 2, r[use], 1)
    resid = r[use] - (lam0 + c * a[use] ** 2)
    return {"lambda0": float(lam0), "c": float(c), "bins": int(use.sum()),
            "amplitude_range": [float(a[use].min()), float(a[use].max())],
            "rms_residual": float(np.sqrt(np.mean(resid**2))),
            "a_nonlinear": float(np.sqrt(lam0 / abs(c))) if c != 0 and lam0 > 0 else None,
            "subcritical": bool(c > 0)}


def late_decay(t: np.ndarray, amplitude: np.ndarray) -> dict:
    """The rate of a decaying mode over the second half of the run (its linear decay)."""
    late = t >= 0.5 * t[-1]
    return {"rate": float(np.polyfit(t[late], np.log(amplitude[late]), 1)[0]),
            "t_window": [float(t[late][0]), float(t[-1])]}


def growth_statistics(rec: PatternRecord) -> dict:
    """What the box's mode says (line x = 0): its amplitude/h0 against t, the linear
    rate, the rates against the amplitude and their fit λ0 + c a²."""
    amplitude = mode_amplitude(profiles(rec)["h"])
    rates = amplitude_rates(rec.t, amplitude, rec.h0)
    return {"mode_amplitude_over_h0": amplitude / rec.h0,
            "linear": linear_rate(rec.t, amplitude, rec.h0),
            "amplitude_rates": rates, "landau": landau_fit(rates)}


def thinning_times(rec: PatternRecord) -> dict:
    """When the thinnest point of the record first falls to each of THINNING_LEVELS h0
    (None: not reached)."""
    h_min = rec.h.min(axis=(1, 2)) / rec.h0
    return {f"{level:g}": (float(rec.t[np.flatnonzero(h_min <= level)[0]])
                           if (h_min <= level).any() else None)
            for level in THINNING_LEVELS}


def record_from_fields(group) -> PatternRecord:
    """One run of a study's ``NAME_fields.h5`` (``benchmarks/saturation_temporal.py
    --store-fields``: h and A on the line x = 0 against t, the case's parameters as
    attributes) as a record of one column line."""
    attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in group.attrs.items()}
    line = {name: np.asarray(group[name][()], dtype=float)[:, :, None] for name in ("h", "A")}
    return PatternRecord(model="full", t=np.asarray(group["t"][()], dtype=float),
                         x=np.zeros(1), y=np.asarray(group["y"][()], dtype=float),
                         h=line["h"], A=line["A"], h0=float(attrs["h0"]),
                         A0=float(attrs["A0"]), periodic=True, params=attrs)


def run_status(rec: PatternRecord) -> dict:
    """The run's ``summary.json`` (status, error, t reached) if the folder has one; a
    summary with an ``exit_code`` (``fullmodel.runner.run_case``'s) gets its status."""
    path = None if rec.directory is None else rec.directory / "summary.json"
    if path is None or not path.is_file():
        return {}
    summary = json.loads(path.read_text())
    if "status" not in summary and "exit_code" in summary:
        summary["status"] = EXIT_STATUS.get(summary["exit_code"], "failed")
    return {k: summary.get(k) for k in ("status", "error", "t", "steps", "wall", "h_min")}


def history(rec: PatternRecord) -> dict:
    """h_min/h0, h_max/h0 and rms_y(δh)/h0 against t (line x = 0), and the fate (from the
    run's ``summary.json``: a failed run whose thinnest point is at the floor ruptured)."""
    p = profiles(rec)
    h = p["h"]
    rms = np.sqrt(((h - h.mean(axis=1, keepdims=True)) ** 2).mean(axis=1)) / rec.h0
    out = {"t": rec.t, "h_min_over_h0": h.min(axis=1) / rec.h0,
           "h_max_over_h0": h.max(axis=1) / rec.h0, "rms_over_h0": rms,
           "x_nonuniformity": p["x_nonuniformity"]}
    status = run_status(rec)
    floor = float(rec.params.get("time.h_min_factor", 0.0))
    last = rec.t >= rec.t[0] + 0.75 * (rec.t[-1] - rec.t[0])
    change = float(np.ptp(rms[last]) / max(rms[last].mean(), 1e-300)) if last.sum() > 1 else None
    h_min_end = float(rec.h[-1].min() / rec.h0)
    if status.get("status") == "failed" and floor > 0 and h_min_end < 1.5 * floor:
        fate = "ruptured"  # it stopped with the thinnest point at the floor
    elif rms[-1] < DECAYED * rms[0]:
        fate = "decayed"  # back to the uniform layer
    elif change is not None and change < SATURATED_CHANGE:
        fate = "saturated"
    else:
        fate = "growing"
    # The run stops a few steps after the last record; its summary has the final time.
    t_end = float(status["t"]) if status.get("t") is not None else float(rec.t[-1])
    out |= {"fate": fate, "t_end": t_end, "t_first_below": thinning_times(rec),
            "steps": status.get("steps"), "run_wall_s": status.get("wall"),
            "status": status.get("status"),
            "rms_change_last_quarter": change, "floor_over_h0": floor,
            "h_min_over_h0_end": h_min_end, "rms_over_h0_end": float(rms[-1]),
            "h_max_over_h0_end": float(out["h_max_over_h0"][-1])}
    return out


def trough(rec: PatternRecord) -> dict:
    """The deepest trough of the last record (line x = 0): its depth, its width where
    h < (h_min + <h>)/2 and the pit's width where h < 2 h_min, in cells and in h0."""
    h = rec.h[-1, :, 0]
    dy = float(rec.y[1] - rec.y[0])
    j = int(np.argmin(h))
    rolled = np.roll(h, h.size // 2 - j)  # the trough in the middle, away from the seam
    centre = h.size // 2

    def width(level):
        below = rolled < level
        lo = hi = centre
        while lo > 0 and below[lo - 1]:
            lo -= 1
        while hi < h.size - 1 and below[hi + 1]:
            hi += 1
        return hi - lo + 1

    half = width(0.5 * (h.min() + h.mean()))
    pit = width(2 * h.min())
    return {"t": float(rec.t[-1]), "y_min": float(rec.y[j]),
            "h_min_over_h0": float(h.min() / rec.h0),
            "profile_over_h0": rolled / rec.h0, "dy": dy,
            "half_depth_width_cells": half, "half_depth_width_over_h0": half * dy / rec.h0,
            "pit_width_cells": pit, "pit_width_over_h0": pit * dy / rec.h0}


def convergence(spacings, values) -> dict:
    """Values on meshes refined by 2 (coarse first): their successive differences and,
    for each three, the observed order p = log2(|q1 - q2| / |q2 - q3|) and the
    Richardson estimate of the limit (None where the differences do not shrink)."""
    q = [None if v is None else float(v) for v in values]
    diffs = [None if a is None or b is None else b - a for a, b in zip(q, q[1:], strict=False)]
    orders, limits = [], []
    for d1, d2, v in zip(diffs, diffs[1:], q[2:], strict=False):
        if d1 is None or d2 is None or d2 == 0 or abs(d2) >= abs(d1):
            orders.append(None)
            limits.append(None)
            continue
        p = math.log2(abs(d1) / abs(d2))
        orders.append(p)
        limits.append(v + d2 / (2**p - 1))
    return {"spacings": list(spacings), "values": q, "differences": diffs,
            "observed_orders": orders, "richardson_limits": limits}


def reduced_model_run(thin_params, Ly: float, ny: int, amplitude: float, t_end: float,
                      dt: float = 0.125, every: float = 0.5, floor: float = 0.05) -> dict:
    """The reduced model (``thinlayer.solver2d`` in a periodic box, x-uniform) on the same
    temporal problem: its own uniform state (h0, A0) carrying J0, h perturbed by
    h0 a cos(2πy/Ly).  Stops at t_end, when the fields stop being finite or h ≤ 0
    ("blew up"), or when min h falls to ``floor`` h0 ("ruptured", the full model's
    floor).  Returns t, h(t, y)/h0 and A(t, y)/A0 every ``every``, the fate and when."""
    from thinlayer.solver2d import ChuteSolver, Domain
    from thinlayer.steady import stable_uniform_state

    state = stable_uniform_state(thin_params)
    solver = ChuteSolver(thin_params, Domain(Lx=4.0, Ly=Ly, nx=4, ny=ny,
                                             x_boundary="periodic"), dt=dt, state=state)
    h0, A0 = solver.h0, solver.A0
    y = solver.grid.y
    h = np.broadcast_to(h0 * (1 + amplitude * np.cos(2 * np.pi * y / Ly)), (4, ny))
    solver.set_fields(np.full((4, ny), A0), h)
    ts, hs, As = [], [], []
    fate, t_fate, message = "growing", None, None
    n_every = max(1, int(round(every / dt)))
    n = 0
    while solver.t < t_end - 1e-9 * dt:
        if n % n_every == 0:
            ts.append(solver.t)
            hs.append(solver.h[0] / h0)
            As.append(solver.A[0] / A0)
        try:
            solver.step()
            solver.check_fields()
        except RuntimeError as exc:
            fate, t_fate, message = "blew up", float(solver.t), str(exc)
            break
        n += 1
        if solver.h.min() <= floor * h0:
            fate, t_fate = "ruptured", float(solver.t)
            break
    return {"h0": h0, "A0": A0, "dt": dt, "ny": ny, "t": np.array(ts), "h_over_h0": np.array(hs),
            "A_over_A0": np.array(As), "fate": fate, "t_fate": t_fate, "message": message,
            "mass_defect": float(solver.mass_defect())}
