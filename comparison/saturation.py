"""The nonlinear stage of a pattern chute (#12): statistics of either model's run.

    python -m comparison.saturation RUN_DIR [--thinlayer DIR] [--t-from T] --output OUT

A run becomes a :class:`PatternRecord`: h and A (the full model's Jx and Jy too) on a
(time, y, x) grid, the periodic duplicate row y = Ly dropped.  The statistics are the
ones the issue names, each in one function:

* :func:`modulation` — rms_y(h - <h>_y)/h0 and rms_y(A - <A>_y)/A0 against x and t;
* :func:`downstream_profile` — their time mean over the analysis window, the onset
  distance (where the h-modulation first reaches half its far-field level), the spatial
  rate fitted in the linear part, and the saturation test: the far-field growth rate
  d ln rms/dx between 0.7 Lx and the far station against the linear κ;
* :func:`onset_distances`, :func:`onset_against_noise` — where the modulation reaches
  fixed levels, and the fit of those distances against ln(1/ε) over runs at several
  inlet noise levels (slope 1/κ in the linear range);
* :func:`far_end_spectrum` — the transverse power spectrum at the far station
  (x = 0.9 Lx: clear of the outflow boundary) and its dominant ky; the far-station
  modulation's trend in time over the window (a front still passing is not saturated);
* :func:`autocorrelation` — the temporal autocorrelation of h(y) there, on a uniform
  resampling of the records, and its 1/e time;
* :func:`stripe_events` — the number of crests against time (sign changes of the
  filtered δh(y) / 2) and the merges (count falls) and splits (count rises);
* :func:`crest_statistics` — corr(h, A) and the depth-mean speed Jx/h on crests
  (δh > 0) against troughs;
* :func:`secondary_flow` — (v_y, v_z) in the y-z section of an XDMF snapshot at the far
  station (full model): the rolls' strength and sense, i.e. the correlation of v_z at
  mid-depth with δh (> 0: upwelling under the crests);
* :func:`a_priori_fluxes` — the thin-layer fluxes Jx = μh³A, Jy = -α1h²A∂yh + α2h³∂yA
  evaluated on the full model's own h and A and set against its measured Jx, Jy,
  binned by the local modulation amplitude.

Everything here reads files (h5py, numpy) on one process; no solve is made.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys

import h5py
import numpy as np

from common.serialize import json_dumps
from thinlayer.coefficients import ModelCoefficients
from thinlayer.equations import downhill_flux, transverse_flux

from .parameters import thin_layer_params

FAR_STATION = 0.9  # fraction of Lx: clear of the outflow boundary's layer
NONLINEAR_LEVEL = 0.01  # rms δh/h0 from which a pattern counts as grown (not noise)
STATIONARY_CHANGE = 0.2  # largest change of ln(far rms) over the window of a steady state


@dataclasses.dataclass
class PatternRecord:
    """One run's surface record on its column grid (fields shaped (t, y, x))."""

    model: str
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    h: np.ndarray
    A: np.ndarray
    h0: float
    A0: float
    periodic: bool
    params: dict
    Jx: np.ndarray | None = None
    Jy: np.ndarray | None = None
    steps: np.ndarray | None = None
    step_columns: list | None = None
    directory: pathlib.Path | None = None

    @property
    def Lx(self) -> float:
        return float(self.x[-1])

    @property
    def Ly(self) -> float:
        dy = self.y[1] - self.y[0]
        return float(self.y[-1] + dy) if self.periodic else float(self.y[-1])

    def station(self, fraction: float = FAR_STATION) -> int:
        return int(np.argmin(np.abs(self.x - fraction * self.Lx)))


def load_fullmodel(run_dir) -> PatternRecord:
    """A full-model run folder (``series.h5`` and its journal)."""
    from fullmodel.output import read_series  # here: reading stored records needs no dolfinx

    d = read_series(run_dir)
    attrs = d["attrs"]
    periodic = attrs.get("mesh.sides") == "periodic"
    rows = slice(0, -1) if periodic else slice(None)  # y = Ly is y = 0 again

    def get(name):
        return d[name][:, rows, :] if name in d else None

    params = {k: (v.item() if hasattr(v, "item") else v) for k, v in attrs.items()}
    return PatternRecord(model="full", t=np.asarray(d["time"]), x=np.asarray(d["x"]),
                         y=np.asarray(d["y"])[rows], h=get("h"), A=get("A"),
                         h0=float(attrs["h0"]), A0=float(attrs["column_A"]),
                         periodic=periodic, params=params, Jx=get("Jx"), Jy=get("Jy"),
                         steps=d.get("steps"), step_columns=d.get("columns"),
                         directory=pathlib.Path(run_dir))


