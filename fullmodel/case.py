"""Case files of time-dependent full-model runs: ``python -m fullmodel run case.toml``.

A case is a TOML file with the tables below (every key optional; defaults shown by
``Case.describe()``, reproduced in ``fullmodel/cases/README.md``).  Unknown keys,
wrong types and out-of-range values are rejected with one message listing every
problem, before anything is computed or written.

    [mesh]      Lx, Ly, nx, ny, nz, grading, diagonal, ends ("inflow" | "walls" | "periodic"),
                sides, partition
    [physics]   G, Gn, eta, alpha_x, alpha_y, alpha_z, delta0, beta, closure
    [inlet]     J0, eps, seed, modes, correlation_time, forcing, forcing_mode, column_cells
    [initial]   h0, amplitude, mode_x, mode_y
    [time]      t_end, dt_initial, dt_min, dt_max, cfl, reaction_safety, diffusion_safety,
                hyperdiffusion, hyperdiffusion_y,
                growth, h_min_factor, h_max_factor, max_steps, max_retries, scheme, theta,
                mass_tolerance
    [solver]    stokes, rtol, newton_rtol, newton_max_it
    [output]    directory, xdmf_interval, series_interval, checkpoint_interval,
                log_interval

Units are the paper's (MODEL.md).  ``mesh.ends = "inflow"``: fixed flux J0 carried by
the column state at x = 0 (h0 found from J0), natural outflow at x = Lx.
``mesh.ends = "walls"``: closed smooth ends (vx = 0, no flux of h; for x-uniform
studies with G = 0), the layer starts from the column state of thickness
``initial.h0``.  ``mesh.ends = "periodic"``: x = Lx is identified with x = 0, a layer
without ends (the temporal problem of a uniform flow: no inlet, no noise, mass
conserved); it starts from the column state of thickness ``initial.h0``, or with
``initial.h0 = 0`` the one that carries ``inlet.J0``, perturbed by ``initial``.
``mesh.sides = "walls"``: smooth side walls; ``"periodic"``: y = Ly is
identified with y = 0 (``fullmodel.solvers.periodic``), and every transverse mode
cos(mπy/Ly) of the case (``initial.mode_y``, ``inlet.forcing_mode``) must then have an
even m; the inlet noise takes cos and sin of 2πmy/Ly.
"""

from __future__ import annotations

import dataclasses
import itertools
import tomllib

from common.records import ConfigError, Record, param

from .params import Physics, Solver


@dataclasses.dataclass(frozen=True)
class ChuteMesh(Record):
    Lx: float = param(16.0, "chute length (downhill)", units="length", range=(0.0, None),
                      open_low=True)
    Ly: float = param(8.0, "chute width (across)", units="length", range=(0.0, None),
                      open_low=True)
    nx: int = param(8, "cells along x", range=(1, 4096))
    ny: int = param(4, "cells along y", range=(1, 4096))
    nz: int = param(6, "layers in z", range=(1, 512))
    grading: float = param(1.0, "ratio of the top layer's thickness to the bottom layer's",
                           range=(1.0, 100.0))
    diagonal: str = param("alternating", "how the base rectangles are cut into triangles",
                          choices=("alternating", "alternating-left", "left", "right"))
    ends: str = param("inflow", "'inflow': fixed flux J0 at x = 0, outflow at x = Lx; "
                      "'walls': closed smooth ends (vx = 0); 'periodic': x = Lx identified "
                      "with x = 0 (an x-periodic layer: temporal studies)",
                      choices=("inflow", "walls", "periodic"))
    sides: str = param("walls", "sides y = 0, Ly: 'walls', smooth walls (vy = 0, "
                       "∂yρ = ∂yh = 0); 'periodic', y = Ly identified with y = 0",
                       choices=("walls", "periodic"))
    partition: str = param("graph", "how the cells are spread over the ranks: 'graph', "
                           "dolfinx's partitioner; 'columns', every column of cells on one "
                           "rank, in blocks of the nx × ny rectangles (for "
                           "solver.stokes_velocity_amg = 'columns': the graph partitioner "
                           "may cut flat cells between layers, README)",
                           choices=("graph", "columns"))


