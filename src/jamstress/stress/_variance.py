"""Variance of circle-averaged pressure (and torque density), V_P(R) (DESIGN.md §2.7).

The circle average of a density x(r) (pressure p = −½ tr σ, torque t = ½(σ_xy − σ_yx)) with
radius R and centre c is X(R; c) = (1/πR²) ∫_{|r−c|<R} x = Σ_k X_k w_R(k) e^{ik·c},
w_R(k) = 2 J₁(kR)/(kR). For Hardy's stress x is carried by the contact segments, so
X(R; c) = (prefactor/πR²) Σ_c w_c ℓ_c(R, c), with ℓ_c the fraction of segment c inside the circle
(w_c = F_c·r_c, prefactor ½ for the pressure; w_c = F_x r_y − F_y r_x, prefactor −½ for torque).

V(R) is the variance over circles and samples (the paper's "circle-to-circle and sample-to-
sample" fluctuations), i.e. the pooled variance ⟨X(R)²⟩ − ⟨X(R)⟩² over uniform centres in every
sample, with samples weighted equally:

- method="fourier" (periodic packings, exact up to truncation of the grid):
  V = mean_s [ Σ_{k≠0} |X_k^s|² w_R(k)² + (X_0^s − mean_s X_0)² ], the last term being the
  sample-to-sample Var(X_0) (population form, ddof = 0, as in the pooled variance).
  The sum runs over the grid |n_x|, |n_y| ≤ n_max; ``truncation`` estimates the omitted tail
  (2/π²) S(K)/(R³K), K the largest complete shell, from the asymptotic mean of w_R² = (4/π)(kR)^−3
  and S(k) ≤ S(K) beyond K.
- method="circles": n_circles uniform random centres per sample and radius, each contact segment
  weighted by its exact chord fraction (analytic segment–circle intersection, minimum image,
  so R ≤ L/2 − max|r_c|/2). Works for any frame: for a walled packing (``periodic=False``) the
  centres are uniform in the analysis region (frame minus ``margin``, default 2 largest
  diameters, see ``_walled``) shrunk by R, so every circle lies fully inside the region
  (2R ≤ the region's shorter side); distances are plain differences.

Standard errors: with ≥ 2 samples, over samples (std of the per-sample contributions v_s,
ddof = 1, / √S). With one sample: "circles" gives the error of the variance of n iid draws,
√((m₄ − m₂²)/n) (conditional on the packing); "fourier" gives the Gaussian-field estimate
√(Σ_{half plane} 2 w_R⁴ |X_k|⁴) (k and −k counted once), the spread expected from one realisation.
The per-sample contributions v_s(R) = ⟨(X − X̄)²⟩ over the centres of sample s and the offsets
⟨X⟩_s − X̄ (X̄ the ensemble mean) are kept, so ``Variance.leave_one_out`` gives the variance of
every sub-ensemble without one sample exactly (the jackknife error of η, ``fit_eta``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.special import j1

from ..errors import fail
from ._circles import circle_averages, circle_sums
from ._densities import CONTACT_WEIGHTS, density_fields, half_plane, packing_list
from ._fourier import _modes
from ._geometry import _geometry
from ._walled import analysis_region, region_circle_centres

METHODS = ("fourier", "circles")


@dataclass(frozen=True)
class Variance:
    """V_X(R) per radius. R, V, stderr (len(R),); truncation (fourier: tail estimate, else zeros);
    n_samples, method, error_kind ("samples" | "modes" | "circles"), quantity, integrated
    (True: (πR²)² V, the variance of the window-integrated quantity), n_max / n_circles used;
    contributions (S, len(R)): ⟨(X − X̄)²⟩ per sample, so V = contributions.mean(0);
    offsets (S, len(R)): ⟨X⟩_s − X̄ per sample (both in the units of V and √V)."""

    R: np.ndarray
    V: np.ndarray
    stderr: np.ndarray
    truncation: np.ndarray
    n_samples: int
    method: str
    error_kind: str
    quantity: str
    integrated: bool = False
    n_max: int | None = None
    n_circles: int | None = None
    contributions: np.ndarray | None = None
    offsets: np.ndarray | None = None

    def window_sums(self) -> "Variance":
        """The variance of the window-integrated quantity, (πR²)² V (``integrated=True``; itself if it is one)."""
        if self.integrated:
            return self
        f = (np.pi * self.R * self.R) ** 2
        scaled = lambda a, g=f: None if a is None else a * g  # noqa: E731
        return dataclasses.replace(self, V=self.V * f, stderr=self.stderr * f, truncation=self.truncation * f,
                                   integrated=True, contributions=scaled(self.contributions),
                                   offsets=scaled(self.offsets, np.sqrt(f)))

    def leave_one_out(self) -> np.ndarray:
        """(S, len(R)): row s is V over the ensemble without sample s (pooled as V itself)."""
        if self.contributions is None or self.n_samples < 2:
            raise fail("variance.n_samples", self.n_samples,
                       "leave-one-out needs >= 2 samples with their contributions")
        rest = self.n_samples - 1
        c, o = self.contributions, self.offsets
        return (c.sum(axis=0) - c) / rest - ((o.sum(axis=0) - o) / rest) ** 2


def _radii(radii, boxes, hmax, method, regions=()):
    R = np.atleast_1d(np.asarray(radii, dtype=np.float64))
    if R.ndim != 1 or R.size == 0:
        raise fail("radii", radii, "expected a non-empty 1D list of radii")
    if not np.all(np.isfinite(R)) or np.any(R <= 0):
        raise fail("radii", tuple(R), "radii must be positive and finite")
    if regions:
        fit = min(min(r.size) for r in regions) / 2.0
        if R.max() > fit:
            raise fail("radii", float(R.max()), f"a circle of this radius does not fit inside the analysis region "
                       f"(shorter side {2 * fit:.4g}, margin {regions[0].margin:.3g}); use smaller radii or margin")
    if not boxes:
        return R
    half = min(min(b) for b in boxes) / 2.0
    limit = half - hmax if method == "circles" else half
    if R.max() > limit:
        extra = f" minus half the longest contact ({hmax:.3g})" if method == "circles" else ""
        raise fail("radii", float(R.max()), f"larger than half the box ({half:g}){extra}")
    return R


def _shells(K, nx, ny, box):
    """Modes grouped by |k|: the class (Ny, Nx) of every mode of the grid K (Ny, Nx) of |k|, and each class's |k|.

    A square box groups n_x² + n_y² (the ±, swapped and sum-of-two-squares twins of a mode share
    its |k|, ~10 modes per class at n_max = 1024); another box groups (|n_x|, |n_y|). A class's
    |k| is the mean of its modes' |k| (they agree to the last bit or two)."""
    NX, NY = np.meshgrid(np.arange(-nx, nx + 1), np.arange(-ny, ny + 1))
    if box[0] == box[1]:
        key = NX * NX + NY * NY
        present = np.bincount(key.ravel()) > 0
        index = (np.cumsum(present) - 1)[key]
    else:
        index = np.abs(NX) * (ny + 1) + np.abs(NY)
    count = np.bincount(index.ravel())
    return index, np.bincount(index.ravel(), K.ravel()) / np.maximum(count, 1)


