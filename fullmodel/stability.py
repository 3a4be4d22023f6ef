r"""The full model's own linear theory: the exact dispersion relation of the layer.

No thin-layer approximation: the layer-resolved model of ``../shared/MODEL.md`` (order
parameter, Stokes flow with the ρ-dependent stress, kinematic free surface) linearized
about its uniform flowing state and reduced, by Fourier modes in x and y, to a
generalized eigenproblem in z alone, discretized by Chebyshev collocation.

Base state (the column of ``fullmodel.column``, here recomputed spectrally)
---------------------------------------------------------------------------
On 0 < z < h0, with a = 1 - ρ0 the fluid fraction and d = h0 - z the depth::

    ρ0'' + R(ρ0, δ0) = 0,  ρ0(0) = 1,  ρ0'(h0) = 0,      R(ρ, δ) = ρ(1-ρ)(ρ-δ)
    η U' = G a d,  U(0) = 0,                              J0 = ∫ U dz,

v0 = (U(z), 0, 0).  The static part balances gravity; what drives the flow is the
stress Σ = -(1-ρ)S, S = offdiag(σ0) - diag(αx, αy, αz), σ0_xz = (G - Gn ∂x h) d,
σ0_yz = -Gn ∂y h d: the momentum balance is ∇·(2η D(v) - p I + Σ) = 0, ∇·v = 0.

Perturbation
------------
Every field is the base plus (r, u, v, w, p)(z) exp(λt + i kx x + i ky y), and
h = h0 + ĥ exp(…).  The boundary conditions at z = h are transferred to z = h0 by
Taylor expansion (exact at linear order): the surface displacement ĥ is one scalar
unknown.  With k² = kx² + ky², D = d/dz:

*Order parameter* (δ = δ0 - β ∂x h, held along each column; R_ρ = ∂R/∂ρ)::

    λ r = (D² - k² + R_ρ(ρ0) - i kx U) r - ρ0' w + i kx β ρ0(1 - ρ0) ĥ,
    r(0) = 0,   D r(h0) + ρ0''(h0) ĥ = 0              (∂n ρ = 0 on the tilted surface).

*Stress perturbation* Σ' = r S0 - a S' ĥ, i.e. Σ'_ii = -α_i r,
Σ'_xz = G d r - a s_x ĥ, Σ'_yz = -a s_y ĥ, s_x = G - i kx Gn d, s_y = -i ky Gn d;
the body force F = ∇·Σ'.  Constant η: η(D² - k²)(u, v, w) - (i kx, i ky, D) p + F = 0.
Eliminating u, v and p (horizontal divergence: k² p = η(D² - k²) D w - F_h,
F_h = i kx F_x + i ky F_y) leaves, with Ω = (D² - k²) w,

    (D² - k²) w = Ω,   η (D² - k²) Ω = D F_h + k² F_z,
    F_h = (kx² αx + ky² αy) r + i kx G D(d r) - [i kx (a s_x)' + i ky (a s_y)'] ĥ,
    F_z = i kx G d r - αz D r - [i kx a s_x + i ky a s_y] ĥ.

(The vertical vorticity decouples: it enters neither w nor the kinematic condition.)
No 1/k² remains, so kx may be complex, and k² = 0 is regular.

*Bottom*: u = v = w = 0 ⇒ w(0) = D w(0) = 0.

*Surface*, the tangential conditions η(D u + i kx w) = τx, η(D v + i ky w) = τy at h0,
combined as i kx (x) + i ky (y) ⇒ η (Ω + 2k² w) + i kx τx + i ky τy = 0, and the normal
condition times k² ⇒ η (2k² D w - D Ω) + F_h - [traction_free] k² αz r = 0, where

- ``paper`` (only the viscous traction vanishes): τx = G a_s ĥ, τy = 0 — the base shear
  stress η U' = G a d is nonzero at the displaced surface (η U''(h0) = -G a_s);
- ``traction_free`` (the whole dynamic traction vanishes): the base traction's transfer
  term is zero, but the tilted normal meets the base normal stress a_s(α_i - αz):
  τx = a_s (G + i kx (αx - αz)) ĥ, τy = i ky a_s (αy - αz) ĥ;

a_s = 1 - ρ0(h0).  *Kinematic*: λ ĥ = w(h0) - i kx U(h0) ĥ (equal to ∂t h = -∇·J).

Discretization and the algebraic constraints
--------------------------------------------
Chebyshev points z_j = h0 (1 + cos(jπ/N))/2; r, w, Ω collocated at the interior points,
boundary rows replaced by the conditions above.  The pencil A X = λ B X (X = r, w, Ω, ĥ)
is singular in B: w, Ω and the two boundary values of r carry no time derivative.  They
are eliminated exactly (a Schur complement, M = A_dd - A_da A_aa⁻¹ A_ad) instead of
being filtered afterwards: the N - 1 + 1 eigenvalues of M are all finite, and none is
spurious in the sense of the singular pencil.  The poorly resolved ones are the strongly
damped high vertical modes; ``eigenvalues`` reports all, ``converged_eigenvalues`` keeps
those that agree with the N + 8 computation to a tolerance (the rule of Dedalus'
eigentools).  The operator is a polynomial of degree ≤ 4 in kx, so the spatial roots
kx(λ) at fixed ky are the eigenvalues of a companion linearization (``spatial_roots``).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import scipy.linalg
from scipy.optimize import brentq, minimize_scalar

from common.ansatz import amplitude_roots

from .params import CLOSURES, Physics


class StabilityError(ValueError):
    """Input that has no uniform flowing state, or a failed base-state solve."""


# --- Chebyshev column --------------------------------------------------------------------


def chebyshev(N: int) -> tuple[np.ndarray, np.ndarray]:
    """Points x_j = cos(jπ/N) on [-1, 1] and the differentiation matrix (Trefethen, cheb)."""
    if N < 2:
        raise StabilityError(f"the Chebyshev column needs N ≥ 2, got {N}")
    x = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.ones(N + 1)
    c[[0, -1]] = 2.0
    c *= (-1.0) ** np.arange(N + 1)
    X = np.subtract.outer(x, x)
    Dm = np.outer(c, 1.0 / c) / (X + np.eye(N + 1))
    Dm -= np.diag(Dm.sum(axis=1))
    return x, Dm


def clenshaw_curtis(N: int) -> np.ndarray:
    """Quadrature weights at the points cos(jπ/N) on [-1, 1] (Trefethen, clencurt)."""
    theta = np.pi * np.arange(N + 1) / N
    w = np.zeros(N + 1)
    v = np.ones(N - 1)
    inner = slice(1, N)
    if N % 2 == 0:
        w[0] = w[N] = 1.0 / (N**2 - 1)
        for k in range(1, N // 2):
            v -= 2 * np.cos(2 * k * theta[inner]) / (4 * k * k - 1)
        v -= np.cos(N * theta[inner]) / (N**2 - 1)
    else:
        w[0] = w[N] = 1.0 / N**2
        for k in range(1, (N - 1) // 2 + 1):
            v -= 2 * np.cos(2 * k * theta[inner]) / (4 * k * k - 1)
    w[inner] = 2 * v / N
    return w


@dataclasses.dataclass(frozen=True)
class Column:
    """Chebyshev collocation on 0 ≤ z ≤ h: index 0 is the surface z = h, index N the bottom."""

    N: int
    h: float
    z: np.ndarray
    D: np.ndarray
    D2: np.ndarray
    weights: np.ndarray  # ∫ f dz ≈ weights @ f

    @classmethod
    def build(cls, N: int, h: float) -> "Column":
        x, Dx = chebyshev(N)
        D = (2.0 / h) * Dx
        return cls(N=N, h=h, z=h * (1.0 + x) / 2.0, D=D, D2=D @ D,
                   weights=(h / 2.0) * clenshaw_curtis(N))


# --- base state ---------------------------------------------------------------------------


def reaction(rho, delta):
    return rho * (1 - rho) * (rho - delta)


def reaction_drho(rho, delta):
    """∂R/∂ρ of R = ρ(1-ρ)(ρ-δ)."""
    return (1 - 2 * rho) * (rho - delta) + rho * (1 - rho)


@dataclasses.dataclass(frozen=True)
class BaseState:
    """The uniform flowing layer on a Chebyshev column."""

    column: Column
    delta0: float
    G: float
    eta: float
    rho: np.ndarray
    U: np.ndarray
    J: float  # ∫ U dz
    A: float  # projection (2/h) ∫ (1-ρ) sin(πz/2h) dz
    newton_iterations: int

    @property
    def h0(self) -> float:
        return self.column.h

    @property
    def rho_surface(self) -> float:
        return float(self.rho[0])

    def summary(self) -> dict:
        return {"h0": self.h0, "delta0": self.delta0, "J0": self.J, "A0": self.A,
                "rho_surface": self.rho_surface, "U_surface": float(self.U[0]),
                "N": self.column.N, "newton_iterations": self.newton_iterations}


def _amplitude_guess(h: float, delta: float, branch: str) -> float:
    """Newton's first guess of A: a root of the reduced cubic (``common.ansatz``)."""
    positive = [A for A in amplitude_roots(h, delta) if A > 0]
    if branch == "lower":
        return positive[0] if len(positive) == 2 else 0.05
    return positive[-1] if positive else 0.5


