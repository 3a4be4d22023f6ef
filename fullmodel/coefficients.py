r"""The thin-layer flux coefficients μ, α1, α2 measured from the full 3D Stokes flow.

Each is the depth-integrated flux of a frozen order parameter, on a chute mesh
(:mod:`fullmodel.flow`), divided by what the thin-layer flux law says it is:

- **μ**: flat layer h = 1, ρ = 1 - A sin(πz/2h) with A = 1 (the flow is linear
  in 1 - ρ), G = η = 1, α = 0; sides are smooth walls, the ends natural, where
  the uniform flow satisfies the traction condition exactly.  μ = ⟨Jx⟩ / (h³A).
- **α2**: flat layer, ρ = 1 - cos(ky) sin(πz/2h) (the response to the mode
  A = cos(ky)), G = 0, αy = η = 1; all four sides smooth walls, the chute half
  a wavelength wide (Ly = π/k) so the cosine mode fits the walls.  The law
  Jy = α2 h³ ∂yA = -α2 h³ k sin(ky) is tested against the sin(ky) Fourier
  coefficient of Jy: J1 = ∫ vy sin(ky) dV / ∫ sin²(ky) dA, α2 = -J1/(h³k).
- **α1**: surface h = 1 + ε cos(ky), ρ = 1 - sin(πz/2h(y)) (A = 1), same walls.
  The law Jy = -α1 h² A ∂y h gives J1 = α1 ε k to first order in ε; the
  symmetric difference (J1(ε) - J1(-ε))/2 removes the O(ε²) part.

The thin-layer values are the long-wave limit.  Each coefficient is measured
at wavenumbers k, k/2, k/4 (kh ≪ 1) with ny cells per half-wavelength and
extrapolated to k → 0 by a fit a0 + a1 k² + a2 k⁴ (the corrections are even in
k); μ needs no extrapolation.  The error estimate is the difference between the
finest two meshes plus, for α, the change of the extrapolated value when the
largest k is dropped.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import ufl
from dolfinx import fem
from mpi4py import MPI
from petsc4py import PETSc

from common.ansatz import ansatz_integrals
from common.logs import get_logger
from geometry import build_chute

from .flow import FlowProblem
from .params import CLOSURES, Physics

log = get_logger(__name__)


@dataclasses.dataclass(frozen=True)
class Measurement:
    """One flux measurement: the value and the run that made it."""

    name: str
    value: float
    k: float | None
    nz: int
    ny: int
    closure: str
    dofs: int
    iterations: int
    seconds: float


def _flat_surface(msh, h0):
    return fem.Constant(msh, PETSc.ScalarType(h0))


def measure_mu(nz: int, *, nx: int = 2, ny: int = 2, grading: float = 1.0, solver="direct",
               comm=MPI.COMM_WORLD) -> Measurement:
    """μ in units of G/η: ⟨Jx⟩/(h³A) for the exact ansatz on a flat layer h = 1."""
    t0 = time.perf_counter()
    chute = build_chute(1.0, 1.0, 1.0, nx, ny, nz, grading=grading, comm=comm)
    z = ufl.SpatialCoordinate(chute.msh)[2]
    rho = 1 - ufl.sin(math.pi * z / 2)
    flow = FlowProblem(chute, rho, _flat_surface(chute.msh, 1.0), Physics(G=1.0, eta=1.0),
                       walls=("sides",), solver=solver, prefix="mu_")
    u, _, record = flow.solve()
    value = flow.integrate(u[0]) / (chute.Lx * chute.Ly)
    return Measurement("mu", value, None, nz, ny, "-", record.dofs, record.iterations,
                       time.perf_counter() - t0)


def _transverse_flux_mode(flow: FlowProblem, k: float, Lx: float, Ly: float) -> float:
    """J1, the sin(ky) Fourier coefficient of Jy(y) = ∫ vy dz."""
    y = ufl.SpatialCoordinate(flow.chute.msh)[1]
    return flow.integrate(flow.u[1] * ufl.sin(k * y)) / (Lx * Ly / 2)


def measure_alpha2(k: float, nz: int, *, ny: int = 16, closure: str = "paper",
                   grading: float = 1.0, solver="direct", comm=MPI.COMM_WORLD) -> Measurement:
    """α2 in units of αy/η at wavenumber k (flat layer h = 1)."""
    t0 = time.perf_counter()
    Lx, Ly = 1.0, math.pi / k
    chute = build_chute(Lx, Ly, 1.0, 1, ny, nz, grading=grading, comm=comm)
    X = ufl.SpatialCoordinate(chute.msh)
    rho = 1 - ufl.cos(k * X[1]) * ufl.sin(math.pi * X[2] / 2)
    physics = Physics(G=0.0, alpha_y=1.0, eta=1.0, closure=closure)
    flow = FlowProblem(chute, rho, _flat_surface(chute.msh, 1.0), physics,
                       walls=("sides", "ends"), solver=solver, prefix="alpha2_")
    _, _, record = flow.solve()
    J1 = _transverse_flux_mode(flow, k, Lx, Ly)
    return Measurement("alpha2", -J1 / k, k, nz, ny, closure, record.dofs, record.iterations,
                       time.perf_counter() - t0)


def measure_alpha1(k: float, nz: int, *, ny: int = 16, eps: float = 0.02,
                   closure: str = "paper", grading: float = 1.0, solver="direct",
                   comm=MPI.COMM_WORLD) -> Measurement:
    """α1 in units of αy/η at wavenumber k: surface h = 1 ± ε cos(ky), A = 1."""
    t0 = time.perf_counter()
    Lx, Ly = 1.0, math.pi / k
    J1 = {}
    dofs = iterations = 0
    for sign in (+1, -1):
        amp = sign * eps
        chute = build_chute(Lx, Ly, lambda x, y, a=amp: 1.0 + a * np.cos(k * y), 1, ny, nz,
                            grading=grading, comm=comm)
        X = ufl.SpatialCoordinate(chute.msh)
        h = 1.0 + amp * ufl.cos(k * X[1])
        rho = 1 - ufl.sin(math.pi * X[2] / (2 * h))
        physics = Physics(G=0.0, alpha_y=1.0, eta=1.0, closure=closure)
        flow = FlowProblem(chute, rho, h, physics, walls=("sides", "ends"), solver=solver,
                           prefix="alpha1_")
        _, _, record = flow.solve()
        J1[sign] = _transverse_flux_mode(flow, k, Lx, Ly)
        dofs, iterations = record.dofs, max(iterations, record.iterations)
    value = (J1[+1] - J1[-1]) / 2 / (eps * k)
    return Measurement("alpha1", value, k, nz, ny, closure, dofs, iterations,
                       time.perf_counter() - t0)


def long_wave_limit(ks, values) -> tuple[float, float]:
    """Extrapolate a(k) = a0 + a1 k² + a2 k⁴ to k = 0; returns (a0, change when the largest
    k is dropped) — the second is the extrapolation's error estimate."""
    ks, values = np.asarray(ks, float), np.asarray(values, float)
    order = np.argsort(ks)
    ks, values = ks[order], values[order]

    def fit(kk, vv):
        deg = min(len(kk) - 1, 2)
        M = np.vstack([kk ** (2 * j) for j in range(deg + 1)]).T
        return np.linalg.lstsq(M, vv, rcond=None)[0][0]

    a0 = fit(ks, values)
    a0_less = fit(ks[:-1], values[:-1]) if len(ks) > 2 else values[0]
    return float(a0), float(abs(a0 - a0_less))