def _fourier_variance(plist, R, quantity, n_max, tol):
    """V per sample from the power |X_k|² summed per |k| class (``_shells``): one Fourier field per
    sample, then per radius one weight w_R(k)² per class instead of per mode."""
    per = []  # (S, nR) within-sample sums; X0 per sample
    x0 = []
    mode_var = []
    trunc = np.zeros(R.size)
    used = []
    for p in plist:
        g = _geometry(p)
        nm = n_max if n_max is not None else _auto_nmax(g.box, R.min())
        used.append(nm)
        kx, ky, X, _ = density_fields(g, nm, (quantity,), tol)
        X = X[quantity]
        KX, KY = np.meshgrid(kx, ky)
        K = np.hypot(KX, KY)
        nx, ny = _modes(nm)
        power = np.abs(X) ** 2
        zero = (ny, nx)
        x0.append(X[zero].real)
        half = half_plane(nx, ny)
        index, k_class = _shells(K, nx, ny, g.box)
        # class 0 is k = 0 alone (n = (0, 0)): left out of the sum, and w_R = 2 J₁(kR)/(kR) needs k > 0
        power_class = np.bincount(index.ravel(), power.ravel(), k_class.size)[1:]
        power2_half = np.bincount(index[half], power[half] ** 2, k_class.size)[1:]
        k_class = k_class[1:]
        v = np.empty(R.size)
        mv = np.empty(R.size)
        kcut = 2 * np.pi * min(nx / g.box[0], ny / g.box[1])
        edge = (K > 0.9 * kcut) & (K <= kcut)
        s_edge = g.area * power[edge].mean() if edge.any() else 0.0
        for t, r in enumerate(R):
            x = k_class * r
            w2 = (2.0 * j1(x) / x) ** 2
            v[t] = np.einsum("c,c->", power_class, w2)  # not BLAS: its threads cost more than this sum
            mv[t] = 2.0 * np.einsum("c,c,c->", power2_half, w2, w2)
            trunc[t] = max(trunc[t], 2.0 / np.pi**2 * s_edge / (r**3 * kcut))
        per.append(v)
        mode_var.append(mv)
    V, err, contrib, offsets = combine_samples(np.array(per), np.array(x0))
    kind = "samples"
    if len(plist) < 2:
        err = np.sqrt(mode_var[0])
        kind = "modes"
    return V, err, trunc, kind, used[0], contrib, offsets