def base_state(h0: float, physics: Physics, N: int = 24, rho_guess=None,
               branch: str = "upper") -> BaseState:
    """The fluidized column of thickness ``h0`` by Newton on the collocated equations, to
    1e-13, from the ansatz with the reduced amplitude on ``branch`` ('upper': the stable
    branch; 'lower': A → 0 as Λ → 0⁻), from ``rho_guess(z)``, or from the values
    ``rho_guess`` of a neighbouring column at the same ζ = z/h (continuation in h)."""
    if branch not in ("upper", "lower"):
        raise StabilityError(f"branch must be 'upper' or 'lower', got {branch!r}")
    if not (h0 > 0 and math.isfinite(h0)):
        raise StabilityError(f"h0 must be positive, got {h0!r}")
    col = Column.build(N, h0)
    delta = physics.delta0
    if rho_guess is None:
        A = _amplitude_guess(h0, delta, branch)
        rho = 1 - A * np.sin(np.pi * col.z / (2 * h0))
    elif callable(rho_guess):
        rho = np.asarray(rho_guess(col.z), dtype=float).copy()
    else:  # values at the points z_j = h0 ζ_j of another column of the same N
        rho = np.array(rho_guess, dtype=float)
    floor = 100 * np.finfo(float).eps * np.abs(col.D2).max()
    for iterations in range(1, 60):  # noqa: B007 (the count is recorded)
        F = col.D2 @ rho + reaction(rho, delta)
        J = col.D2 + np.diag(reaction_drho(rho, delta))
        F[0], J[0] = col.D[0] @ rho, col.D[0]  # ρ'(h0) = 0
        F[-1], J[-1] = rho[-1] - 1.0, np.eye(N + 1)[-1]  # ρ(0) = 1
        step = np.linalg.solve(J, -F)
        rho = rho + step
        # The step, or (near the bifurcation, where J is nearly singular) a residual at the
        # round-off floor of the collocated D² (entries ~ N⁴/h²).
        if np.max(np.abs(step)) < 1e-13 or (np.max(np.abs(F)) < floor and
                                              np.max(np.abs(step)) < 1e-10):
            break
    else:
        raise StabilityError(f"no steady column at h0={h0}, delta0={delta}: Newton did not "
                             "converge")
    A_proj = float((2 / h0) * col.weights @ ((1 - rho) * np.sin(np.pi * col.z / (2 * h0))))
    if not A_proj > 1e-9 or np.any(~np.isfinite(rho)):
        raise StabilityError(f"no fluidized column at h0={h0}, delta0={delta}: Newton "
                             f"converged to the solid state ρ ≡ 1 (A = {A_proj:.2e})")
    # η U' = G a (h0 - z), U(0) = 0.
    rhs = physics.G / physics.eta * (1 - rho) * (h0 - col.z)
    L = col.D.copy()
    L[-1], rhs[-1] = np.eye(N + 1)[-1], 0.0
    U = np.linalg.solve(L, rhs)
    return BaseState(column=col, delta0=delta, G=physics.G, eta=physics.eta, rho=rho, U=U,
                     J=float(col.weights @ U), A=A_proj, newton_iterations=iterations)