def load_thinlayer(run_dir) -> PatternRecord:
    """A thin-layer run folder (``fields.h5``: snapshots (t, x, y), periodic in y); the
    snapshots of a run that failed keep only those with finite h and A."""
    path = pathlib.Path(run_dir) / "fields.h5"
    with h5py.File(path, "r") as f:
        attrs = {k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()}
        t, x, y = f["t"][:], f["x"][:], f["y"][:]
        h = np.transpose(f["h"][:], (0, 2, 1)).astype(float)
        A = np.transpose(f["A"][:], (0, 2, 1)).astype(float)
    h0, A0 = float(attrs["state.h0"]), float(attrs["state.A0"])  # the uniform inflow state
    finite = np.isfinite(h).all(axis=(1, 2)) & np.isfinite(A).all(axis=(1, 2))
    t, h, A = t[finite], h[finite], A[finite]  # a run that blew up: the records before it
    params = {k.removeprefix("case."): v for k, v in attrs.items()}
    return PatternRecord(model="thin", t=t, x=x, y=y, h=h, A=A, h0=h0, A0=A0,
                         periodic=True, params=params, directory=pathlib.Path(run_dir))


def write_pattern_data(rec: PatternRecord, path, every: int = 1, stride=(1, 1),
                       sections=()) -> None:
    """The record (every ``every``-th time, every ``stride`` = (sx, sy)-th column and row,
    float32, gzip) with its parameters, and the far-station sections of
    :func:`secondary_flow`, in one h5 file for the notebooks."""
    keep = np.arange(0, rec.t.size, every)
    sx, sy = stride
    with h5py.File(path, "w") as f:
        f.attrs["model"] = rec.model
        f.attrs["h0"], f.attrs["A0"], f.attrs["periodic"] = rec.h0, rec.A0, rec.periodic
        for key, value in rec.params.items():
            f.attrs[f"params.{key}"] = value
        f["t"], f["x"], f["y"] = rec.t[keep], rec.x[::sx], rec.y[::sy]
        for name in ("h", "A", "Jx", "Jy"):
            field = getattr(rec, name)
            if field is not None:
                f.create_dataset(name, data=field[keep][:, ::sy, ::sx].astype(np.float32),
                                 compression="gzip", shuffle=True)
        if rec.steps is not None:
            f["steps"] = rec.steps
            f["steps"].attrs["columns"] = ",".join(rec.step_columns)
        for k, sec in enumerate(sections):
            g = f.create_group(f"sections/{k:03d}")
            g.attrs["t"], g.attrs["x"] = sec["t"], sec["x"]
            for name in ("y", "z", "vx", "vy", "vz"):
                g[name] = np.asarray(sec[name], dtype=np.float32)


def load_pattern_data(path) -> tuple[PatternRecord, list[dict]]:
    """What :func:`write_pattern_data` wrote: the record and its sections."""
    with h5py.File(path, "r") as f:
        a = dict(f.attrs)
        params = {k.removeprefix("params."): (v.item() if hasattr(v, "item") else v)
                  for k, v in a.items() if k.startswith("params.")}
        fields = {n: f[n][:].astype(float) if n in f else None for n in ("h", "A", "Jx", "Jy")}
        steps = f["steps"][:] if "steps" in f else None
        columns = f["steps"].attrs["columns"].split(",") if "steps" in f else None
        rec = PatternRecord(model=str(a["model"]), t=f["t"][:], x=f["x"][:], y=f["y"][:],
                            h0=float(a["h0"]), A0=float(a["A0"]), periodic=bool(a["periodic"]),
                            params=params, steps=steps, step_columns=columns,
                            directory=pathlib.Path(path).parent, **fields)
        sections = [{"t": float(g.attrs["t"]), "x": float(g.attrs["x"]),
                     **{n: g[n][:].astype(float) for n in ("y", "z", "vx", "vy", "vz")}}
                    for _, g in sorted(f["sections"].items())] if "sections" in f else []
    return rec, sections


# --- statistics ----------------------------------------------------------------------------