def combine_samples(within, box_pressures):
    """V_P(R) of an ensemble from its samples: each sample's own circle variance plus the offset of its box
    pressure from the ensemble mean, squared (DESIGN §2.7: + Var_samples(P_0)).

    within (S, R) per-sample variances, box_pressures (S,). Returns (V (R,), standard error (R,): NaN for one
    sample, contributions (S, R), offsets (S, R)); the contributions are additive over samples, so records of
    single samples combine into the ensemble's V exactly.
    """
    within = np.asarray(within, dtype=float)
    x0 = np.asarray(box_pressures, dtype=float)
    offsets = np.repeat((x0 - x0.mean())[:, None], within.shape[1], axis=1)
    contrib = within + offsets**2
    V = contrib.mean(axis=0)
    if len(x0) >= 2:
        err = contrib.std(axis=0, ddof=1) / np.sqrt(len(x0))
    else:
        err = np.full(within.shape[1], np.nan)
    return V, err, contrib, offsets


def _auto_nmax(box, rmin):
    """Grid size such that the largest complete shell K satisfies K·R_min ≥ 64 (capped at 1024)."""
    return int(np.clip(np.ceil(64.0 * max(box) / (2 * np.pi * rmin)), 16, 1024))


def _circle_variance(plist, R, quantity, n_circles, seed, regions=None):
    rng = np.random.default_rng(seed)
    vals = np.empty((len(plist), R.size, n_circles))
    for s, p in enumerate(plist):
        g = _geometry(p)
        L = np.asarray(g.box)
        for t, r in enumerate(R):
            if g.periodic:
                centres = rng.random((n_circles, 2)) * L
                vals[s, t] = circle_averages(g, r, centres, quantity)
            else:
                centres = region_circle_centres(regions[s], r, n_circles, rng)
                wfun, pref = CONTACT_WEIGHTS[quantity]
                vals[s, t] = circle_sums(g, r, centres, wfun(g), pref)  # plain distances inside the region
    mean = vals.mean(axis=(0, 2))
    dev2 = (vals - mean[None, :, None]) ** 2
    contrib = dev2.mean(axis=2)  # (S, nR)
    offsets = vals.mean(axis=2) - mean[None, :]
    V = contrib.mean(axis=0)
    if len(plist) >= 2:
        err = contrib.std(axis=0, ddof=1) / np.sqrt(len(plist))
        kind = "samples"
    else:
        m2 = dev2[0].mean(axis=1)
        m4 = (dev2[0] ** 2).mean(axis=1)
        err = np.sqrt(np.maximum(m4 - m2**2, 0.0) / n_circles)
        kind = "circles"
    return V, err, kind, contrib, offsets


def _variance(packings, radii, quantity, method, n_max, tol, n_circles, seed, integrated, margin=None):
    if method not in METHODS:
        raise fail("method", method, f"expected one of {METHODS}")
    raw = packing_list(packings)
    plist = [_geometry(p) for p in raw]
    if method == "fourier" and not all(g.periodic for g in plist):
        raise fail("packing.periodic", False, "method='fourier' needs a periodic packing; use method='circles' for walled frames")
    hmax = 0.5 * max(float(g.length.max()) for g in plist)
    regions = [analysis_region(p, margin) if not g.periodic else None for p, g in zip(raw, plist)]
    R = _radii(radii, [g.box for g in plist if g.periodic], hmax, method, [r for r in regions if r is not None])
    if method == "fourier":
        V, err, trunc, kind, used, contrib, offsets = _fourier_variance(plist, R, quantity, n_max, tol)
        nc = None
    else:
        if not (isinstance(n_circles, (int, np.integer)) and n_circles >= 2):
            raise fail("n_circles", n_circles, "must be an integer >= 2")
        V, err, kind, contrib, offsets = _circle_variance(plist, R, quantity, int(n_circles), seed, regions)
        trunc = np.zeros(R.size)
        used, nc = None, int(n_circles)
    out = Variance(R=R, V=V, stderr=err, truncation=trunc, n_samples=len(plist), method=method, error_kind=kind,
                   quantity=quantity, integrated=False, n_max=used, n_circles=nc, contributions=contrib,
                   offsets=offsets)
    return out.window_sums() if integrated else out


def pressure_variance(packings, radii, method: str = "fourier", *, n_max=None, tol: float = 1e-8,
                      n_circles: int = 2000, seed=0, integrated: bool = False, margin=None) -> Variance:
    """V_P(R) = ⟨P(R)²⟩ − ⟨P(R)⟩² over circles and samples (see module doc).

    ``n_max`` (fourier): grid half-width; default such that K·R_min ≥ 64 (truncation ≲ 1%).
    ``n_circles``, ``seed`` (circles): random centres per sample and radius.
    ``margin`` (walled packings, circles only): distance of the analysis region from the walls;
    default 2 largest diameters.
    """
    return _variance(packings, radii, "pressure", method, n_max, tol, n_circles, seed, integrated, margin)


def torque_variance(packings, radii, method: str = "fourier", *, n_max=None, tol: float = 1e-8,
                    n_circles: int = 2000, seed=0, integrated: bool = False, margin=None) -> Variance:
    """V_τ(R) for the torque density ½(σ_xy − σ_yx); ``integrated=True`` gives the variance of the
    window-integrated torque, (πR²)² V_τ (∝ R for hyperuniform torque, arXiv 2508.13589)."""
    return _variance(packings, radii, "torque", method, n_max, tol, n_circles, seed, integrated, margin)