class FluxBranch:
    """The upper (stable) branch of uniform states at one δ0: its fold, found once, and the
    state that carries a given flux (Brent on J(h0) = J0 above the fold)."""

    def __init__(self, physics: Physics, N: int = 24):
        if not physics.G > 0:
            raise StabilityError("a flux J0 needs G > 0 (give h0 instead for G = 0)")
        self.physics, self.N = physics, N
        h = 1.0
        while self.flux(h) is None:  # the smallest h with a fluidized column: the fold
            h *= 1.5
            if h > 1e3:
                raise StabilityError(f"delta0={physics.delta0}: no fluidized column for any "
                                     "h0 ≤ 1000")
        lo, hi = 0.0, h
        while hi - lo > 1e-12 * hi:
            mid = 0.5 * (lo + hi)
            lo, hi = (lo, mid) if self.flux(mid) is not None else (mid, hi)
        self._fold_state = base_state(hi, self.physics, self.N)
        self.h_fold, self.J_fold = hi, self._fold_state.J

    def flux(self, h: float) -> float | None:
        try:
            return base_state(h, self.physics, self.N).J
        except StabilityError:
            return None

    def _flux_from(self, h: float, start: BaseState) -> float:
        """J(h) by Newton continued from a neighbouring state of the branch."""
        try:
            return base_state(h, self.physics, self.N, rho_guess=start.rho).J
        except StabilityError:  # near the fold: from the ansatz instead
            J = self.flux(h)
            return self.J_fold if J is None else J

    def state(self, J0: float) -> BaseState:
        if not (J0 > 0 and math.isfinite(J0)):
            raise StabilityError(f"J0 must be positive, got {J0!r}")
        if J0 < self.J_fold:
            raise StabilityError(f"J0={J0} is below the least flux of a fluidized column at "
                                 f"delta0={self.physics.delta0}: J ≥ {self.J_fold:.6g} (the "
                                 f"fold, h0 ≈ {self.h_fold:.4g})")
        top = 2 * self.h_fold
        while self.flux(top) < J0:
            top *= 1.5
            if top > 1e4:
                raise StabilityError(f"J0={J0}: no column of thickness ≤ 1e4 carries it")
        start = base_state(top, self.physics, self.N)
        h0 = brentq(lambda h: self._flux_from(h, start) - J0, self.h_fold, top, xtol=1e-14,
                    rtol=1e-14)
        try:
            return base_state(h0, self.physics, self.N, rho_guess=start.rho)
        except StabilityError:
            # J0 just above the fold (J - J_fold ~ sqrt(h - h_fold): 1.0001 J_fold is 1e-10
            # above h_fold at δ0 = 1.8), where Newton from the far state stalls at round-off
            # on some machines: from the fold's own state.
            return base_state(h0, self.physics, self.N, rho_guess=self._fold_state.rho)


def base_state_for_flux(J0: float, physics: Physics, N: int = 24) -> BaseState:
    """The fluidized column (upper branch) that carries ``J0``."""
    if not (J0 > 0 and math.isfinite(J0)):
        raise StabilityError(f"J0 must be positive, got {J0!r}")
    return FluxBranch(physics, N).state(J0)


# --- the linear operator --------------------------------------------------------------------


