"""Circle averages of a segment-carried density, exactly: chord fractions of the contact segments.

X(R; c) = (prefactor/πR²) Σ_c w_c ℓ_c(R, c), ℓ_c the fraction of segment c inside the circle of
radius R about c (analytic segment–circle intersection), with the weights and prefactors of
``_densities.CONTACT_WEIGHTS``. Periodic frames use minimum-image distances (so R ≤ L/2 −
max|r_c|/2); walled frames plain ones. ``disk_window`` is the Fourier transform of the normalised
disk, w_R(k) = 2 J₁(kR)/(kR), through which the same average reads Σ_k X_k w_R(k) e^{ik·c}.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.special import j1

from ..geometry import minimum_image
from ._densities import CONTACT_WEIGHTS
from ._geometry import _periodic


def disk_window(k, R) -> np.ndarray:
    """w_R(k) = 2 J₁(kR)/(kR), with w_R(0) = 1."""
    x = np.asarray(k, dtype=np.float64) * R
    out = np.ones_like(x)
    nz = x != 0
    out[nz] = 2.0 * j1(x[nz]) / x[nz]
    return out


def chord_fractions(d, r, R):
    """Fraction of the segment {d + s r, s ∈ [−½, ½]} inside the circle |x| < R (centre at 0).

    d (P, 2) midpoint minus centre (minimum image), r (P, 2) segment vectors. Solves
    |d + s r|² = R² for s and clips the root interval to [−½, ½].
    """
    a = np.einsum("pa,pa->p", r, r)
    b = np.einsum("pa,pa->p", r, d)
    c = np.einsum("pa,pa->p", d, d) - R * R
    disc = b * b - a * c
    ok = disc > 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    lo = np.maximum((-b - sq) / a, -0.5)
    hi = np.minimum((-b + sq) / a, 0.5)
    return np.where(ok, np.maximum(hi - lo, 0.0), 0.0)


def circle_averages(packing, R: float, centres, quantity: str = "pressure", chunk: int = 2_000_000):
    """Exact circle averages X(R; c) at the given centres (C, 2) of one periodic packing."""
    g = _periodic(packing, "the circle estimator")
    wfun, pref = CONTACT_WEIGHTS[quantity]
    w = wfun(g)
    return circle_sums(g, R, centres, w, pref, box=np.asarray(g.box), chunk=chunk)


def circle_sums(g, R: float, centres, weights, prefactor, *, box=None, chunk: int = 2_000_000):
    """prefactor/(πR²) Σ_c weights_c · (chord fraction of segment c inside each circle), centres (C, 2).

    ``box`` (Lx, Ly): periodic distances (midpoints and centres wrapped); None: plain distances
    (walled frames).
    """
    centres = np.atleast_2d(np.asarray(centres, dtype=np.float64))
    mid = g.midpoint
    if box is not None:
        mid = np.mod(mid, box)
        mid[mid >= box] = 0.0
        centres = np.mod(centres, box)
        centres[centres >= box] = 0.0
    hmax = 0.5 * float(g.length.max())
    tree = cKDTree(mid, boxsize=box)
    out = np.zeros(centres.shape[0])
    # process centres in blocks sized so that the pair list stays below ``chunk``
    per = max(1, int(np.pi * (R + hmax) ** 2 * len(g) / g.area) + 1)
    step = max(1, chunk // per)
    for s in range(0, centres.shape[0], step):
        lists = tree.query_ball_point(centres[s:s + step], R + hmax)
        lens = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
        if lens.sum() == 0:
            continue
        idx = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists if len(x)])
        who = np.repeat(np.arange(len(lists)), lens)
        d = mid[idx] - centres[s:s + step][who]
        if box is not None:
            d = minimum_image(d, box)
        f = chord_fractions(d, g.r[idx], R)
        out[s:s + step] = np.bincount(who, f * weights[idx], minlength=len(lists))
    return prefactor / (np.pi * R * R) * out
