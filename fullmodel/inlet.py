r"""The chute's inlet x = 0: the inflowing column state and its persistent noise.

The inflowing layer is the full model's own uniform steady state (``fullmodel.column``)
that carries the flux J0: h0 solves

    Jx(h0) = J0,   Jx(h) = ∫_0^h vx dz of the fluidized column of thickness h at δ0,

by a bracketed 1D root find (Brent) over :func:`fullmodel.column.solve_column`, started
from the thin-layer estimate μ h³ A(h) = J0.  At x = 0 the run holds, for t ≥ 0,

    h = h0,   ρ = 1 - f(y, t) (1 - ρ_col(z)),   v = (f(y, t) vx_col(z), 0, 0),
    f = 1 + ε ξ(y, t),

ξ a persistent random signal (:class:`InletNoise`): a few wall-compatible modes
cos(mπy/Ly), m = 0 … M (with periodic sides: cos and sin of 2πmy/Ly), with coefficients
that are independent standard normal numbers at the knots t_k = k τ (τ the correlation
time), interpolated linearly in between, scaled so that the mean square of ξ over y and
t is one. The knot values are drawn from ``numpy.random.SeedSequence([seed, k])``: the
signal is the same on every rank, for every number of ranks and every time step, and a
restarted run draws what the uninterrupted run would. (``inlet.forcing = "mode"``
replaces ξ by one steady mode cos(mπy/Ly), :class:`InletMode`.) ε = 0 gives f ≡ 1: the
clean column state, so that a uniform layer stays uniform.

The outlet x = Lx carries the natural (traction-free) condition of the closure and
∂n ρ = 0; the side walls y = 0, Ly are smooth walls (vy = 0, zero tangential
traction, ∂y ρ = 0, no flux of h), or periodic (``mesh.sides``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from dolfinx import fem
from scipy.optimize import brentq

from common.ansatz import MU
from common.logs import get_logger
from geometry import Chute, Tags

from .column import ColumnError, ColumnState, reduced_amplitude_guess, solve_column

log = get_logger(__name__)


class InletError(RuntimeError):
    """No column state carries the requested flux."""


def thin_layer_mu(G: float, eta: float) -> float:
    """μ = 2(π² - 8)/π³ · G/η, the thin-layer flux coefficient (only for the first guess)."""
    return MU * G / eta


def inflow_column(J0: float, delta: float, *, G: float = 1.0, eta: float = 1.0, n: int = 64,
                  grading: float = 1.0, xtol: float = 1e-10,
                  h_guess: float | None = None) -> ColumnState:
    """The fluidized column (upper branch) whose flux ∫ vx dz is ``J0``."""
    if not (J0 > 0 and G > 0):
        raise InletError(f"the inlet flux needs J0 > 0 and G > 0, got J0={J0}, G={G}")
    cache: dict[float, ColumnState | None] = {}

    def column(h):
        if h not in cache:
            try:
                cache[h] = solve_column(h, delta, G=G, eta=eta, n=n, grading=grading)
            except ColumnError:
                cache[h] = None
        return cache[h]

    def excess(h):
        state = column(h)
        return -J0 if state is None else state.Jx - J0

    if h_guess is None:  # thin layer: μ h³ A(h) = J0, A from the reduced cubic

        mu = thin_layer_mu(G, eta)
        hs = np.linspace(0.5, 50.0, 2000)
        flux = np.array([mu * h**3 * reduced_amplitude_guess(h, delta) for h in hs])
        h_guess = float(hs[np.argmin(np.abs(flux - J0))])
    lo, hi = h_guess / 1.1, h_guess * 1.1
    for _ in range(40):
        f_lo, f_hi = excess(lo), excess(hi)
        if f_lo < 0 < f_hi:
            break
        if f_lo >= 0:
            lo /= 1.2
        if f_hi <= 0:
            hi *= 1.2
    else:
        raise InletError(f"no column at δ = {delta} carries J0 = {J0} (searched h in "
                         f"[{lo:.3g}, {hi:.3g}])")
    h0 = brentq(excess, lo, hi, xtol=xtol, rtol=4 * np.finfo(float).eps)
    state = column(h0)
    if state is None or abs(state.Jx - J0) > 1e-6 * J0:
        # The bracket closed on the thinnest fluidized column, where the flux jumps from
        # 0 (ρ ≡ 1) to a finite value: J0 is below what any fluidized column carries.
        thinnest = state or column(h0 + 2 * xtol) or column(h0 * (1 + 1e-6))
        smallest = f"{thinnest.Jx:.4g}" if thinnest is not None else "a larger flux"
        raise InletError(f"no fluidized column at δ = {delta} carries J0 = {J0}: the "
                         f"thinnest one (h ≈ {h0:.4g}) carries {smallest}")
    log.info("inlet column: J0 = %g carried by h0 = %.10g (A = %.6g, δ = %g)", J0, h0,
             state.A, delta)
    return state


@dataclasses.dataclass(frozen=True)
class InletNoise:
    """ξ(y, t): persistent, reproducible random fluctuations across the inlet."""

    Ly: float
    seed: int = 0
    modes: int = 4  # M: modes cos(mπy/Ly), m = 0..M
    correlation_time: float = 1.0  # τ, the knot spacing
    periodic: bool = False  # modes cos(2πmy/Ly) and sin(2πmy/Ly) instead

    def _knot(self, k: int) -> np.ndarray:
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, k]))
        return rng.standard_normal(self.modes + 1 + (self.modes if self.periodic else 0))

    def coefficients(self, t: float) -> np.ndarray:
        s = max(t, 0.0) / self.correlation_time
        k = int(math.floor(s))
        w = s - k
        return (1 - w) * self._knot(k) + w * self._knot(k + 1)

    def power_spectrum(self, omega) -> np.ndarray:
        """The shape of each mode coefficient's power spectrum in ω, 1 at ω = 0: a
        linear interpolation of independent knots spaced τ apart, sinc⁴(ωτ/2)."""
        half = 0.5 * np.asarray(omega, dtype=float) * self.correlation_time
        return np.sinc(half / np.pi) ** 4

    def mode_shapes(self, y: np.ndarray) -> np.ndarray:
        """(len(y), K): ξ(y, t) = mode_shapes(y) @ coefficients(t), the modes scaled so
        that the mean square of ξ is one."""
        m = np.arange(self.modes + 1)
        if self.periodic:  # the sines' coefficients follow the cosines' (m = 1..M)
            phase = 2 * np.pi * np.outer(np.asarray(y, float), m) / self.Ly
            basis = np.hstack([np.cos(phase), np.sin(phase[:, 1:])])
            return basis / math.sqrt((2.0 / 3.0) * (1.0 + self.modes))
        basis = np.cos(np.pi * np.outer(np.asarray(y, float), m) / self.Ly)
        # E[c²] = 1 at the knots, 2/3 on average between them; the m = 0 mode has
        # mean square 1 over y, the others 1/2.
        return basis / math.sqrt((2.0 / 3.0) * (1.0 + 0.5 * self.modes))

    def __call__(self, y: np.ndarray, t: float) -> np.ndarray:
        return self.mode_shapes(y) @ self.coefficients(t)


def p2_interpolate(zq: np.ndarray, z: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Evaluate the 1D P2 function with sorted dof coordinates ``z`` (vertex, midpoint,
    vertex, …) and values ``f`` at ``zq``: exact, unlike linear interpolation."""
    zq = np.clip(np.asarray(zq, float), z[0], z[-1])
    n_cells = (len(z) - 1) // 2
    k = np.clip(np.searchsorted(z[::2], zq, side="right") - 1, 0, n_cells - 1)
    z0, zm, z1 = z[2 * k], z[2 * k + 1], z[2 * k + 2]
    f0, fm, f1 = f[2 * k], f[2 * k + 1], f[2 * k + 2]
    l0 = (zq - zm) * (zq - z1) / ((z0 - zm) * (z0 - z1))
    lm = (zq - z0) * (zq - z1) / ((zm - z0) * (zm - z1))
    l1 = (zq - z0) * (zq - zm) / ((z1 - z0) * (z1 - zm))
    return l0 * f0 + lm * fm + l1 * f1


