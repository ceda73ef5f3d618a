"""Walled frames (experiments, ``Packing(periodic=False)``): analysis restricted to a region.

Region. The analysis region is the frame [0, Lx] x [0, Ly] shrunk by ``margin`` on every side,
default ``margin = 2 x the largest particle diameter`` (``DEFAULT_MARGIN_DIAMETERS``). Near a
wall the packing is layered and the stress is not statistically homogeneous; two large
diameters remove the first layers. Wall-contact segments (particle centre to wall point) lie
within one radius of the wall, so with ``margin >= r_max`` (enforced) they never enter the
region: only particle–particle contacts matter, and only the parts of their segments inside
the region.

Spectra (``pressure_spectrum`` etc. on a walled packing). The region has its own reciprocal
grid k = 2π(n_x/w, n_y/h), |n| ≤ n_max, w x h the region size. The density x(r) (pressure or
torque, carried by the contact segments) is multiplied by a separable window
W(x, y) = W₁((x − x₀)/w) W₁((y − y₀)/h) that vanishes outside the region, its weighted mean
x̄ = ∫Wx / ∫W is removed, and

    S_W(k) = |∫ W (x − x̄) e^{−ik·(r − r₀)} d²r|² / (b(k) ∫ W² d²r),

with b(k) the fraction of white-noise power left after removing the mean (``windowed_fields``;
b = 1 except at the lowest few modes). For a white-noise field (flat S) this is unbiased:
E S_W = S. In general E S_W is S convolved
with |Ŵ|²/((2π)² ∫W²) (unit mass), so features narrower than a few 2π/w are smeared, and a
spectrum that vanishes at k → 0 (torque, S_τ ∝ k²) gets a floor ~ S_τ(2π/w). Windows
(``window``): "tukey" (default, ``taper`` = 0.5: flat top, cosine tapers over a quarter of the
region at each end; C¹, sidelobes fall as k⁻³), "hann" (taper = 1) and "none" (boxcar: the
region cut out, sidelobes k⁻¹; only for white-ish spectra).

Each contact segment is split where it crosses the region edges and the taper knots, so the
integrand W·e^{−ik·r} is analytic on every piece; Gauss–Legendre nodes on the pieces make the
whole grid one type-1 NUFFT (as for periodic packings), with the node count chosen from ``tol``
for the largest |k·r| plus the window's own frequency 2π/(taper·w).

Errors of a single walled sample ("modes"): the window correlates neighbouring modes, so the
half-plane mode scatter is multiplied by √(A_W ∫W⁴ / (∫W²)²) (the number of correlated modes per
independent one, ≈ 1.9 for Hann in 2D, 1.3 for Tukey 0.5, 1 for no window).

Circles (``pressure_variance(method="circles")``): centres uniform in the region shrunk by R, so
every circle lies fully inside the region (2R ≤ the region's shorter side).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import finufft

from ..errors import fail
from ._densities import CONTACT_WEIGHTS
from ._fourier import _check_tol, _finufft_eps, _modes, _phi, node_count

DEFAULT_MARGIN_DIAMETERS = 2.0
WINDOWS = ("tukey", "hann", "none")


@dataclass(frozen=True)
class Region:
    """The axis-aligned analysis region [x0, x1] x [y0, y1] of a walled frame."""

    x0: float
    y0: float
    x1: float
    y1: float
    margin: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def size(self) -> tuple:
        return (self.width, self.height)

    @property
    def area(self) -> float:
        return self.width * self.height

    @property
    def origin(self) -> np.ndarray:
        return np.array([self.x0, self.y0])

    def as_tuple(self) -> tuple:
        return (self.x0, self.y0, self.x1, self.y1)


def analysis_region(packing, margin=None) -> Region:
    """The region of a walled packing analysed: the frame shrunk by ``margin`` on each side.

    ``margin``: None → 2 x the largest diameter (4 r_max). Must be ≥ r_max (so wall-contact
    segments stay outside) and leave a region at least 4 r_max wide in both directions.
    """
    lx, ly = (float(v) for v in packing.box)
    if getattr(packing, "radii", None) is not None:
        rmax = float(np.max(np.asarray(packing.radii)))
    else:  # a ContactGeometry: the longest contact bounds a diameter from below
        rmax = 0.5 * float(np.max(packing.length)) if len(packing) else 0.0
    m = DEFAULT_MARGIN_DIAMETERS * 2.0 * rmax if margin is None else margin
    try:
        m = float(m)
    except (TypeError, ValueError):
        raise fail("margin", margin, "expected a length (reduced units)") from None
    if not np.isfinite(m) or m < rmax:
        raise fail("margin", m, f"must be at least the largest radius ({rmax:g}) so wall contacts stay outside the region")
    if min(lx, ly) - 2 * m < 4.0 * rmax:
        raise fail("margin", m, f"leaves no region inside the {lx:g} x {ly:g} frame (need 4 r_max = {4 * rmax:g} on each side)")
    return Region(m, m, lx - m, ly - m, m)


def _window_spec(window, taper) -> tuple[str, float]:
    if window not in WINDOWS:
        raise fail("window", window, f"expected one of {WINDOWS}")
    if window == "hann":
        return "tukey", 1.0
    if window == "none":
        return "none", 0.0
    t = float(taper)
    if not (0 < t <= 1):
        raise fail("taper", taper, "the Tukey taper fraction must be in (0, 1]")
    return "tukey", t


def window_1d(t, kind: str, taper: float) -> np.ndarray:
    """W₁(t) on t ∈ [0, 1] (0 outside): Tukey with taper fraction ``taper`` (1 = Hann), or 1 ("none")."""
    t = np.asarray(t, dtype=np.float64)
    inside = (t >= 0) & (t <= 1)
    if kind == "none":
        return inside.astype(np.float64)
    a = taper
    out = np.ones_like(t)
    lo = t < a / 2
    hi = t > 1 - a / 2
    out[lo] = 0.5 * (1 - np.cos(2 * np.pi * t[lo] / a))
    out[hi] = 0.5 * (1 - np.cos(2 * np.pi * (1 - t[hi]) / a))
    return np.where(inside, out, 0.0)


def _knots(kind: str, taper: float) -> np.ndarray:
    """Fractions t ∈ [0, 1] where W₁ is not analytic (region edges and taper ends)."""
    if kind == "none" or taper == 1.0:
        return np.array([0.0, 1.0])
    return np.array([0.0, taper / 2, 1 - taper / 2, 1.0])


def window_moments(kind: str, taper: float) -> tuple[float, float, float]:
    """(∫W₁, ∫W₁², ∫W₁⁴) over t ∈ [0, 1] (closed forms: the taper is half a Hann of width ``taper``)."""
    if kind == "none":
        return 1.0, 1.0, 1.0
    a = taper
    return (1 - a) + a / 2, (1 - a) + 3 * a / 8, (1 - a) + 35 * a / 128


def window_transform_1d(n: np.ndarray, kind: str, taper: float, power: int = 1) -> np.ndarray:
    """∫₀¹ W₁(t)^power e^{−2πi n t} dt for integer n, by Gauss–Legendre on the analytic pieces
    (exact to rounding: every piece gets more nodes than needed for its |2πn|·length)."""
    n = np.asarray(n, dtype=np.float64)
    knots = _knots(kind, taper)
    q = int(max(np.abs(n).max(initial=0.0), 1.0) * np.pi) + 40
    s, ws = np.polynomial.legendre.leggauss(q)
    out = np.zeros(n.shape, dtype=np.complex128)
    for lo, hi in zip(knots[:-1], knots[1:]):
        t = lo + (hi - lo) * 0.5 * (s + 1)
        wt = (hi - lo) * 0.5 * ws * window_1d(t, kind, taper) ** power
        out += np.exp(-2j * np.pi * n[..., None] * t) @ wt
    return out


def mode_error_factor(kind: str, taper: float) -> float:
    """√(A ∫W⁴/(∫W²)²) for the separable 2D window (see module doc)."""
    _, m2, m4 = window_moments(kind, taper)
    return float(m4 / m2**2)  # 1D factor is m4/m2²; squared for 2D, then the square root


def split_segments(start, vec, x_lines, y_lines):
    """Split segments p(s) = start + s·vec, s ∈ [0, 1], at the lines x = x_lines and y = y_lines.

    Returns (s_lo, s_hi) arrays (M, K) of piece bounds in s, with zero-length pieces where a line
    is not crossed (callers drop them by length).
    """
    start = np.asarray(start, dtype=np.float64)
    vec = np.asarray(vec, dtype=np.float64)
    cuts = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, lines in ((0, x_lines), (1, y_lines)):
            for c in np.atleast_1d(lines):
                s = (c - start[:, axis]) / vec[:, axis]
                cuts.append(np.where(np.isfinite(s) & (s > 0) & (s < 1), s, 1.0))
    m = start.shape[0]
    bp = np.concatenate([np.zeros((m, 1)), np.stack(cuts, axis=1) if cuts else np.zeros((m, 0)), np.ones((m, 1))], axis=1)
    bp.sort(axis=1)
    return bp[:, :-1], bp[:, 1:]


def _region_pieces(g, region: Region, kind: str, taper: float):
    """Pieces of every contact segment inside the region, split at the window knots.

    Returns (contact index c, s_lo, s_hi) for pieces of positive length, s ∈ [0, 1] from x_i to
    x_i − r_ij, keeping pieces whose midpoint lies inside the region.
    """
    start = g.positions[g.i]
    vec = -g.r
    kn = _knots(kind, taper)
    xl = region.x0 + region.width * kn
    yl = region.y0 + region.height * kn
    lo, hi = split_segments(start, vec, xl, yl)
    mid = 0.5 * (lo + hi)
    px = start[:, 0:1] + mid * vec[:, 0:1]
    py = start[:, 1:2] + mid * vec[:, 1:2]
    keep = (hi - lo > 1e-15) & (px > region.x0) & (px < region.x1) & (py > region.y0) & (py < region.y1)
    c = np.nonzero(keep)
    return c[0], lo[keep], hi[keep]


def windowed_sums(g, weights, region: Region, n_max, tol: float = 1e-10, window: str = "tukey", taper: float = 0.5):
    """Σ_c w_c ∫ W(p) e^{−ik·(p − r₀)} ds over the region's pieces of every segment, on the region
    grid k = 2π(n_x/w, n_y/h); (ntr, Ny, Nx) complex, and the transform Ŵ(k) (Ny, Nx) of the
    window, ∫ W e^{−ik·(r − r₀)} d²r, for removing the mean. Segment parameter s ∈ [0, 1]."""
    kind, taper = _window_spec(window, taper)
    tol = _check_tol(tol)
    nx, ny = _modes(n_max)
    w_, h_ = region.size
    wts = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    c, lo, hi = _region_pieces(g, region, kind, taper)
    ntr = wts.shape[0]
    wn = window_transform_1d(np.arange(-nx, nx + 1), kind, taper) * w_
    hn = window_transform_1d(np.arange(-ny, ny + 1), kind, taper) * h_
    What = hn[:, None] * wn[None, :]
    if c.size == 0:
        return np.zeros((ntr, 2 * ny + 1, 2 * nx + 1), np.complex128), What, 0
    r = g.r[c]
    fw = 0.0 if kind == "none" else 1.0 / taper
    u_max = float(2 * np.pi * np.max((nx + fw) * np.abs(r[:, 0]) / w_ + (ny + fw) * np.abs(r[:, 1]) / h_))
    q = node_count(u_max, 0.5 * tol)
    s, ws = np.polynomial.legendre.leggauss(q)
    s = 0.5 * (s + 1.0)
    ws = 0.5 * ws
    length = hi - lo
    sp = lo[:, None] + length[:, None] * s[None, :]  # (P, q) in [0, 1] along x_i → x_i − r
    start = g.positions[g.i[c]]
    ptx = (start[:, 0:1] - r[:, 0:1] * sp - region.x0) / w_
    pty = (start[:, 1:2] - r[:, 1:2] * sp - region.y0) / h_
    W = window_1d(ptx, kind, taper) * window_1d(pty, kind, taper)
    node_w = (length[:, None] * ws[None, :]) * W
    cc = (wts[:, c][:, :, None] * node_w[None]).reshape(ntr, -1).astype(np.complex128)
    px = 2 * np.pi * (ptx.ravel() - np.floor(ptx.ravel() + 0.5))
    py = 2 * np.pi * (pty.ravel() - np.floor(pty.ravel() + 0.5))
    f = finufft.nufft2d1(px, py, cc, n_modes=(2 * nx + 1, 2 * ny + 1), eps=_finufft_eps(tol), isign=-1, modeord=0)
    f = np.asarray(f).reshape(ntr, 2 * nx + 1, 2 * ny + 1)
    return np.ascontiguousarray(np.swapaxes(f, 1, 2)), What, q


def windowed_fields(g, quantities, region: Region, n_max, tol=1e-10, window="tukey", taper=0.5, phi_hat=None):
    """Normalised windowed amplitudes Y_X(k) with S_W(k) = |Y_X(k)|² (and cross = Re Y_P Y_τ*).

    Y = pref (F(k) − F(0) Ŵ(k)/Ŵ(0)) / √(b(k) ∫W²), pref = ½ (pressure) or −½ (torque), F the
    windowed segment sums of ``windowed_sums``, b(k) = 1 − 2 Re(ρ₂ ρ₁*) + |ρ₁|² with
    ρ₁ = Ŵ(k)/Ŵ(0), ρ₂ = (W²)^(k)/(W²)^(0): the fraction of a white-noise power that survives the
    removal of the mean (1 for k off the window's own modes; Hann at n = (±1, 0): 0.58). Returns (kx, ky, {q: Y}, info) with info the
    window kind/taper, ∫W², the error factor and the node count.
    """
    kind, tp = _window_spec(window, taper)
    nx, ny = _modes(n_max)
    w = np.stack([CONTACT_WEIGHTS[q][0](g) for q in quantities])
    F, What, q = windowed_sums(g, w, region, n_max, tol, window, taper)
    _, m2, _ = window_moments(kind, tp)
    U = m2 * m2 * region.area
    F = F - (F[:, ny, nx][:, None, None] / What[ny, nx]) * What[None]
    # removing the mean takes some power from the lowest modes: b(k) = E|F̃|²/(S U) for white noise
    w2x = window_transform_1d(np.arange(-nx, nx + 1), kind, tp, 2)
    w2y = window_transform_1d(np.arange(-ny, ny + 1), kind, tp, 2)
    rho2 = (w2y[:, None] * w2x[None, :]) / (w2y[ny] * w2x[nx])
    rho1 = What / What[ny, nx]
    b = 1.0 - 2.0 * np.real(rho2 * np.conj(rho1)) + np.abs(rho1) ** 2
    b[ny, nx] = 1.0
    U = U * b
    kx = 2 * np.pi / region.width * np.arange(-nx, nx + 1)
    ky = 2 * np.pi / region.height * np.arange(-ny, ny + 1)
    phi = _phi(phi_hat, kx, ky)
    out = {qn: phi * CONTACT_WEIGHTS[qn][1] * F[t] / np.sqrt(U) for t, qn in enumerate(quantities)}
    info = {"window": kind if kind == "none" else ("hann" if tp == 1.0 else "tukey"), "taper": tp, "integral_w2": U,
            "error_factor": mode_error_factor(kind, tp), "nodes_per_piece": q, "region": region.as_tuple()}
    return kx, ky, out, info


# ---------------------------------------------------------------------------- circles
def region_circle_centres(region: Region, R: float, n: int, rng) -> np.ndarray:
    """``n`` uniform centres for circles of radius R fully inside the region."""
    lo = region.origin + R
    span = np.array(region.size) - 2 * R
    return lo + rng.random((n, 2)) * span
