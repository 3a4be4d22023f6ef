"""What the validation report computes, as a typed record (``ReportConfig``).

The operating point is one set of physical parameters shared by both models; the
reduced model's parameters follow from it (``comparison.parameters.thin_layer_params``).
Every results file of a report carries ``ReportConfig.to_dict()`` and the renderer
refuses files whose configs differ.  Presets next to this module: ``coarse.toml`` (the main job,
minutes on 2 cores), ``full.toml`` (research resolution) and ``tiny.toml`` (seconds: the
tests and the notebook's short mode).
"""

from __future__ import annotations

import dataclasses
import pathlib

from common.records import ConfigError, Record, param

PRESETS = {name: pathlib.Path(__file__).with_name(f"{name}.toml")
           for name in ("tiny", "coarse", "full")}


@dataclasses.dataclass(frozen=True)
class Point(Record):
    """The operating point of both models."""

    delta0: float = param(1.5, "control parameter δ0 of a flat layer", range=(0.0, 2.0))
    G: float = param(0.2, "downhill gravity g sin φ (the thin-layer μ is 0.1206 G/η)",
                     range=(0.0, None), open_low=True)
    eta: float = param(1.0, "viscosity η", range=(0.0, None), open_low=True)
    alpha_y: float = param(0.5, "αy: lateral normal-stress response to fluidization",
                           range=(0.0, None))
    beta: float = param(3.14, "slope coupling β in δ = δ0 - β ∂x h", range=(0.0, None))
    J0: float = param(0.2, "downhill flux at the inlet", range=(0.0, None), open_low=True)

    def validate(self) -> None:
        if self.delta0 >= 2.0:
            raise ConfigError("point.delta0 must be < 2")


@dataclasses.dataclass(frozen=True)
class Columns(Record):
    """Flat-layer columns (1D), section 1 and 3."""

    cells: int = param(64, "P2 cells of the column", range=(8, 4096))
    deltas: tuple[float, ...] = param((1.2, 1.5, 1.8), "δ of the A0(h0) curves")
    h_factors: tuple[float, ...] = param((1.05, 1.2, 1.5, 2.0, 3.0),
                                         "h / h_c of the upper-branch columns")
    fold_deltas: tuple[float, ...] = param((1.0, 1.2, 1.4, 1.6, 1.8),
                                           "δ at which the full model's fold flux is found")
    phase_points: int = param(25, "reduced phase diagram: grid points per axis",
                              range=(3, 400))


@dataclasses.dataclass(frozen=True)
class Coefficients(Record):
    """μ, α1, α2 from 3D Stokes flows (section 2)."""

    nz: int = param(4, "layers of the finest mesh", range=(1, 256))
    ny: int = param(16, "cells per half wavelength in y", range=(2, 1024))
    k: float = param(0.2, "largest wavenumber of the long-wave fit (k, k/2, k/4)",
                     range=(0.0, None), open_low=True)
    levels: int = param(2, "meshes nz/2^m for the mesh-error estimate", range=(1, 6))


@dataclasses.dataclass(frozen=True)
class Growth(Record):
    """Transverse growth rates λ(ky) of an x-uniform layer (section 4)."""

    ky: tuple[float, ...] = param((0.1, 0.2, 0.3), "wavenumbers of the full-model runs")
    nz: int = param(4, "layers", range=(1, 256))
    ny: int = param(8, "cells per half wavelength", range=(2, 1024))
    t_end: float = param(60.0, "run length (λ fitted on the second half)",
                         range=(0.0, None), open_low=True)
    amplitude: float = param(1e-3, "relative initial perturbation", range=(0.0, 0.1),
                             open_low=True)


@dataclasses.dataclass(frozen=True)
class Spatial(Record):
    """Downstream growth of a steady inlet mode cos(k0 y) in a chute (section 4)."""

    k0: float = param(0.215, "transverse wavenumber of the forcing (chute width π/k0)",
                      range=(0.0, None), open_low=True)
    Lx: float = param(48.0, "chute length", range=(0.0, None), open_low=True)
    nx: int = param(24, "cells along x", range=(2, 4096))
    ny: int = param(6, "cells along y", range=(2, 4096))
    nz: int = param(3, "layers", range=(1, 256))
    eps: float = param(2e-4, "forcing amplitude ε", range=(0.0, 0.1), open_low=True)
    t_end: float = param(200.0, "run length", range=(0.0, None), open_low=True)
    fit: tuple[float, ...] = param((0.4, 0.9), "x/Lx window of the exponential fit (past "
                                   "the inlet's decaying modes, before the outlet's layer)")

    def validate(self) -> None:
        if len(self.fit) != 2 or not 0.0 <= self.fit[0] < self.fit[1] <= 1.0:
            raise ConfigError(f"spatial.fit must be two fractions 0 ≤ a < b ≤ 1, got "
                              f"{list(self.fit)}")