@dataclasses.dataclass(frozen=True)
class InletParams(Record):
    J0: float = param(2.0, "downhill flux at the inlet, ∫ vx dz (ends = 'inflow')",
                      units="length²/time", range=(0.0, None), open_low=True)
    eps: float = param(0.0, "amplitude ε of the inlet fluctuations f = 1 + ε ξ(y, t)",
                       range=(0.0, 0.5))
    seed: int = param(0, "seed of the inlet noise", range=(0, None))
    modes: int = param(4, "noise modes m = 0..modes: cos(mπy/Ly) between walls, cos and "
                       "sin of 2πmy/Ly with periodic sides", range=(0, 256))
    correlation_time: float = param(1.0, "knot spacing τ of the noise in time", units="time",
                                    range=(0.0, None), open_low=True)
    forcing: str = param("noise", "'noise': the random ξ(y, t); 'mode': the steady "
                         "ξ = cos(forcing_mode π y/Ly)", choices=("noise", "mode"))
    forcing_mode: int = param(1, "mode number of the steady forcing", range=(0, 256))
    column_cells: int = param(64, "cells (P2) of the 1D column problem of the inflow state",
                              range=(8, 4096))


@dataclasses.dataclass(frozen=True)
class Initial(Record):
    h0: float = param(0.0, "layer thickness of the initial column state when ends = 'walls' "
                      "or 'periodic' (with 'inflow', and 0 with 'periodic': the h0 that "
                      "carries J0)", units="length",
                      range=(0.0, None))
    amplitude: float = param(0.0, "relative perturbation a of the initial surface, "
                             "h = h0 (1 + a cos(mode_x π x/Lx) cos(mode_y π y/Ly))",
                             range=(-0.5, 0.5))
    mode_x: int = param(0, "x mode number of the initial perturbation", range=(0, None))
    mode_y: int = param(1, "y mode number of the initial perturbation", range=(0, None))


@dataclasses.dataclass(frozen=True)
class TimeParams(Record):
    t_end: float = param(20.0, "end time", units="time", range=(0.0, None), open_low=True)
    dt_initial: float = param(0.1, "first time step", units="time", range=(0.0, None),
                              open_low=True)
    dt_min: float = param(1e-5, "smallest admissible step: below it the run stops",
                          units="time", range=(0.0, None), open_low=True)
    dt_max: float = param(2.0, "largest step", units="time", range=(0.0, None), open_low=True)
    cfl: float = param(0.5, "surface CFL number ν = c Δt/Δx, c the kinematic "
                       "wave speed", range=(0.0, 2.0), open_low=True)
    reaction_safety: float = param(0.5, "Δt ≤ this / max|∂R/∂ρ| (the reaction rate)",
                                   range=(0.0, None), open_low=True)
    diffusion_safety: float = param(0.4, "Δt ≤ this / max(D (1/Δx² + 1/Δy²)), D = α1 h² A "
                                    "the lateral surface diffusivity", range=(0.0, None),
                                    open_low=True)
    hyperdiffusion: float = param(0.5, "ξ of the conservative fourth-difference damping of "
                                  "h along x: the 2Δx mode decays at ξ c/Δx (0: off)",
                                  range=(0.0, 2.0))
    hyperdiffusion_y: float = param(0.0, "ξ_y of the same damping of h across (along y), "
                                    "scaled by the same downhill speed c: the 2Δy mode "
                                    "decays at ξ_y c/Δy (0: off, the default)",
                                    range=(0.0, 2.0))
    growth: float = param(1.25, "largest ratio of consecutive steps", range=(1.0, 10.0))
    h_min_factor: float = param(0.25, "a step making h < h_min_factor·h0 is rejected",
                                range=(0.0, 1.0), open_low=True)
    h_max_factor: float = param(4.0, "a step making h > h_max_factor·h0 is rejected",
                                range=(1.0, None), open_low=True)
    max_steps: int = param(100000, "stop (with an error) after this many steps",
                           range=(1, None))
    max_retries: int = param(12, "halvings of a rejected step before the run stops",
                             range=(0, 60))
    scheme: str = param("ab2", "time scheme of h: 'ab2' (Adams–Bashforth 2) or 'euler'",
                        choices=("ab2", "euler"))
    theta: float = param(1.0, "θ of the order-parameter step (1 backward Euler, 0.5 CN)",
                         range=(0.5, 1.0))
    mass_tolerance: float = param(1e-9, "relative mass-balance error above which a step "
                                  "is logged as a warning", range=(0.0, 1.0), open_low=True)


@dataclasses.dataclass(frozen=True)
class Output(Record):
    directory: str = param("fullmodel-run", "output folder (relative to the working "
                           "directory); must not contain a previous run unless empty")
    xdmf_interval: float = param(0.0, "time between XDMF snapshots of ρ, v, p, h "
                                 "(0: only the first and the last)", units="time",
                                 range=(0.0, None))
    series_interval: float = param(0.0, "time between records of the h5py time series "
                                   "(0: every step)", units="time", range=(0.0, None))
    checkpoint_interval: int = param(10, "steps between checkpoints", range=(1, None))
    log_interval: int = param(1, "steps between progress lines", range=(1, None))