def window(rec: PatternRecord, t_from: float | None) -> np.ndarray:
    """Indices of the records with t >= t_from (default: the last half of the run)."""
    if t_from is None:
        t_from = 0.5 * rec.t[-1]
    idx = np.flatnonzero(rec.t >= t_from - 1e-9)
    if idx.size < 2:
        raise ValueError(f"fewer than two records after t = {t_from:.4g} "
                         f"(the run ends at t = {rec.t[-1]:.4g})")
    return idx


def modulation(rec: PatternRecord) -> dict:
    """rms over y of h - <h>_y (over h0) and of A - <A>_y (over A0), shaped (t, x)."""
    dh = rec.h - rec.h.mean(axis=1, keepdims=True)
    dA = rec.A - rec.A.mean(axis=1, keepdims=True)
    return {"h": np.sqrt((dh**2).mean(axis=1)) / rec.h0,
            "A": np.sqrt((dA**2).mean(axis=1)) / rec.A0}


def crossing_distance(x: np.ndarray, profile: np.ndarray, level: float) -> float | None:
    """The first x at which ``profile`` reaches ``level`` (linear between the records), or
    None if it never does or already does at the inlet."""
    above = np.flatnonzero(profile >= level)
    if above.size == 0 or above[0] == 0:
        return None
    i = above[0]
    return float(np.interp(level, profile[i - 1:i + 1], x[i - 1:i + 1]))


def downstream_profile(rec: PatternRecord, t_from=None, kappa_linear: float | None = None
                       ) -> dict:
    """Time-mean modulation against x; onset distance; linear-part rate; saturation test.

    The onset is where the mean h-modulation first reaches half its value at the far
    station.  The spatial rate is the slope of ln rms between 10 % and 50 % of that
    value (the linear part).  Saturated: the far-field modulation has grown to at least
    ``NONLINEAR_LEVEL``, it is steady in time (ln of its rms changes by less than
    ``STATIONARY_CHANGE`` over the window, from a linear fit), and the slope of ln rms
    between 0.7 Lx and the far station is below a fifth of ``kappa_linear`` (or of the
    fitted linear rate)."""
    idx = window(rec, t_from)
    mod = modulation(rec)
    mean_h = mod["h"][idx].mean(axis=0)
    mean_A = mod["A"][idx].mean(axis=0)
    far = rec.station()
    level = mean_h[far]
    x = rec.x

    def first_crossing(value):
        return crossing_distance(x, mean_h, value)

    x_onset = first_crossing(0.5 * level)
    lo, hi = first_crossing(0.1 * level), first_crossing(0.5 * level)
    rate = None
    if lo is not None and hi is not None and hi - lo > 2 * (x[1] - x[0]):
        sel = (x >= lo) & (x <= hi)
        rate = float(np.polyfit(x[sel], np.log(mean_h[sel]), 1)[0])
    tail = x >= 0.7 * rec.Lx
    tail &= x <= FAR_STATION * rec.Lx + 1e-9
    far_slope = float(np.polyfit(x[tail], np.log(np.maximum(mean_h[tail], 1e-300)), 1)[0])
    reference = kappa_linear if kappa_linear is not None else rate
    nonlinear = bool(level >= NONLINEAR_LEVEL)
    # In time: the relative change of the far-station modulation over the window (a fit
    # of ln rms against t); a front still passing is not a saturated state.
    far_t = mod["h"][idx, far]
    t_win = rec.t[idx]
    trend = float(np.polyfit(t_win, np.log(np.maximum(far_t, 1e-300)), 1)[0])
    change = float(abs(trend) * (t_win[-1] - t_win[0]))
    steady_in_time = bool(change < STATIONARY_CHANGE)
    return {
        "t_from": float(rec.t[idx[0]]), "t_to": float(rec.t[idx[-1]]), "records": int(idx.size),
        "x": x, "rms_h_over_h0": mean_h, "rms_A_over_A0": mean_A,
        "far_station_x": float(x[far]),
        "far_rms_h_over_h0": float(level), "far_rms_A_over_A0": float(mean_A[far]),
        "onset_x": x_onset, "linear_part_rate": rate, "far_field_rate": far_slope,
        "saturation_reference_rate": reference,
        "nonlinear": nonlinear,
        "far_rms_log_trend_per_time": trend, "far_rms_change_over_window": change,
        "steady_in_time": steady_in_time,
        "saturated": (None if reference is None
                      else bool(nonlinear and steady_in_time and far_slope < 0.2 * reference)),
        "far_rms_h_over_h0_against_t": mod["h"][:, far],
    }