@dataclasses.dataclass(frozen=True)
class Chute(Record):
    """The pattern chute, run with both models (section 5)."""

    Lx: float = param(64.0, "chute length", range=(0.0, None), open_low=True)
    Ly: float = param(20.0, "chute width (full model: walls; thin layer: periodic)",
                      range=(0.0, None), open_low=True)
    nx: int = param(32, "full model: cells along x", range=(2, 4096))
    ny: int = param(12, "full model: cells along y", range=(2, 4096))
    nz: int = param(4, "full model: layers", range=(1, 256))
    eps: float = param(0.02, "inlet noise amplitude ε (full model: flux and 1-ρ; thin layer: "
                       "A, with ε A0)", range=(0.0, 1.0))
    seed: int = param(1, "noise seed", range=(0, None))
    t_end: float = param(240.0, "run length", range=(0.0, None), open_low=True)
    thin_dx: float = param(0.5, "thin layer: cell size in x", range=(0.0, None),
                           open_low=True)
    thin_ny: int = param(64, "thin layer: Fourier points in y", range=(4, 4096))
    thin_dt: float = param(0.25, "thin layer: time step", range=(0.0, None), open_low=True)


STORED_STUDIES = ("benchmarks/results/saturation/report_point_dx1.5",
                  "benchmarks/results/saturation/gn0.35_stationary")
STORED_TEMPORAL = ("benchmarks/results/saturation/temporal/temporal.json",
                   "benchmarks/results/saturation/temporal/gn0.35_ny10-80.json",
                   "benchmarks/results/saturation/temporal/beyond_edge.json")


@dataclasses.dataclass(frozen=True)
class Saturation(Record):
    """The nonlinear stage (section 7), from stored saturation studies and temporal
    records."""

    studies: tuple[str, ...] = param(
        STORED_STUDIES, "folders made by benchmarks/saturation_study.py (saturation.json and "
        "pattern_full.h5), relative to the repository or absolute; their runs take hours, "
        "so the report reads them, recomputes their statistics from the stored fields and "
        "refuses a study whose stored numbers do not follow from its fields")
    temporal: tuple[str, ...] = param(
        STORED_TEMPORAL, "records made by benchmarks/saturation_temporal.py --store-fields "
        "(NAME.json beside NAME_fields.h5: x-uniform stripes grown in time), relative to "
        "the repository or absolute; the report recomputes each run's growth and thinning "
        "from the stored fields and refuses a record that does not follow from them")


@dataclasses.dataclass(frozen=True)
class ReportConfig(Record):
    """The whole validation report."""

    name: str = param("coarse", "label of this configuration (shown in the report)")
    stokes: str = param("direct", "Stokes solver of the chute runs (fullmodel.params.Solver): "
                        "'factored' (a MUMPS factorization kept across steps), 'direct' "
                        "(MUMPS every step) or 'iterative' (Krylov + block AMG, for meshes "
                        "whose factorization does not fit)",
                        choices=("factored", "direct", "iterative"))
    point: Point = param(Point(), "the operating point")
    columns: Columns = param(Columns(), "flat-layer columns")
    coefficients: Coefficients = param(Coefficients(), "flux coefficients")
    growth: Growth = param(Growth(), "transverse growth rates")
    spatial: Spatial = param(Spatial(), "spatial growth of a forced inlet mode")
    chute: Chute = param(Chute(), "the pattern chute")
    saturation: Saturation = param(Saturation(), "the nonlinear stage: stored pattern studies")


def load(path_or_preset) -> ReportConfig:
    """A preset name ('coarse', 'full') or a TOML file."""
    path = PRESETS.get(str(path_or_preset), path_or_preset)
    path = pathlib.Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such report configuration (presets: "
                          f"{', '.join(PRESETS)})")
    return ReportConfig.from_toml(path)

