"""Hardy stress in Fourier space (DESIGN.md §2.6, seed eq. 2).

    σ̂_αβ(k) = −(φ̂(k)/A) Σ_c F_c^α r_c^β e^{−ik·m_c} sinc(k·r_c/2),   k = 2π(n_x/L_x, n_y/L_y)

Because sinc(k·r/2) e^{−ik·m} = ∫_{−1/2}^{1/2} e^{−ik·(m + s r)} ds, the whole grid is a type-1
NUFFT of point sources at Gauss–Legendre nodes s_q along every contact segment, weights w_q F^α r^β.

Error budget (both halves relative to the scale Σ_c |w_c| / A of the transformed weights, which
bounds every |mode|; for σ̂ that is (1/A) Σ_c |F_c^α r_c^β|):
- quadrature: q-point Gauss–Legendre on an interval of length h = 1 has error
  h^{2q+1} (q!)^4 / ((2q+1) ((2q)!)^3) · max|f^{(2q)}|, and for f(s) = e^{ius} the derivative is
  |u|^{2q}. So every contact's error is at most E_q(u_max) with u_max = max over the grid and the
  contacts of |k·r_c| = 2π n_max (|r_x|/L_x + |r_y|/L_y); q is the smallest count with
  E_q(u_max) ≤ tol/2. (The bound is within a factor ≈ 1.5–4 of the true error for e^{ius}.)
- finufft: eps = tol/100. finufft's eps is a relative l2 accuracy of the whole output, so its
  error is spread evenly over the modes; the factor 1/100 makes the error of each mode ≤ tol·|σ̂(k)|
  for every mode with |σ̂(k)| ≥ 10⁻³ max|σ̂| (measured: 36 240 contacts, n_max = 128, tol = 1e-10:
  max|a − b|/max|b| = 5e-13, worst per-mode relative error 4e-11; 11 nodes per contact, 0.23 s).
So ``tol`` is met both relative to the largest mode of each component and mode by mode for all
but the tiniest modes (tests/test_stress_fourier.py checks both).
"""

from __future__ import annotations

import math

import finufft
import numba
import numpy as np

from ..errors import fail
from ._geometry import ContactGeometry, _geometry, _periodic

METHODS = ("nufft", "direct")
_FINUFFT_EPS_FLOOR = 1e-15
_FINUFFT_EPS_FACTOR = 0.01
_TOL_MIN = 1e-13


# ---------------------------------------------------------------------------- grid and nodes
def _modes(n_max) -> tuple[int, int]:
    if np.ndim(n_max) == 0:
        nx = ny = n_max
    else:
        if len(n_max) != 2:
            raise fail("n_max", n_max, "expected an int or (n_max_x, n_max_y)")
        nx, ny = n_max
    out = []
    for v in (nx, ny):
        if isinstance(v, (bool, np.bool_)) or not float(v).is_integer() or int(v) < 0:
            raise fail("n_max", n_max, "must be a non-negative integer")
        out.append(int(v))
    return out[0], out[1]


def wavevectors(box, n_max) -> tuple[np.ndarray, np.ndarray]:
    """kx = 2π n_x/L_x, n_x = −n_max..n_max (likewise ky); the grid is sigma[..., iy, ix]."""
    nx, ny = _modes(n_max)
    return (2.0 * np.pi / box[0] * np.arange(-nx, nx + 1), 2.0 * np.pi / box[1] * np.arange(-ny, ny + 1))


def gauss_legendre_error_bound(q: int, u: float) -> float:
    """Bound on |Σ_p w_p e^{iu s_p} − sinc(u/2)| for q-point Gauss–Legendre on s ∈ [−½, ½].

    E_q(u) = (q!)^4 / ((2q+1) ((2q)!)^3) · |u|^{2q}  (the Gauss–Legendre remainder for an interval
    of length 1 with |f^{(2q)}| ≤ |u|^{2q}); also never more than 2 (both terms are ≤ 1).
    """
    if u == 0.0:
        return 0.0
    lg = 4.0 * math.lgamma(q + 1) - math.log(2 * q + 1) - 3.0 * math.lgamma(2 * q + 1) + 2 * q * math.log(abs(u))
    return min(2.0, math.exp(lg)) if lg < 700 else 2.0


def node_count(u_max: float, tol: float) -> int:
    """Smallest Gauss–Legendre node count q with ``gauss_legendre_error_bound(q, u_max) <= tol``."""
    q = 1
    while gauss_legendre_error_bound(q, u_max) > tol:
        q += 1
        if q > 100000:
            raise fail("tol", tol, f"needs more than 1e5 nodes per contact at u_max = {u_max:g}")
    return q


def _u_max(g: ContactGeometry, n_max) -> float:
    nx, ny = _modes(n_max)
    if len(g) == 0:
        return 0.0
    return float(2.0 * np.pi * np.max(nx * np.abs(g.r[:, 0]) / g.box[0] + ny * np.abs(g.r[:, 1]) / g.box[1]))


def _finufft_eps(tol: float) -> float:
    return max(_FINUFFT_EPS_FACTOR * tol, _FINUFFT_EPS_FLOOR)