def onset_distances(rec: PatternRecord, t_from: float, levels,
                    rate_window=(0.15, 0.55)) -> dict:
    """Where the time-mean modulation rms_y(δh)/h0 over t ≥ t_from first reaches each of
    ``levels`` (x_L; None where it never does), and the profile's growth rate: the slope
    of its logarithm over x/Lx in ``rate_window``."""
    idx = window(rec, t_from)
    profile = modulation(rec)["h"][idx].mean(axis=0)
    sel = (rec.x >= rate_window[0] * rec.Lx) & (rec.x <= rate_window[1] * rec.Lx)
    return {"t_from": float(rec.t[idx[0]]), "t_to": float(rec.t[idx[-1]]),
            "records": int(idx.size), "x": rec.x, "rms_h_over_h0": profile,
            "x_level": {f"{L:g}": crossing_distance(rec.x, profile, L)
                        for L in levels},
            "rate_window_x": [float(rec.x[sel][0]), float(rec.x[sel][-1])],
            "profile_rate": float(np.polyfit(rec.x[sel], np.log(profile[sel]), 1)[0])}


def onset_against_noise(eps, tables, levels) -> dict:
    """x_L = a + b ln(1/ε) for each level L over the runs (``tables``: their
    :func:`onset_distances`, None for a run not analysed) that reach it; κ = 1/b.  Linear
    amplification of an inlet amplitude ∝ ε predicts b = 1/κ at every L of the linear
    range."""
    fits = {}
    for L in levels:
        pts = [(np.log(1 / e), t["x_level"][f"{L:g}"]) for e, t in zip(eps, tables, strict=True)
               if t is not None and t["x_level"][f"{L:g}"] is not None]
        if len(pts) < 3:
            fits[f"{L:g}"] = {"points": len(pts), "slope": None}
            continue
        u, x = np.array(pts).T
        b, a = np.polyfit(u, x, 1)
        spread = float(np.sqrt(((x - a - b * u) ** 2).sum() / (u.size - 2)))
        fits[f"{L:g}"] = {"points": len(pts), "slope": float(b), "intercept": float(a),
                          "slope_stderr": spread / float(np.sqrt(((u - u.mean()) ** 2).sum())),
                          "residual_rms": spread, "kappa": float(1 / b) if b > 0 else None}
    return fits


def far_end_spectrum(rec: PatternRecord, t_from=None, station=None) -> dict:
    """Time-mean transverse power of δh at the far station; its dominant ky."""
    if not rec.periodic:
        raise ValueError("the transverse spectrum needs periodic sides")
    idx = window(rec, t_from)
    i = rec.station() if station is None else station
    dh = rec.h[idx, :, i] - rec.h[idx, :, i].mean(axis=1, keepdims=True)
    ny = dh.shape[1]
    power = (np.abs(np.fft.rfft(dh, axis=1)) ** 2).mean(axis=0) / ny**2
    ky = 2 * np.pi * np.arange(power.size) / rec.Ly
    m = int(np.argmax(power[1:]) + 1)
    centroid = float((ky[1:] * power[1:]).sum() / power[1:].sum()) if power[1:].sum() else None
    return {"ky": ky, "power": power, "dominant_mode": m, "dominant_ky": float(ky[m]),
            "dominant_wavelength": float(rec.Ly / m), "ky_centroid": centroid}


def _uniform(rec: PatternRecord, idx, field):
    t = rec.t[idx]
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 1e-9, dt)
    out = np.empty((grid.size,) + field.shape[1:])
    flat = field.reshape(field.shape[0], -1)
    for k in range(flat.shape[1]):
        out.reshape(grid.size, -1)[:, k] = np.interp(grid, t, flat[:, k])
    return grid, out