class LinearLayer:
    """The linearized full model about a base state: pencils, eigenvalues, roots.

    ``physics`` supplies G, Gn, η, αx, αy, αz, β and the closure; the base state must have
    been computed with the same δ0, G and η.
    """

    def __init__(self, base: BaseState, physics: Physics):
        if physics.closure not in CLOSURES:
            raise StabilityError(f"unknown closure {physics.closure!r}; choose from {CLOSURES}")
        if (base.delta0, base.G, base.eta) != (physics.delta0, physics.G, physics.eta):
            raise StabilityError("the base state was computed with other delta0, G or eta")
        self.base, self.physics = base, physics
        col = base.column
        n = col.N + 1
        self.n = n
        self.R = np.arange(0, n)
        self.W = np.arange(n, 2 * n)
        self.Om = np.arange(2 * n, 3 * n)
        self.H = 3 * n
        self.size = 3 * n + 1
        self.dynamic = np.concatenate([self.R[1:-1], [self.H]])
        algebraic = np.ones(self.size, bool)
        algebraic[self.dynamic] = False
        self.algebraic = np.flatnonzero(algebraic)
        d, g = self.dynamic, self.algebraic
        self._blocks = (np.ix_(d, d), np.ix_(d, g), np.ix_(g, g), np.ix_(g, d))
        rho = base.rho
        self._a = 1.0 - rho
        self._drho = col.D @ rho
        self._d2rho_surface = float((col.D2 @ rho)[0])
        self._depth = base.h0 - col.z
        self._Rrho = reaction_drho(rho, base.delta0)
        self._Rdelta = -rho * (1 - rho)  # ∂R/∂δ

    # The pencil ---------------------------------------------------------------------------

    def pencil(self, kx: complex, ky: complex) -> np.ndarray:
        """A(kx, ky) of A X = λ B X, B the identity on ``dynamic`` rows, zero elsewhere."""
        ph, col, n = self.physics, self.base.column, self.n
        R, W, Om, H = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n), self.H
        r0, rN, w0, wN, o0, oN = 0, n - 1, n, 2 * n - 1, 2 * n, 3 * n - 1
        D, D2 = col.D, col.D2
        kx, ky = complex(kx), complex(ky)
        k2 = kx * kx + ky * ky
        a, d, U = self._a, self._depth, self.base.U
        G, eta = ph.G, ph.eta
        diag = np.arange(n)
        A = np.zeros((self.size, self.size), dtype=complex)

        # Order parameter (interior rows; boundary rows replaced below).
        A[R, R] = D2
        A[diag, diag] += self._Rrho - 1j * kx * U - k2
        A[diag, n + diag] = -self._drho
        A[R, H] = -1j * kx * ph.beta * self._Rdelta  # R_δ δ', δ' = -i kx β ĥ
        A[r0, :] = 0.0
        A[r0, R] = D[0]
        A[r0, H] = self._d2rho_surface
        A[rN, :] = 0.0
        A[rN, rN] = 1.0

        # The body force F = ∇·Σ' as maps from X: F_h = i kx F_x + i ky F_y, and F_z.
        a_sx = a * (G - 1j * kx * ph.Gn * d)
        a_sy = a * (-1j * ky * ph.Gn * d)
        Fh = np.zeros((n, self.size), dtype=complex)
        Fh[:, R] = (1j * kx * G) * (D * d)
        Fh[diag, diag] += kx * kx * ph.alpha_x + ky * ky * ph.alpha_y
        Fh[:, H] = -(D @ (1j * kx * a_sx + 1j * ky * a_sy))
        Fz = np.zeros((n, self.size), dtype=complex)
        Fz[:, R] = -ph.alpha_z * D
        Fz[diag, diag] += 1j * kx * G * d
        Fz[:, H] = -(1j * kx * a_sx + 1j * ky * a_sy)

        # (D² - k²) w = Ω;  w(0) = 0, Dw(0) = 0 in the two boundary rows.
        A[W, W] = D2
        A[n + diag, n + diag] -= k2
        A[n + diag, 2 * n + diag] = -1.0
        A[w0, :] = 0.0
        A[w0, W] = D[-1]
        A[wN, :] = 0.0
        A[wN, wN] = 1.0

        # η (D² - k²) Ω - D F_h - k² F_z = 0; the surface conditions in its boundary rows.
        A[Om, :] = -(D @ Fh) - k2 * Fz
        A[Om, Om] += eta * D2
        A[2 * n + diag, 2 * n + diag] -= eta * k2
        a_s = a[0]
        if ph.closure == "paper":
            tau_x, tau_y = G * a_s, 0.0
        else:
            tau_x = a_s * (G + 1j * kx * (ph.alpha_x - ph.alpha_z))
            tau_y = 1j * ky * a_s * (ph.alpha_y - ph.alpha_z)
        A[o0, :] = 0.0
        A[o0, o0] = eta
        A[o0, w0] = 2 * eta * k2
        A[o0, H] = 1j * kx * tau_x + 1j * ky * tau_y
        A[oN, :] = Fh[0]
        A[oN, W] += 2 * eta * k2 * D[0]
        A[oN, Om] -= eta * D[0]
        if ph.closure == "traction_free":
            A[oN, r0] -= k2 * ph.alpha_z

        # Kinematic condition.
        A[H, w0] += 1.0
        A[H, H] += -1j * kx * U[0]
        return A

    def matrix(self, kx: complex, ky: complex) -> np.ndarray:
        """M = A_dd - A_da A_aa⁻¹ A_ad: λ x_d = M x_d on (interior r, ĥ)."""
        A = self.pencil(kx, ky)
        dd, dg, gg, gd = self._blocks
        return A[dd] - A[dg] @ np.linalg.solve(A[gg], A[gd])

    # Eigenvalues ---------------------------------------------------------------------------

    def eigenvalues(self, kx: complex, ky: complex) -> np.ndarray:
        """All N eigenvalues, largest real part first."""
        ev = np.linalg.eigvals(self.matrix(kx, ky))
        return ev[np.argsort(-ev.real)]

    def growth(self, kx: complex, ky: complex) -> complex:
        """The eigenvalue with the largest real part."""
        return complex(self.eigenvalues(kx, ky)[0])

    def eigenmodes(self, kx: complex, ky: complex) -> tuple[np.ndarray, dict]:
        """Eigenvalues (largest real part first) and eigenfunctions on ``base.column.z``:
        r, w (vertical velocity), Ω = (D² - k²) w, and the surface displacement ĥ; each mode
        normalized so that its largest |r| or |ĥ| h0 is one."""
        M = self.matrix(kx, ky)
        ev, xd = np.linalg.eig(M)
        order = np.argsort(-ev.real)
        ev, xd = ev[order], xd[:, order]
        A = self.pencil(kx, ky)
        d, g = self.dynamic, self.algebraic
        X = np.zeros((self.size, len(ev)), dtype=complex)
        X[d] = xd
        X[g] = -np.linalg.solve(A[np.ix_(g, g)], A[np.ix_(g, d)] @ xd)
        scale = np.maximum(np.abs(X[self.R]).max(axis=0), np.abs(X[self.H]) * self.base.h0)
        X /= np.where(scale > 0, scale, 1.0)
        return ev, {"z": self.base.column.z, "r": X[self.R], "w": X[self.W], "Omega": X[self.Om],
                    "h": X[self.H]}

    # Polynomial structure in kx (the spatial problem) -----------------------------------

    def coefficients(self, ky: complex) -> list:
        """``pencil_coefficients(ky)``, computed once per ky."""
        cache = self.__dict__.setdefault("_coefficients", {})
        key = complex(ky)
        if key not in cache:
            cache[key] = self.pencil_coefficients(ky)
        return cache[key]

    def mass_matrix(self) -> np.ndarray:
        """B of A X = λ B X: the identity on the dynamic rows."""
        Bm = np.zeros((self.size, self.size))
        Bm[self.dynamic, self.dynamic] = 1.0
        return Bm

    def pencil_coefficients(self, ky: complex, degree: int = 4, scale: float | None = None):
        """[A_0, …, A_degree] with A(kx, ky) = Σ_m kx^m A_m, by a discrete Fourier transform
        of A on a circle |kx| = scale (exact for a polynomial of degree < 8, which is checked:
        the degree is at most 4)."""
        scale = scale or 1.0 / self.base.h0
        m = 8
        nodes = scale * np.exp(2j * np.pi * np.arange(m) / m)
        samples = np.array([self.pencil(k, ky) for k in nodes])
        coeffs = np.fft.fft(samples, axis=0) / m  # Σ_j A(s ω^j) ω^{-jm} / m
        coeffs = [coeffs[p] / scale**p for p in range(m)]
        big = max(np.abs(c).max() * scale**p for p, c in enumerate(coeffs))
        tail = max(np.abs(coeffs[p]).max() * scale**p for p in range(degree + 1, m))
        if tail > 1e-10 * big:
            raise StabilityError(f"the pencil is not a polynomial of degree ≤ {degree} in kx "
                                 f"(relative tail {tail / big:.1e})")
        return coeffs[: degree + 1]

    def spatial_roots(self, lam: complex, ky: complex, coefficients=None) -> np.ndarray:
        """All finite kx with det(A(kx, ky) - λ B) = 0 (companion linearization of the
        degree-4 polynomial eigenproblem), sorted by |kx|."""
        C = list(coefficients if coefficients is not None else self.coefficients(ky))
        C[0] = C[0] - lam * self.mass_matrix()
        p, s = len(C) - 1, self.size
        # First companion form: L0 + kx L1, block unknown (X, kx X, …, kx^{p-1} X).
        L0 = np.zeros((p * s, p * s), dtype=complex)
        L1 = np.zeros((p * s, p * s), dtype=complex)
        for i in range(p - 1):
            L0[i * s:(i + 1) * s, (i + 1) * s:(i + 2) * s] = -np.eye(s)
            L1[i * s:(i + 1) * s, i * s:(i + 1) * s] = np.eye(s)
        for j in range(p):
            L0[(p - 1) * s:, j * s:(j + 1) * s] = C[j]
        L1[(p - 1) * s:, (p - 1) * s:] = C[p]
        ev = scipy.linalg.eigvals(L0, -L1)
        ev = ev[np.isfinite(ev)]
        return ev[np.argsort(np.abs(ev))]