def _check_tol(tol) -> float:
    tol = float(tol)
    if not (np.isfinite(tol) and 0 < tol < 1):
        raise fail("tol", tol, "must be in (0, 1)")
    if tol < _TOL_MIN:
        raise fail("tol", tol, f"below what a double precision NUFFT delivers (>= {_TOL_MIN:g})")
    return tol


# ---------------------------------------------------------------------------- kernels
@numba.njit(parallel=True, cache=True)
def _direct_kernel(nxs, nys, sx, sy, hx, hy, w, out):
    """out[t, p] = Σ_c w[t, c] e^{−2πi (nx_p sx_c + ny_p sy_c)} sinc(π (nx_p hx_c + ny_p hy_c)).

    sx = m_x/L_x, sy = m_y/L_y (midpoints in box fractions), hx = r_x/L_x, hy = r_y/L_y. The phase
    is reduced to (−½, ½] turns before the sine and cosine, so large k·m loses no accuracy.
    """
    ntr = w.shape[0]
    npt = nxs.shape[0]
    m = sx.shape[0]
    for p in numba.prange(npt):
        nx = nxs[p]
        ny = nys[p]
        acc_re = np.zeros(ntr)
        acc_im = np.zeros(ntr)
        for c in range(m):
            turns = nx * sx[c] + ny * sy[c]
            turns -= np.floor(turns + 0.5)
            ph = 2.0 * np.pi * turns
            h = np.pi * (nx * hx[c] + ny * hy[c])
            if abs(h) > 1e-4:
                s = np.sin(h) / h
            else:
                h2 = h * h
                s = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0)
            cr = np.cos(ph) * s
            ci = -np.sin(ph) * s
            for t in range(ntr):
                acc_re[t] += w[t, c] * cr
                acc_im[t] += w[t, c] * ci
        for t in range(ntr):
            out[t, p] = acc_re[t] + 1j * acc_im[t]


def _direct_sum(g: ContactGeometry, weights: np.ndarray, nxs: np.ndarray, nys: np.ndarray) -> np.ndarray:
    """Σ_c w_c e^{−ik·m_c} sinc(k·r_c/2) at the modes (nxs[p], nys[p]); (ntr, P) complex."""
    lx, ly = g.box
    w = np.ascontiguousarray(np.atleast_2d(weights), dtype=np.float64)
    out = np.empty((w.shape[0], nxs.size), dtype=np.complex128)
    _direct_kernel(np.ascontiguousarray(nxs, dtype=np.float64).ravel(), np.ascontiguousarray(nys, dtype=np.float64).ravel(),
                   np.ascontiguousarray(g.midpoint[:, 0] / lx), np.ascontiguousarray(g.midpoint[:, 1] / ly),
                   np.ascontiguousarray(g.r[:, 0] / lx), np.ascontiguousarray(g.r[:, 1] / ly), w, out)
    return out


def _nufft_sum(g: ContactGeometry, weights: np.ndarray, n_max, tol: float) -> tuple[np.ndarray, int]:
    """Σ_c w_c e^{−ik·m_c} sinc(k·r_c/2) on the full grid via finufft type 1; ((ntr, Ny, Nx), q)."""

    nx, ny = _modes(n_max)
    lx, ly = g.box
    w = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    q = node_count(_u_max(g, n_max), 0.5 * tol)
    s, ws = np.polynomial.legendre.leggauss(q)
    s = 0.5 * s
    ws = 0.5 * ws
    # points along each segment, in turns of the box, then radians in [−π, π)
    tx = (g.midpoint[:, 0:1] + g.r[:, 0:1] * s[None, :]).ravel() / lx
    ty = (g.midpoint[:, 1:2] + g.r[:, 1:2] * s[None, :]).ravel() / ly
    px = 2.0 * np.pi * (tx - np.floor(tx + 0.5))
    py = 2.0 * np.pi * (ty - np.floor(ty + 0.5))
    c = (w[:, :, None] * ws[None, None, :]).reshape(w.shape[0], -1).astype(np.complex128)
    eps = _finufft_eps(tol)
    f = finufft.nufft2d1(px, py, c, n_modes=(2 * nx + 1, 2 * ny + 1), eps=eps, isign=-1, modeord=0)
    f = np.asarray(f).reshape(w.shape[0], 2 * nx + 1, 2 * ny + 1)
    return np.ascontiguousarray(np.swapaxes(f, 1, 2)), q


def hardy_sum(g: ContactGeometry, weights, n_max, tol: float = 1e-10, method: str = "nufft") -> np.ndarray:
    """(ntr, Ny, Nx) grid of Σ_c w_c e^{−ik·m_c} sinc(k·r_c/2) for real weights (ntr, M)."""
    if method not in METHODS:
        raise fail("method", method, f"expected one of {METHODS}")
    tol = _check_tol(tol)
    nx, ny = _modes(n_max)
    if method == "nufft":
        return _nufft_sum(g, weights, n_max, tol)[0]
    gx, gy = np.meshgrid(np.arange(-nx, nx + 1), np.arange(-ny, ny + 1))
    out = _direct_sum(g, weights, gx.ravel(), gy.ravel())
    return out.reshape(out.shape[0], 2 * ny + 1, 2 * nx + 1)