def autocorrelation(rec: PatternRecord, t_from=None, station=None, max_lag=None) -> dict:
    """C(τ) = <δh(y, t) δh(y, t+τ)> / <δh²> at the far station, and its 1/e time."""
    idx = window(rec, t_from)
    i = rec.station() if station is None else station
    dh = rec.h[idx, :, i] - rec.h[idx, :, i].mean(axis=1, keepdims=True)
    grid, u = _uniform(rec, idx, dh)
    n = grid.size
    max_lag = n // 2 if max_lag is None else min(n - 1, int(max_lag))
    var = (u**2).mean()
    C = np.array([(u[: n - k] * u[k:]).mean() / var for k in range(max_lag + 1)])
    below = np.flatnonzero(C < np.exp(-1.0))
    tau = float(grid[below[0]] - grid[0]) if below.size else None
    return {"lag": grid[: max_lag + 1] - grid[0], "C": C, "decorrelation_time": tau,
            "decorrelates_within_window": tau is not None}


def stripe_events(rec: PatternRecord, t_from=0.0, station=None, keep_fraction: float = 0.5
                  ) -> dict:
    """Crests of h(y) at a station against t (from ``t_from``): sign changes of δh / 2
    after keeping the lowest ``keep_fraction`` of the transverse modes; merges and splits
    between records."""
    idx = window(rec, t_from)
    i = rec.station() if station is None else station
    dh = rec.h[idx, :, i] - rec.h[idx, :, i].mean(axis=1, keepdims=True)
    if rec.periodic:
        spec = np.fft.rfft(dh, axis=1)
        spec[:, max(2, int(keep_fraction * spec.shape[1])):] = 0.0
        dh = np.fft.irfft(spec, n=dh.shape[1], axis=1)
        signs = np.sign(dh)
        changes = (signs != np.roll(signs, 1, axis=1)).sum(axis=1)
    else:
        signs = np.sign(dh)
        changes = (signs[:, 1:] != signs[:, :-1]).sum(axis=1)
    count = changes // 2
    diff = np.diff(count)
    return {"t": rec.t[idx], "crests": count, "merges": int(-diff[diff < 0].sum()),
            "splits": int(diff[diff > 0].sum())}


def crest_statistics(rec: PatternRecord, t_from=None, station=None) -> dict:
    """corr(h, A) and the depth-mean speed Jx/h on crests (δh > 0) against troughs."""
    idx = window(rec, t_from)
    i = rec.station() if station is None else station
    h, A = rec.h[idx, :, i], rec.A[idx, :, i]
    dh = h - h.mean(axis=1, keepdims=True)
    dA = A - A.mean(axis=1, keepdims=True)
    denom = np.sqrt((dh**2).sum() * (dA**2).sum())
    out = {"corr_h_A": float((dh * dA).sum() / denom) if denom > 0 else None}
    if rec.Jx is not None:
        speed = rec.Jx[idx, :, i] / h
        crest, trough = dh > 0, dh < 0
        out |= {"mean_speed_crests": float(speed[crest].mean()),
                "mean_speed_troughs": float(speed[trough].mean()),
                "corr_h_speed": float(np.corrcoef(dh.ravel(), speed.ravel())[0, 1])}
    return out


def thin_layer_of(rec: PatternRecord):
    """(thin-layer parameters, their ``ModelCoefficients``) at a run's operating point."""
    p = rec.params
    thin = thin_layer_params(delta0=p["physics.delta0"], beta=p["physics.beta"],
                             G=p["physics.G"], eta=p["physics.eta"],
                             alpha_y=p["physics.alpha_y"], J0=p["inlet.J0"])
    return thin, ModelCoefficients.from_params(thin)


def transverse_derivative(rec: PatternRecord, f: np.ndarray) -> np.ndarray:
    """∂y f of fields shaped (t, y, x): centred differences, periodic or one-sided at
    walls."""
    dy = float(rec.y[1] - rec.y[0])
    if rec.periodic:
        return (np.roll(f, -1, axis=1) - np.roll(f, 1, axis=1)) / (2 * dy)
    return np.gradient(f, dy, axis=1, edge_order=2)