@dataclasses.dataclass(frozen=True)
class InletMode:
    """ξ(y) = cos(mπy/Ly), steady: a stationary forcing of one transverse mode (for the
    spatial growth rate of the convective instability)."""

    Ly: float
    mode: int = 1

    def __call__(self, y: np.ndarray, t: float) -> np.ndarray:
        return np.cos(self.mode * np.pi * np.asarray(y, float) / self.Ly)


class Inlet:
    """Dirichlet data at x = 0 for ρ (space ``Vrho``) and v (space ``V``), set by time."""

    def __init__(self, chute: Chute, column: ColumnState, Vrho, V, eps: float = 0.0,
                 noise: InletNoise | None = None):
        self.chute, self.column, self.eps = chute, column, float(eps)
        self.noise = noise or InletNoise(chute.Ly)
        self.h0 = column.h
        msh = chute.msh
        fdim = msh.topology.dim - 1
        facets = chute.facets(Tags.INLET)
        self.rho_in = fem.Function(Vrho, name="rho_inlet")
        self.v_in = fem.Function(V, name="v_inlet")
        self._rho_dofs = fem.locate_dofs_topological(Vrho, fdim, facets)
        self._v_dofs = fem.locate_dofs_topological(V, fdim, facets)
        self._rho_xyz = Vrho.tabulate_dof_coordinates()[self._rho_dofs]
        self._v_xyz = V.tabulate_dof_coordinates()[self._v_dofs]
        self.rho_in.x.array[:] = 1.0
        self.rho_bc = fem.dirichletbc(self.rho_in, self._rho_dofs)
        self.v_bc = fem.dirichletbc(self.v_in, self._v_dofs)
        self.time = None
        self.set_time(0.0)

    def factor(self, y: np.ndarray, t: float) -> np.ndarray:
        """f(y, t) = 1 + ε ξ(y, t)."""
        if self.eps == 0.0:
            return np.ones_like(np.asarray(y, float))
        return 1.0 + self.eps * self.noise(y, t)

    def set_time(self, t: float) -> None:
        """Set the Dirichlet values to those of time t (at the inlet height h0)."""
        col = self.column
        y, z = self._rho_xyz[:, 1], self._rho_xyz[:, 2]
        self.rho_in.x.array[self._rho_dofs] = 1.0 - self.factor(y, t) * (
            1.0 - p2_interpolate(z, col.z, col.rho))
        y, z = self._v_xyz[:, 1], self._v_xyz[:, 2]
        values = self.v_in.x.array.reshape(-1, 3)
        values[self._v_dofs, 0] = self.factor(y, t) * p2_interpolate(z, col.z, col.vx)
        values[self._v_dofs, 1:] = 0.0
        self.rho_in.x.scatter_forward()
        self.v_in.x.scatter_forward()
        self.time = t

    # -- the forcing's modes (fullmodel.inlet_response) ---------------------------------
    @property
    def forcing_modes(self) -> int:
        """K, the number of modes whose time-dependent coefficients make the inlet data:
        (1 - ρ_in, v_in) = column state + Σ_k a_k(t) (mode k's data); 0 for a steady
        inlet (ε = 0, or the steady ``InletMode``)."""
        if self.eps == 0.0 or not hasattr(self.noise, "mode_shapes"):
            return 0
        return self.noise.mode_shapes(np.zeros(1)).shape[1]

    def forcing_coefficients(self, t: float) -> np.ndarray:
        """a(t) = ε c(t), the K coefficients of the modes at time t."""
        if not self.forcing_modes:
            return np.zeros(0)
        return self.eps * self.noise.coefficients(t)

    def write_mode(self, k: int, rho: fem.Function) -> None:
        """Mode k's data alone, the derivative of the inlet data by a_k: v_in = ξ_k(y)
        vx_col(z) x̂, and in ``rho`` (the flow's ρ) 1 - ρ = ξ_k(y) (1 - ρ_col(z)) at the
        inlet's dofs, 1 - ρ = 0 elsewhere. ``set_time`` restores v_in; ``rho`` is the
        caller's to restore."""
        if not 0 <= k < self.forcing_modes:
            raise ValueError(f"forcing mode {k} of {self.forcing_modes}")
        col = self.column
        shape = self.noise.mode_shapes(self._rho_xyz[:, 1])[:, k]
        rho.x.array[:] = 1.0
        rho.x.array[self._rho_dofs] = 1.0 - shape * (1.0 - p2_interpolate(
            self._rho_xyz[:, 2], col.z, col.rho))
        shape = self.noise.mode_shapes(self._v_xyz[:, 1])[:, k]
        values = self.v_in.x.array.reshape(-1, 3)
        values[:] = 0.0
        values[self._v_dofs, 0] = shape * p2_interpolate(self._v_xyz[:, 2], col.z, col.vx)
        rho.x.scatter_forward()
        self.v_in.x.scatter_forward()

    def profile_rho(self, z: np.ndarray) -> np.ndarray:
        return p2_interpolate(z, self.column.z, self.column.rho)

    def profile_vx(self, z: np.ndarray) -> np.ndarray:
        return p2_interpolate(z, self.column.z, self.column.vx)
