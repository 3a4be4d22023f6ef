"""Compiled (numba) kernels of ``thinlayer.solver2d`` for the chute (x_boundary = "chute").

Each kernel is a fused loop over the grid that does what a chain of numpy expressions in
``thinlayer.solver2d`` / ``thinlayer.equations`` does, without the temporaries; the
numpy code stays the readable reference and ``tests/test_thinlayer_fast.py`` checks the
two against each other to round-off.  All kernels are serial and deterministic.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def explicit_terms(A, h, Ay, hy, A_in, dx, delta0, beta, clin, cquad, ccub, mu, mubar,
                   alpha1, alpha2, sigma, h0, A0, out):
    """The explicit remainder of ``ChuteSolver._explicit_terms`` on a chute, fused.

    With hx = ∂x h, Ax = ∂x A (``solver2d.ddx``, A_in the inlet value of A),
    δ = δ0 - β hx, Λ = δ - 1 - clin/h²::

        out[0] = N_A = A (Λ + A (cquad (2 - δ) - ccub A)) - σ (A - A0) - μ̄ h² A Ax
        out[1] = -∂x Rx through linear-upwind faces, zero inlet-face flux,
                 Rx = μ h³ A - μ (h0³A0 + 3h0²A0 (h - h0) + h0³ (A - A0))
        out[2] = Ry = h² (α2 h Ay - α1 A hy) - h0² (α2 h0 Ay - α1 A0 hy)

    Returns the mean over y of the outlet-face flux of Rx."""
    nx, ny = A.shape
    Kx0 = h0**3 * A0
    ch = 3.0 * h0**2 * A0
    cA = h0**3
    h02 = h0**2
    r_out = 0.0
    for i in range(nx):
        for j in range(ny):
            a = A[i, j]
            hh = h[i, j]
            if i == 0:
                hx = -1.5 * hh + 2.0 * h[1, j] - 0.5 * h[2, j]
                ax = -4.0 / 3.0 * A_in[j] + a + A[1, j] / 3.0
            elif i == nx - 1:
                hx = 1.5 * hh - 2.0 * h[i - 1, j] + 0.5 * h[i - 2, j]
                ax = 1.5 * a - 2.0 * A[i - 1, j] + 0.5 * A[i - 2, j]
            else:
                hx = 0.5 * (h[i + 1, j] - h[i - 1, j])
                ax = 0.5 * (A[i + 1, j] - A[i - 1, j])
            hx = hx / dx
            ax = ax / dx
            d = delta0 - beta * hx
            lam = d - 1.0 - clin / (hh * hh)
            na = a * (lam + a * (cquad * (2.0 - d) - ccub * a))
            na = na - sigma * (a - A0)
            na = na + (-mubar * hh * hh * a * ax)
            out[0, i, j] = na
            out[2, i, j] = (hh * hh * (alpha2 * hh * Ay[i, j] - alpha1 * a * hy[i, j])
                            - h02 * (alpha2 * h0 * Ay[i, j] - alpha1 * A0 * hy[i, j]))
    # Rx and its upwind divergence, row by row: the face x_{i+1/2} needs Rx[i-1], Rx[i].
    rprev = np.zeros(ny)
    rcur = np.empty(ny)
    face_lo = np.zeros(ny)        # the inlet face carries no remainder flux
    for i in range(nx):
        for j in range(ny):
            a = A[i, j]
            hh = h[i, j]
            rcur[j] = mu * (hh * hh * hh) * a - mu * (Kx0 + ch * (hh - h0) + cA * (a - A0))
        for j in range(ny):
            if i == 0:
                f_hi = 2.0 * rcur[j]
            else:
                f_hi = 0.5 * (3.0 * rcur[j] - rprev[j])
            out[1, i, j] = -((f_hi - face_lo[j]) / dx)
            face_lo[j] = f_hi
        rprev, rcur = rcur, rprev
    for j in range(ny):
        r_out += face_lo[j]
    return r_out / ny


@numba.njit(cache=True, inline="always")
def _cdiv(z, d):
    """z / d for complex z and real d, componentwise (numpy's complex / real, without the
    general complex division numba would do)."""
    return complex(z.real / d, z.imag / d)


@numba.njit(cache=True)
def sbdf_rhs(f, f_old, n, n_old, dt, gamma, out):
    """out = f + dt n (gamma = 1, SBDF1), or 2f - f_old/2 + dt (2n - n_old) (SBDF2)."""
    nx, nk = f.shape
    for i in range(nx):
        for k in range(nk):
            if gamma == 1.0:
                out[i, k] = f[i, k] + dt * n[i, k]
            else:
                out[i, k] = (2.0 * f[i, k] - 0.5 * f_old[i, k]
                             + dt * (2.0 * n[i, k] - n_old[i, k]))


def tridiagonal_factors(sub, diag, sup):
    """LU factors (no pivoting) of the tridiagonal matrices T_k, one per column k of
    ``diag`` (nx, nk), with the common off-diagonals ``sub[i]`` = T[i, i-1] and
    ``sup[i]`` = T[i, i+1]: T = L U, L unit lower with L[i, i-1] = m[i], U upper with
    U[i, i] = w[i], U[i, i+1] = sup[i]."""
    nx = diag.shape[0]
    m = np.zeros_like(diag)
    w = np.empty_like(diag)
    w[0] = diag[0]
    for i in range(1, nx):
        m[i] = sub[i] / w[i - 1]
        w[i] = diag[i] - m[i] * sup[i - 1]
    return m, w


@numba.njit(cache=True)
def tridiagonal_solve(m, w, sup, b, out):
    """Solve T_k x = b[:, k] for every k with the factors of ``tridiagonal_factors``."""
    nx, nk = b.shape
    for k in range(nk):
        out[0, k] = b[0, k]
    for i in range(1, nx):
        for k in range(nk):
            out[i, k] = b[i, k] - m[i, k] * out[i - 1, k]
    for k in range(nk):
        out[nx - 1, k] = _cdiv(out[nx - 1, k], w[nx - 1, k])
    for i in range(nx - 2, -1, -1):
        for k in range(nk):
            out[i, k] = _cdiv(out[i, k] - sup[i] * out[i + 1, k], w[i, k])


@numba.njit(cache=True)
def lower_banded_solve(diag, sub1, sub2, b, out):
    """Forward substitution: solve (D_k + S1 + S2) x = b[:, k] for every column k, with
    D_k = diag(diag[:, k]), S1[i, i-1] = sub1[i], S2[i, i-2] = sub2[i]."""
    nx, nk = b.shape
    for i in range(nx):
        for k in range(nk):
            r = b[i, k]
            if i >= 1:
                r = r - sub1[i] * out[i - 1, k]
            if i >= 2:
                r = r - sub2[i] * out[i - 2, k]
            out[i, k] = _cdiv(r, diag[i, k])


@numba.njit(cache=True)
def add_coupling(rhs, Ahat, Fin_hat, c_A, K, d2, kyd2, dx, dt):
    """rhs += dt (-∂x(c_A Â + K δ_k0) + d2 k_y² Â): ``ChuteSolver._coupling`` on a chute,
    linear-upwind faces with the inlet-face flux Fin_hat (one value per y-mode)."""
    nx, nk = Ahat.shape
    f_lo = Fin_hat.copy()
    for i in range(nx):
        for k in range(nk):
            F = c_A * Ahat[i, k]
            if k == 0:
                F = F + K
            if i == 0:
                f_hi = 2.0 * F - Fin_hat[k]
            else:
                Fm = c_A * Ahat[i - 1, k]
                if k == 0:
                    Fm = Fm + K
                f_hi = 0.5 * (3.0 * F - Fm)
            rhs[i, k] = rhs[i, k] + dt * (-_cdiv(f_hi - f_lo[k], dx)
                                          + d2 * kyd2[k] * Ahat[i, k])
            f_lo[k] = f_hi