def a_priori_fluxes(rec: PatternRecord, t_from=None, bins: int = 6) -> dict:
    """The thin-layer fluxes on the full model's h, A against its measured Jx, Jy.

    ∂y by second-order centred differences (periodic or one-sided at walls).  Errors are
    relative to the rms of the measured flux's transverse modulation for Jy and to the
    column state's J0 for Jx, binned by the local |δh|/h0."""
    if rec.Jx is None:
        raise ValueError("the a priori test needs the full model's measured fluxes")
    p = rec.params
    _, c = thin_layer_of(rec)
    idx = window(rec, t_from)
    h, A = rec.h[idx], rec.A[idx]
    h_y, A_y = transverse_derivative(rec, h), transverse_derivative(rec, A)
    Jx_thin = downhill_flux(h, A, c)
    Jy_thin = transverse_flux(h, A, h_y, A_y, c)
    Jx, Jy = rec.Jx[idx], rec.Jy[idx]
    J0 = float(p["inlet.J0"])
    dh = np.abs(h - h.mean(axis=1, keepdims=True)) / rec.h0
    Jy_scale = float(np.sqrt((Jy**2).mean())) or 1.0
    edges = np.quantile(dh, np.linspace(0, 1, bins + 1))
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = (dh >= lo) & (dh <= hi)
        rows.append({"dh_over_h0": [float(lo), float(hi)], "points": int(sel.sum()),
                     "Jx_rms_error_over_J0": float(np.sqrt(((Jx_thin - Jx)[sel]**2).mean()) / J0),
                     "Jx_mean_ratio": float(Jx_thin[sel].mean() / Jx[sel].mean()),
                     "Jy_rms_error_over_rms_Jy": float(
                         np.sqrt(((Jy_thin - Jy)[sel]**2).mean()) / Jy_scale)})
    # Jy's two terms apart: which one carries the measured flux?
    grad_h = -c.alpha1 * h * h * A * h_y
    grad_A = c.alpha2 * h**3 * A_y
    basis = np.stack([grad_h.ravel(), grad_A.ravel()], axis=1)
    weights, *_ = np.linalg.lstsq(basis, Jy.ravel(), rcond=None)
    return {"coefficients": {"mu": c.mu, "alpha1": c.alpha1, "alpha2": c.alpha2},
            "Jx_rms_error_over_J0": float(np.sqrt(((Jx_thin - Jx)**2).mean()) / J0),
            "Jy_rms_error_over_rms_Jy": float(np.sqrt(((Jy_thin - Jy)**2).mean()) / Jy_scale),
            "Jy_best_fit_factors": {"alpha1_term": float(weights[0]),
                                    "alpha2_term": float(weights[1])},
            "by_amplitude": rows}


def secondary_flow(run_dir, x_station: float, snapshot: pathlib.Path | None = None,
                   periodic: bool = True) -> dict:
    """(v_y, v_z) in the y-z section x = x_station of the last (or given) XDMF snapshot.

    The section's nodes are the mesh vertices of that column (the mesh is a structured
    slab whose vertices keep their x and y as it moves).  Returns the section and the
    rolls' measures: the rms of v_y and v_z; corr(v_z at mid-depth, δh) (it also carries
    the kinematic part of v_z where the surface moves or slopes downhill); corr(∂y v_y at
    the surface, δh) (> 0: the surface flow leaves the crests); corr(v_y low, v_y top)
    (< 0: an overturning roll); v_x at the surface on crests and troughs."""
    run_dir = pathlib.Path(run_dir)
    if snapshot is None:
        snaps = sorted(run_dir.glob("fields_*.h5"))
        if not snaps:
            raise FileNotFoundError(f"{run_dir}: no XDMF snapshot fields_*.h5")
        snapshot = snaps[-1]
    with h5py.File(snapshot, "r") as f:
        X = f["Mesh/mesh/geometry"][:]
        # dolfinx names a time's dataset by the time with "_" for the point.
        key = max(f["Function/velocity"].keys(), key=lambda k: float(k.replace("_", ".")))
        v = f[f"Function/velocity/{key}"][:]
        t = float(key.replace("_", "."))
    xs = np.unique(np.round(X[:, 0], 9))
    x_at = xs[np.argmin(np.abs(xs - x_station))]
    sel = np.abs(X[:, 0] - x_at) < 1e-6
    Y, Z, V = X[sel, 1], X[sel, 2], v[sel]
    ys = np.unique(np.round(Y, 9))
    ny = ys.size
    order = np.lexsort((Z, np.round(Y, 9)))
    nz = sel.sum() // ny
    Y, Z, V = (a[order].reshape(ny, nz, *a.shape[1:]) for a in (Y, Z, V))
    if periodic:
        Y, Z, V = Y[:-1], Z[:-1], V[:-1]
    sec = {"snapshot": snapshot.name, "t": t, "x": float(x_at), "y": Y, "z": Z,
           "vy": V[..., 1], "vz": V[..., 2], "vx": V[..., 0]}
    return sec | section_statistics(sec)