def _phi(phi_hat, kx, ky):
    if phi_hat is None:
        return 1.0
    KX, KY = np.meshgrid(kx, ky)
    val = phi_hat(KX, KY) if callable(phi_hat) else phi_hat
    val = np.asarray(val)
    if val.shape not in ((), KX.shape):
        raise fail("phi_hat", f"array of shape {val.shape}", f"expected shape {KX.shape} (Ny, Nx) or a callable of (kx, ky)")
    if not np.all(np.isfinite(val)):
        raise fail("phi_hat", "non-finite values", "the coarse-graining function must be finite")
    return val


# ---------------------------------------------------------------------------- public API
def fourier_stress(packing, n_max, tol: float = 1e-10, method: str = "nufft", phi_hat=None):
    """Hardy (φ̂ = 1) or coarse-grained stress on the grid |n_x|, |n_y| ≤ n_max.

    Returns ``(kx, ky, sigma)``: kx (2n_x+1,), ky (2n_y+1,), sigma (2, 2, Ny, Nx) complex with
    sigma[a, b, iy, ix] = σ̂_ab(kx[ix], ky[iy]). ``method="direct"`` sums eq. 2 mode by mode
    (numba, exact to rounding; O(modes·contacts)). ``phi_hat``: None (Hardy), an (Ny, Nx) array or
    a callable ``phi_hat(KX, KY)`` on the meshgrid. ``n_max`` may be a pair (n_max_x, n_max_y).
    """
    g = _periodic(packing, "the Fourier stress")
    kx, ky = wavevectors(g.box, n_max)
    wts = np.stack([g.force[:, a] * g.r[:, b] for a in range(2) for b in range(2)])
    grid = hardy_sum(g, wts, n_max, tol, method)
    sigma = (-_phi(phi_hat, kx, ky) / g.area) * grid.reshape(2, 2, ky.size, kx.size)
    return kx, ky, sigma


def fourier_pressure(packing, n_max, tol: float = 1e-10, method: str = "nufft", phi_hat=None):
    """P_k = −½(σ̂_xx + σ̂_yy) = (φ̂/2A) Σ_c F_c·r_c e^{−ik·m_c} sinc(k·r_c/2); returns (kx, ky, P)."""
    g = _periodic(packing, "the Fourier stress")
    kx, ky = wavevectors(g.box, n_max)
    grid = hardy_sum(g, np.einsum("ma,ma->m", g.force, g.r)[None, :], n_max, tol, method)[0]
    return kx, ky, (_phi(phi_hat, kx, ky) / (2.0 * g.area)) * grid


def fourier_torque(packing, n_max, tol: float = 1e-10, method: str = "nufft", phi_hat=None):
    """T_k = ½(σ̂_xy − σ̂_yx) = −(φ̂/2A) Σ_c (F_x r_y − F_y r_x) e^{−ik·m_c} sinc(k·r_c/2); (kx, ky, T)."""
    g = _periodic(packing, "the Fourier stress")
    kx, ky = wavevectors(g.box, n_max)
    cross = g.force[:, 0] * g.r[:, 1] - g.force[:, 1] * g.r[:, 0]
    grid = hardy_sum(g, cross[None, :], n_max, tol, method)[0]
    return kx, ky, (-_phi(phi_hat, kx, ky) / (2.0 * g.area)) * grid


def fourier_stress_at(packing, n_x, n_y, phi_hat=None) -> np.ndarray:
    """Direct sum of σ̂ at chosen integer modes (n_x[p], n_y[p]): (2, 2, P) complex.

    For spot checks of large grids (the direct full grid costs O(modes·contacts)).
    ``phi_hat``: None or a callable of (kx, ky) arrays.
    """
    g = _periodic(packing, "the Fourier stress")
    nxs = np.asarray(n_x, dtype=np.float64).ravel()
    nys = np.asarray(n_y, dtype=np.float64).ravel()
    if nxs.shape != nys.shape:
        raise fail("n_y", f"shape {nys.shape}", f"must match n_x {nxs.shape}")
    wts = np.stack([g.force[:, a] * g.r[:, b] for a in range(2) for b in range(2)])
    out = _direct_sum(g, wts, nxs, nys).reshape(2, 2, -1) * (-1.0 / g.area)
    if phi_hat is not None:
        out = out * phi_hat(2 * np.pi * nxs / g.box[0], 2 * np.pi * nys / g.box[1])
    return out


def nufft_plan_info(packing, n_max, tol: float = 1e-10) -> dict:
    """What ``fourier_stress`` would use: u_max, Gauss–Legendre nodes per contact, finufft eps."""
    g = _geometry(packing)
    tol = _check_tol(tol)
    u = _u_max(g, n_max)
    q = node_count(u, 0.5 * tol)
    return {"u_max": u, "nodes_per_contact": q, "quadrature_bound": gauss_legendre_error_bound(q, u),
            "finufft_eps": _finufft_eps(tol), "contacts": len(g)}