def converged_eigenvalues(layer: LinearLayer, kx: complex, ky: complex, *, extra: int = 8,
                          rtol: float = 1e-6) -> np.ndarray:
    """The eigenvalues of ``layer`` that the column of N + ``extra`` points reproduces to
    ``rtol`` (relative to max(1, |λ|)): the resolved part of the spectrum, largest real part
    first.  The rest are the poorly resolved, strongly damped vertical modes."""
    fine = LinearLayer(base_state(layer.base.h0, layer.physics, layer.base.column.N + extra,
                                  rho_guess=None), layer.physics)
    coarse, ref = layer.eigenvalues(kx, ky), fine.eigenvalues(kx, ky)
    keep = [lam for lam in coarse
            if np.min(np.abs(ref - lam)) < rtol * max(1.0, abs(lam))]
    return np.array(keep)


# --- long waves, the transverse band ---------------------------------------------------------


def _richardson(f, eps: float) -> float:
    """f(0) from f(ε) = f0 + a ε² + O(ε⁴) at ε and 2ε."""
    return (4 * f(eps) - f(2 * eps)) / 3


def slow_mode(layer: LinearLayer, kx: complex, ky: complex) -> complex:
    """The eigenvalue nearest 0: at small k, the branch of the neutral mass mode (on the
    upper branch the leading one; on the lower branch the amplitude mode grows faster)."""
    return complex(_nearest(layer.eigenvalues(kx, ky), 0.0))


def wave_speed(layer: LinearLayer, eps: float | None = None) -> float:
    """c = -Im λ / kx of the slow mode as kx → 0 at ky = 0 (the kinematic wave; exp(i kx x)
    travels downhill at c), Richardson-extrapolated from kx = ε, 2ε (default 1e-3/h0)."""
    eps = eps or 1e-3 / layer.base.h0
    return float(_richardson(lambda k: -slow_mode(layer, k, 0.0).imag / k, eps))