@dataclasses.dataclass(frozen=True)
class Case(Record):
    mesh: ChuteMesh = param(ChuteMesh(), "chute geometry and mesh")
    physics: Physics = param(Physics(), "physical parameters and surface closure")
    inlet: InletParams = param(InletParams(), "inflow and its noise")
    initial: Initial = param(Initial(), "initial state")
    time: TimeParams = param(TimeParams(), "time stepping")
    solver: Solver = param(Solver(), "solver settings")
    output: Output = param(Output(), "output")

    def validate(self) -> None:
        problems = []
        if self.mesh.ends == "inflow" and self.physics.G <= 0:
            problems.append("mesh.ends = 'inflow' needs physics.G > 0 (no flux without it)")
        if self.mesh.ends == "walls" and self.initial.h0 <= 0:
            problems.append("mesh.ends = 'walls' needs initial.h0 > 0")
        if self.mesh.ends == "periodic":
            if self.initial.h0 <= 0 and self.physics.G <= 0:
                problems.append("mesh.ends = 'periodic' with initial.h0 = 0 takes the h0 "
                                "that carries inlet.J0, which needs physics.G > 0")
            if self.initial.amplitude and self.initial.mode_x % 2:
                problems.append(f"initial.mode_x = {self.initial.mode_x}: cos(mπx/Lx) is not "
                                "periodic for odd m (mesh.ends = 'periodic' needs an even m)")
            if self.mesh.nx < 2:
                problems.append("mesh.ends = 'periodic' needs mesh.nx ≥ 2")
        if self.mesh.sides == "periodic":
            used = [("initial.mode_y", self.initial.mode_y)] if self.initial.amplitude else []
            if self.mesh.ends == "inflow" and self.inlet.forcing == "mode":
                used.append(("inlet.forcing_mode", self.inlet.forcing_mode))
            for name, m in used:
                if m % 2:
                    problems.append(f"{name} = {m}: cos(mπy/Ly) is not periodic for odd m "
                                    "(mesh.sides = 'periodic' needs an even m)")
            if self.mesh.ny < 2:
                problems.append("mesh.sides = 'periodic' needs mesh.ny ≥ 2")
        if (self.solver.stokes_velocity_matrix == "blocked" and self.solver.stokes == "iterative"
                and "periodic" in (self.mesh.sides, self.mesh.ends)):
            problems.append("solver.stokes_velocity_matrix = 'blocked' is not implemented "
                            "with periodic sides or ends (mesh.sides, mesh.ends)")
        t = self.time
        if not t.dt_min <= t.dt_initial <= t.dt_max:
            problems.append(f"time: need dt_min ≤ dt_initial ≤ dt_max, got {t.dt_min}, "
                            f"{t.dt_initial}, {t.dt_max}")
        if not self.output.directory.strip():
            problems.append("output.directory must not be empty")
        if problems:
            raise ConfigError("invalid parameters:\n  " + "\n  ".join(problems))


def load_case(path) -> Case:
    """Read and validate a case file (raises ConfigError with every problem)."""
    return Case.from_toml(path)


def _set_dotted(data: dict, key: str, value) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    table, _, name = key.rpartition(".")
    if not table:
        raise ConfigError(f"sweep key {key!r} must be 'table.key', e.g. 'inlet.eps'")
    out.setdefault(table, {})
    out[table] = dict(out[table]) | {name: value}
    return out


def load_sweep(path) -> list[tuple[dict, Case]]:
    """A case file with a ``[sweep]`` table: the cases of the Cartesian product.

    ``[sweep]`` maps dotted keys to lists of values, e.g. ``"inlet.eps" = [0.0, 0.01]``;
    case k writes to ``<output.directory>/run_KKK``.  Returns ``[(values, case), …]``;
    every case is validated first, and all problems are reported in one ConfigError.
    A file without ``[sweep]`` is the single case ``[({}, case)]``.
    """
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    sweep = data.pop("sweep", None)
    if sweep is None:
        return [({}, Case.from_dict(data))]
    if not isinstance(sweep, dict) or not sweep or not all(
            isinstance(v, list) and v for v in sweep.values()):
        raise ConfigError("[sweep] must map dotted keys to non-empty lists of values")
    keys = list(sweep)
    base = Case.from_dict(data).output.directory
    cases, problems = [], []
    for k, combo in enumerate(itertools.product(*(sweep[key] for key in keys))):
        values = dict(zip(keys, combo, strict=True))
        d = data
        for key, value in values.items():
            d = _set_dotted(d, key, value)
        d = _set_dotted(d, "output.directory", f"{base}/run_{k:03d}")
        try:
            cases.append((values, Case.from_dict(d)))
        except ConfigError as exc:
            problems.append(f"sweep case {k} {values}: {exc}")
    if problems:
        raise ConfigError("\n".join(problems))
    return cases