def measure_all(nz: int = 8, *, k: float = 0.2, ny: int = 32, levels: int = 2,
                closures=CLOSURES, solver="direct", comm=MPI.COMM_WORLD) -> dict:
    """μ, α1 (per closure) and α2 with error estimates, as a JSON-ready dict.

    Meshes nz/2ᵐ, m = levels-1 … 0 give the mesh-error estimate (|finest - next|);
    α's long-wave limit uses k, k/2, k/4 on the finest mesh, and its mesh error
    compares (nz, ny) with (nz/2, ny/2) at k/4: under the traction_free closure
    the faceted surface makes an O(Δy²) error (ny 16 → 32 → 64 at k = 0.1:
    α1 changes by 1.2e-3, then 3.0e-4).
    """
    ref = ansatz_integrals()
    nzs = [max(1, nz // 2**m) for m in reversed(range(levels))]
    out: dict = {"units": {"mu": "G/eta", "alpha1": "alpha_y/eta", "alpha2": "alpha_y/eta"},
                 "mesh": {"nz": nzs, "ny_per_half_wavelength": ny, "k": [k, k / 2, k / 4]}}

    mus = [measure_mu(n, solver=solver, comm=comm) for n in nzs]
    out["mu"] = {"value": mus[-1].value,
                 "error_estimate": abs(mus[-1].value - mus[-2].value) if levels > 1 else None,
                 "thin_layer": ref.mu, "by_nz": {m.nz: m.value for m in mus}}

    def alpha(measure, **kw):
        finest = [measure(kk, nz, ny=ny, solver=solver, comm=comm, **kw)
                  for kk in (k, k / 2, k / 4)]
        a0, extrap_err = long_wave_limit([m.k for m in finest], [m.value for m in finest])
        mesh_err = 0.0
        if levels > 1:
            coarse = measure(k / 4, nzs[-2], ny=ny // 2, solver=solver, comm=comm, **kw)
            mesh_err = abs(finest[-1].value - coarse.value)
        return {"value": a0, "error_estimate": extrap_err + mesh_err,
                "by_k": {m.k: m.value for m in finest}}

    out["alpha2"] = alpha(measure_alpha2, closure="paper") | {"thin_layer": ref.alpha2}
    out["alpha1"] = {c: alpha(measure_alpha1, closure=c) for c in closures}
    out["alpha1"]["thin_layer"] = ref.alpha1
    log.info("mu %.6f (thin layer %.6f), alpha2 %.6f (%.6f), alpha1 %s (%.6f)",
             out["mu"]["value"], ref.mu, out["alpha2"]["value"], ref.alpha2,
             {c: round(out["alpha1"][c]["value"], 6) for c in closures}, ref.alpha1)
    return out