def longwave_B(layer: LinearLayer, eps: float | None = None) -> float:
    """B = λ / ky² of the slow mode as ky → 0 at kx = 0 (same extrapolation)."""
    eps = eps or 1e-3 / layer.base.h0
    return float(_richardson(lambda k: slow_mode(layer, 0.0, k).real / k**2, eps))


def transverse_growth(layer: LinearLayer, ky) -> np.ndarray:
    """Re λ of the leading mode at kx = 0 (real there), vectorized over ky."""
    return np.array([layer.growth(0.0, float(k)).real for k in np.atleast_1d(ky)])


def transverse_band(layer: LinearLayer, ky_top: float | None = None, samples: int = 40) -> dict:
    """The most unstable ky at kx = 0, its rate, and the upper edge of the unstable band.

    ky is sampled geometrically on (0.01, 10]/h0 (or up to ``ky_top``).  ``ky_band`` is the
    upper edge where Re λ crosses zero (Brent), None if Re λ ≤ 0 at every sample (no band),
    or ``"unbounded"`` if Re λ > 0 up to ky_top: with Gn = 0 nothing restores a short
    surface wave, and the full model's rate decays like ky⁻² without changing sign.
    """
    h0 = layer.base.h0
    ky_top = ky_top or 10.0 / h0
    ky = np.geomspace(1e-2 / h0, ky_top, samples)
    g = transverse_growth(layer, ky)
    i = int(np.argmax(g))
    if g[i] <= 0:
        return {"ky_max": None, "growth_max": 0.0, "ky_band": None}
    lo, hi = ky[max(i - 1, 0)], ky[min(i + 1, samples - 1)]
    res = minimize_scalar(lambda k: -layer.growth(0.0, k).real, bounds=(lo, hi),
                          method="bounded", options={"xatol": 1e-10 / h0})
    k_max, g_max = (float(res.x), float(-res.fun)) if -res.fun >= g[i] else (ky[i], g[i])
    stable = np.flatnonzero((ky > k_max) & (g < 0))
    if stable.size == 0:
        edge = "unbounded"
    else:
        j = stable[0]
        edge = float(brentq(lambda k: layer.growth(0.0, k).real, max(ky[j - 1], k_max),
                            ky[j], xtol=1e-12, rtol=1e-12))
    return {"ky_max": float(k_max), "growth_max": float(g_max), "ky_band": edge}


# --- spatial (signalling) problem and absolute instability ---------------------------------


def _sup_temporal_growth(layer: LinearLayer, ky: float) -> float:
    h0 = layer.base.h0
    kx = np.concatenate([[0.0], np.geomspace(1e-3, 30.0, 60) / h0])
    g = [layer.growth(k, ky).real for k in kx]  # λ(-kx) = conj λ(kx): kx ≥ 0 suffices
    return float(max(g))


def _nearest(values, ref):
    return values[np.argmin(np.abs(values - ref))]


def _root_newton(layer, ky, k, lam, tol=1e-12, max_it=30):
    """kx near ``k`` with det(A(kx, ky) - λ B) = 0: Newton on the determinant of the pencil,
    an entire (polynomial) function of kx, whose logarithmic derivative is
    tr((A - λB)⁻¹ ∂A/∂kx) — smooth also where two eigenvalues λ(kx) meet, where following
    "the nearest eigenvalue" is not.  None if it does not converge."""
    C = layer.coefficients(ky)
    Bm = layer.mass_matrix()
    for _ in range(max_it):
        P = sum(c * k**m for m, c in enumerate(C)) - lam * Bm
        dP = sum(m * c * k ** (m - 1) for m, c in enumerate(C) if m > 0)
        try:
            trace = np.trace(np.linalg.solve(P, dP))
        except np.linalg.LinAlgError:
            return k
        if trace == 0 or not np.isfinite(trace):
            return None
        dk = -1.0 / trace
        k += dk
        if abs(dk) < tol * (1 + abs(k)):
            return k
    return None


def _follow_root(layer, ky, k, lams, depth: int = 12):
    """Continue a root kx of "λ is an eigenvalue of M(kx, ky)" along λ = lams[0], lams[1], …
    from kx = ``k`` at lams[0]; a step that Newton does not take (or that jumps by more than
    the distance travelled so far allows) is halved, up to ``depth`` times."""
    k = complex(k)
    for lam_a, lam_b in zip(lams[:-1], lams[1:], strict=True):
        k = _follow_segment(layer, ky, k, lam_a, lam_b, depth)
    return k


def _follow_segment(layer, ky, k, lam_a, lam_b, depth):
    new = _root_newton(layer, ky, k, lam_b)
    jump_ok = new is not None and abs(new - k) < 0.5 * (abs(k) + 1.0 / layer.base.h0)
    if jump_ok:
        return new
    if depth == 0:
        raise StabilityError(f"root continuation did not converge at kx={k}, λ={lam_b}")
    mid = 0.5 * (lam_a + lam_b)
    k = _follow_segment(layer, ky, k, lam_a, mid, depth - 1)
    return _follow_segment(layer, ky, k, mid, lam_b, depth - 1)


def _track_roots(layer, ky, lams, start):
    """Follow each root of ``start`` (at lams[0]) along λ = lams."""
    return np.array([_follow_root(layer, ky, k, lams) for k in start])