def section_statistics(sec: dict) -> dict:
    """The rolls' measures of one y-z section (``y``, ``z``, ``vx``, ``vy``, ``vz`` shaped
    (ny, nz), the levels from the bottom up): see :func:`secondary_flow`."""
    Y, Z = np.asarray(sec["y"]), np.asarray(sec["z"])
    V = np.stack([np.asarray(sec[k]) for k in ("vx", "vy", "vz")], axis=-1)
    nz = Z.shape[1]
    h = Z[:, -1]
    dh = h - h.mean()
    vz_mid = V[:, nz // 2, 2]
    vy_top = V[:, -1, 1]

    def corr(a, b):
        return float(np.corrcoef(a, b)[0, 1]) if a.std() > 0 and b.std() > 0 else None

    # ∂y v_y at the surface > 0 on a crest: the surface flow leaves the crest.
    div_top = np.gradient(vy_top, Y[:, -1])
    return {"rms_vy": float(np.sqrt((V[..., 1]**2).mean())),
            "rms_vz": float(np.sqrt((V[..., 2]**2).mean())),
            "corr_vz_mid_h": corr(vz_mid, dh), "corr_surface_divergence_h": corr(div_top, dh),
            # < 0: the flow across turns over (a roll), the lowest interior level against
            # the surface
            "corr_vy_low_top": corr(V[:, 1, 1], vy_top) if nz > 2 else None,
            "corr_surface_vx_h": corr(V[:, -1, 0], dh),
            "surface_vx_crests": float(V[dh > 0, -1, 0].mean()),
            "surface_vx_troughs": float(V[dh < 0, -1, 0].mean())}


def secondary_flow_series(run_dir, x_station: float, t_from: float = 0.0,
                          periodic: bool = True) -> list[dict]:
    """:func:`secondary_flow` of every XDMF snapshot from ``t_from`` on, in time order."""
    sections = [secondary_flow(run_dir, x_station, snapshot=snap, periodic=periodic)
                for snap in sorted(pathlib.Path(run_dir).glob("fields_*.h5"))]
    return [s for s in sections if s["t"] >= t_from - 1e-9]


SECTION_MEASURES = ("rms_vy", "rms_vz", "corr_vz_mid_h", "corr_surface_divergence_h",
                    "corr_vy_low_top", "corr_surface_vx_h", "surface_vx_crests",
                    "surface_vx_troughs")


def secondary_flow_window(sections: list[dict], t_from: float) -> dict:
    """The roll measures (:func:`section_statistics`) of the sections from ``t_from`` on
    (the last section if none is that late): each against t, and their means."""
    late = [s for s in sections if s["t"] >= t_from - 1e-9] or sections[-1:]
    stats = [s | section_statistics(s) for s in late]
    return {"t": [s["t"] for s in stats], "x": stats[-1]["x"] if stats else None,
            **{k: [s[k] for s in stats] for k in SECTION_MEASURES},
            **{f"mean_{k}": float(np.mean([s[k] for s in stats if s[k] is not None]))
               for k in SECTION_MEASURES if any(s[k] is not None for s in stats)}}


def mass_and_mesh(rec: PatternRecord) -> dict:
    """Mass balance of the steps and the height range (the layered mesh's quality): over
    the whole record, against t, and the rate at which the thinnest point thins over the
    record's last quarter (d(h_min/h0)/dt, a least-squares slope; < 0: troughs draining)."""
    h_min_t = rec.h.min(axis=(1, 2)) / rec.h0
    last = rec.t >= rec.t[0] + 0.75 * (rec.t[-1] - rec.t[0])
    out = {"h_min_over_h0": float(rec.h.min() / rec.h0),
           "h_max_over_h0": float(rec.h.max() / rec.h0),
           "h_min_over_h0_against_t": h_min_t,
           "h_max_over_h0_against_t": rec.h.max(axis=(1, 2)) / rec.h0,
           "h_min_rate_last_quarter": float(np.polyfit(rec.t[last], h_min_t[last], 1)[0])
           if last.sum() >= 2 else None}
    if rec.steps is not None and rec.step_columns:
        col = {name: k for k, name in enumerate(rec.step_columns)}
        err = np.abs(rec.steps[:, col["mass_error"]])
        out |= {"steps": int(rec.steps.shape[0]), "max_mass_error": float(err.max()),
                "mean_dt": float(rec.steps[:, col["dt"]].mean()),
                "wall_per_step": float(rec.steps[:, col["wall"]].mean())}
    if "mesh.nz" in rec.params:  # a layered mesh: the thinnest layer against dx
        dz_min = rec.h.min() / int(rec.params["mesh.nz"])
        out["largest_cell_aspect_ratio"] = float((rec.Lx / (rec.x.size - 1)) / dz_min)
    return out


def grid_scale(rec: PatternRecord, shortest_resolved: float = 3.0) -> dict:
    """How much of h lives at the grid's own scale, against t: the largest amplitude,
    over the stations x, of the transverse modes shorter than ``shortest_resolved`` grid
    spacings (relative to h0; with periodic sides, a cosine of amplitude a at such a ky
    counts a), and the largest second differences |δ²h|/h0 across y and along x.  A
    resolved state keeps these small against its modulation; a pit or a front one or two
    columns wide does not, and then the mesh, not the model, shapes the troughs."""
    out = {"t": rec.t,
           "max_second_difference_y": np.abs(np.diff(rec.h, 2, axis=1)).max(axis=(1, 2))
           / rec.h0,
           "max_second_difference_x": np.abs(np.diff(rec.h, 2, axis=2)).max(axis=(1, 2))
           / rec.h0,
           "shortest_resolved_spacings": shortest_resolved}
    if rec.periodic:
        ny = rec.h.shape[1]
        coeff = np.fft.rfft(rec.h, axis=1) / ny
        m = np.arange(coeff.shape[1])
        amplitude = np.where((m == 0) | (2 * m == ny), 1.0, 2.0)[None, :, None] * np.abs(coeff)
        short = m > ny / shortest_resolved  # wavelength Ly/m below shortest_resolved dy
        out["max_short_mode_amplitude"] = amplitude[:, short, :].max(axis=(1, 2)) / rec.h0
    return out


def summarize(rec: PatternRecord, t_from=None, kappa_linear=None) -> dict:
    """Every statistic of one run (arrays included; ``json_dumps`` writes them)."""
    out = {"model": rec.model, "directory": str(rec.directory), "h0": rec.h0, "A0": rec.A0,
           "Lx": rec.Lx, "Ly": rec.Ly, "t_end": float(rec.t[-1]),
           "downstream": downstream_profile(rec, t_from, kappa_linear),
           "stripes": stripe_events(rec, t_from), "crests": crest_statistics(rec, t_from),
           "autocorrelation": autocorrelation(rec, t_from), "mass_and_mesh": mass_and_mesh(rec),
           "grid_scale": grid_scale(rec)}
    if rec.periodic:
        out["spectrum"] = far_end_spectrum(rec, t_from)
    if rec.Jx is not None:
        out["a_priori_fluxes"] = a_priori_fluxes(rec, t_from)
    return out


def scalars(summary: dict) -> dict:
    """The summary without its arrays (for a table or a log line)."""
    def strip(d):
        return {k: strip(v) if isinstance(v, dict) else v for k, v in d.items()
                if not isinstance(v, np.ndarray)}
    return strip(summary)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m comparison.saturation",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="a full-model run folder (series.h5)")
    ap.add_argument("--thinlayer", help="a thin-layer run folder of the same chute")
    ap.add_argument("--t-from", type=float, help="start of the analysis window "
                    "(default: the last half of each run)")
    ap.add_argument("--kappa", type=float, help="linear spatial rate for the saturation test")
    ap.add_argument("--output", required=True, help="folder for saturation.json and figures")
    args = ap.parse_args(argv)
    out = pathlib.Path(args.output)
    try:
        full = load_fullmodel(args.run)
        result = {"full": summarize(full, args.t_from, args.kappa)}
        try:
            result["full"]["secondary_flow"] = secondary_flow(
                args.run, FAR_STATION * full.Lx, periodic=full.periodic)
        except FileNotFoundError as exc:
            result["full"]["secondary_flow"] = {"error": str(exc)}
        records = {"full": full}
        if args.thinlayer:
            records["thin"] = load_thinlayer(args.thinlayer)
            result["thin"] = summarize(records["thin"], args.t_from, args.kappa)
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    (out / "saturation.json").write_text(json_dumps(result, indent=1))
    from .saturation_plots import plot_all  # matplotlib only when figures are made
    for path in plot_all(records, result, out):
        print(path)
    print(json_dumps({k: scalars(v) for k, v in result.items()}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