def _lambda_path(lam0: complex, top: float, steps: int) -> np.ndarray:
    """From λ0 up to Re λ = top, bent into Im λ > 0 on the way: a real path would run
    through the saddle points with real λ, where two roots on the imaginary kx axis meet
    and the continuation is singular.  Bending around a saddle that is not a pinch keeps
    every label (its two roots come from one side)."""
    s = np.linspace(0.0, 1.0, steps)
    span = top - lam0.real
    return lam0 + span * s**2 + 0.1j * span * np.sin(np.pi * s)


def spatial_branches(layer: LinearLayer, k0: float, *, radius: float | None = None,
                     steps: int = 24) -> dict:
    """The roots kx of λ(kx, k0) = 0 with |kx| < ``radius`` (default 2/h0), labelled by
    causality (Briggs-Bers): followed as λ rises along the real axis above every temporal
    growth rate at ky = k0, a root that ends with Im kx > 0 belongs to the response
    downstream (x > 0); one of those with Im kx < 0 at λ = 0 grows downstream at the rate
    -Im kx.  Valid while no downstream root pinches an upstream one for Re λ ≥ 0
    (``absolute_growth``)."""
    h0 = layer.base.h0
    radius = radius or 2.0 / h0
    roots0 = layer.spatial_roots(0.0, k0)
    small = roots0[np.abs(roots0) < radius]
    top = 1.5 * max(_sup_temporal_growth(layer, k0), 0.0) + 0.05
    end = _track_roots(layer, k0, _lambda_path(0.0 + 0j, top, steps), small)
    down = end.imag > 0
    return {"downstream": small[down], "upstream": small[~down], "top": top}


def spatial_growth(layer: LinearLayer, k0: float, **kw) -> tuple[float, complex] | None:
    """(κ, kx*) of the stationary inlet mode exp(i k0 y): the downstream root of
    λ(kx*, k0) = 0 with the least Im kx, κ = -Im kx* (negative: decay); None if no
    downstream root lies within the search radius."""
    down = spatial_branches(layer, k0, **kw)["downstream"]
    if down.size == 0:
        return None
    k = complex(down[np.argmin(down.imag)])
    return -k.imag, k


def spatial_growth_at_frequencies(layer: LinearLayer, k0: float, omegas) -> np.ndarray:
    """kx(ω) of the inlet mode exp(i k0 y) forced at frequency ω (λ = iω; its spatial rate
    is κ(ω) = -Im kx(ω), even in ω), for ``omegas`` increasing from 0: the downstream root
    of the stationary mode (:func:`spatial_growth`) followed step by step to the nearest
    root, which keeps it on its branch while a step moves it much less than the distance
    to the next root; NaN where the stationary mode has no downstream root."""
    omegas = np.asarray(omegas, dtype=float)
    if omegas.size == 0 or omegas[0] != 0.0 or np.any(np.diff(omegas) <= 0):
        raise StabilityError("omegas must start at 0 and increase")
    start = spatial_growth(layer, k0)
    if start is None:
        return np.full(omegas.shape, np.nan + 0j)
    roots = [start[1]]
    for w in omegas[1:]:
        candidates = layer.spatial_roots(1j * w, k0)
        roots.append(complex(candidates[np.argmin(np.abs(candidates - roots[-1]))]))
    return np.array(roots)


def _branch_derivatives(layer, k, ky, lam_ref, step):
    """λ, λ', λ'' of the eigenvalue branch nearest ``lam_ref`` at kx = k (central
    differences; λ(kx) is analytic)."""
    def branch(kk, ref):
        ev = layer.eigenvalues(kk, ky)
        return ev[np.argmin(np.abs(ev - ref))]
    l0 = branch(k, lam_ref)
    lp, lm = branch(k + step, l0), branch(k - step, l0)
    return l0, (lp - lm) / (2 * step), (lp - 2 * l0 + lm) / step**2


def saddle_points(layer: LinearLayer, k0: float, starts=None) -> list[dict]:
    """Saddle points ∂λ/∂kx = 0 of the leading branch at ky = k0, found by Newton on
    ∂λ/∂kx from a long-wave estimate and a few points of the complex plane, each with its
    pinch flag (``_is_pinch``)."""
    h0 = layer.base.h0
    step = 1e-4 / h0
    if starts is None:  # long-wave estimate from λ ≈ λ0 + λ1 kx + λ2 kx²/2 at kx = 0
        lam0 = layer.growth(0.0, k0)
        _, l1, l2 = _branch_derivatives(layer, 0.0, k0, lam0, 1e-3 / h0)
        starts = [complex(-l1 / l2)] if l2 != 0 else []
        starts += [complex(r, i) / h0 for r in (0.5, -0.5) for i in (-1.5, -0.75, 0.75)]
        starts += [-1j * s / h0 for s in np.linspace(0.1, 2.0, 8)]  # saddles on the axis
    found = []
    for k in starts:
        lam = layer.growth(k, k0)
        for _ in range(40):
            lam, d1, d2 = _branch_derivatives(layer, k, k0, lam, step)
            if d2 == 0 or not np.isfinite(d2):
                break
            dk = -d1 / d2
            k += dk
            if abs(dk) < 1e-8 / h0:  # the differences' round-off: λ is stationary there
                lam, _, d2 = _branch_derivatives(layer, k, k0, lam, step)
                if all(abs(k - f["kx"]) > 1e-6 / h0 for f in found) and abs(k) * h0 < 20:
                    found.append({"kx": complex(k), "lam": complex(lam), "d2": complex(d2)})
                break
            if abs(k) * h0 > 50:
                break
    for s in found:
        try:
            s["pinch"] = _is_pinch(layer, k0, s["kx"], s["lam"], s.pop("d2"))
        except StabilityError:
            s["pinch"] = None  # undetermined: reported as such, never taken as a pinch
    return sorted(found, key=lambda s: -s["lam"].real)


def _is_pinch(layer, ky, k_s, lam_s, d2, growth: float = 1.5) -> bool:
    """True if the two roots that merge at the saddle (k_s, λ_s) end in opposite half planes
    of kx when Re λ rises above every temporal growth rate (a Briggs-Bers pinch).  Near the
    saddle they sit at k_s ± √(2(λ - λ_s)/λ''); λ - λ_s grows geometrically so that each
    continuation step stays small against the pair's separation."""
    top = 1.5 * max(_sup_temporal_growth(layer, ky), 0.0) + 0.05 + abs(lam_s.real)
    eps = 1e-4 * (1 + abs(lam_s))  # the pair ~√ε apart: Newton tells them apart
    n = int(np.ceil(np.log((top - lam_s.real) / eps) / np.log(growth))) + 1
    lams = complex(lam_s) + eps * growth ** np.arange(n)
    offset = np.sqrt(2 * eps / d2)
    start = [_root_newton(layer, ky, k_s + sign * offset, lams[0]) for sign in (1, -1)]
    if any(k is None for k in start) or abs(start[0] - start[1]) < 0.5 * abs(offset):
        raise StabilityError(f"the pinch test could not separate the roots at kx={k_s}")
    end = _track_roots(layer, ky, lams, start)
    if abs(end[0] - end[1]) < 1e-8 * (1 + abs(end[0])):
        raise StabilityError(f"the pinch test at kx={k_s} lost one of the two roots")
    return bool(np.sign(end[0].imag) != np.sign(end[1].imag))


def absolute_growth(layer: LinearLayer, k0: float, saddles=None) -> float | None:
    """Largest Re λ over the pinching saddle points at ky = k0 (None if none was found):
    negative while the band is unstable means convective instability."""
    saddles = saddle_points(layer, k0) if saddles is None else saddles
    pins = [s["lam"].real for s in saddles if s["pinch"]]
    return max(pins) if pins else None


# --- one operating point, as the CLI reports it ---------------------------------------------


def layer_for(physics: Physics, *, J0: float | None = None, h0: float | None = None,
              N: int = 24) -> LinearLayer:
    """The linearized layer at the uniform state carrying ``J0`` (upper branch) or of
    thickness ``h0`` (exactly one of them)."""
    if (J0 is None) == (h0 is None):
        raise StabilityError("give exactly one of J0 and h0")
    base = base_state_for_flux(J0, physics, N) if h0 is None else base_state(h0, physics, N)
    return LinearLayer(base, physics)


def summarize(physics: Physics, *, J0: float | None = None, h0: float | None = None,
              ky=None, kx: float = 0.0, N: int = 24, spatial: bool = True,
              absolute: bool = True) -> dict:
    """Everything ``python -m fullmodel stability`` prints, for one operating point.

    ``growth``: [ky, Re λ] at ``kx`` (with Im λ as a third entry when kx ≠ 0) for each ky
    (default k h0 = 0.1, 0.25, 0.5, 1, 2); ``spatial_growth``: [k0, κ] for the same values;
    ``absolute_growth`` at ky_max; ``convergence``: the change of each headline number from
    N to N + 8 (the spectral discretization's error estimate).
    """
    t0 = time.perf_counter()
    layer = layer_for(physics, J0=J0, h0=h0, N=N)
    fine = LinearLayer(base_state(layer.base.h0, physics, N + 8), physics)
    h = layer.base.h0
    ky = [k / h for k in (0.1, 0.25, 0.5, 1.0, 2.0)] if ky is None else list(ky)
    growth = []
    for k in ky:
        lam = layer.growth(kx, k)
        growth.append([float(k), lam.real] + ([lam.imag] if kx != 0 else []))
    band = transverse_band(layer)
    c, B = wave_speed(layer), longwave_B(layer)
    conv = {"wave_speed": abs(wave_speed(fine) - c), "B": abs(longwave_B(fine) - B)}
    if band["ky_max"] is not None:
        conv["growth_max"] = abs(fine.growth(0.0, band["ky_max"]).real - band["growth_max"])
    out = {"parameters": physics.to_dict(), "h0": h, "J0": layer.base.J, "A0": layer.base.A,
           "rho_surface": layer.base.rho_surface, "wave_speed": c, "B": B, "kx": kx,
           "growth": growth, **band,
           "most_unstable_wavelength_over_h0": (2 * math.pi / (band["ky_max"] * h)
                                                if band["ky_max"] else None)}
    if spatial:
        rows = []
        for k in ky:
            res = spatial_growth(layer, k)
            rows.append([float(k), None if res is None else res[0]])
        out["spatial_growth"] = rows
        fine_kappa = spatial_growth(fine, ky[0])
        if rows[0][1] is not None and fine_kappa is not None:
            conv["spatial_growth"] = abs(fine_kappa[0] - rows[0][1])
    if absolute and band["ky_max"] is not None:
        saddles = saddle_points(layer, band["ky_max"])
        out["absolute_growth"] = absolute_growth(layer, band["ky_max"], saddles)
        out["saddle_points"] = [{"kx": s["kx"], "lambda": s["lam"], "pinch": s["pinch"]}
                                for s in saddles]
    elif absolute:
        out["absolute_growth"] = None
    out.update({"n": N, "convergence": conv, "seconds": time.perf_counter() - t0})
    return out
