"""Periodic geometry: the one minimum-image rule of the package, as a scalar numba kernel and an array form.

The rule: the minimum image of a difference d along an axis of length L is d − nL with the
integer n that puts it in (−L/2, L/2]; a tie, |d − nL| = L/2, goes to +L/2. The two forms give
the same bits wherever both apply:

- ``min_image(d, length)``: scalar, ``numba.njit`` (the engine, the neighbor list, packing
  generation; compiled for CUDA from its ``py_func``). One conditional shift, no division, so it
  is exact; it assumes |d| < 3L/2, which holds for differences of coordinates wrapped into [0, L).
- ``minimum_image(d, box)``: arrays (..., 2) per axis of ``box`` = (Lx, Ly), any finite d: first
  ``fmod`` (exact) into (−L, L), then the same shift.

A tie changes no physics: the engine uses the image only inside a cutoff below L/2 (the Verlet
skin is capped so that two interaction ranges fit in the box), where both images of a tie have
the same length.
"""

import numba
import numpy as np


@numba.njit(cache=True)
def min_image(d, length):
    """d (a coordinate difference, |d| < 3/2 length) shifted by ±length into (−length/2, length/2]."""
    if d > 0.5 * length:
        return d - length
    if d <= -0.5 * length:
        return d + length
    return d


def minimum_image(d: np.ndarray, box) -> np.ndarray:
    """Difference vectors d (..., 2) wrapped per axis into (−L/2, L/2] (ties at +L/2), box = (Lx, Ly); a new array."""
    L = np.asarray(box, dtype=np.float64)
    r = np.fmod(np.asarray(d, dtype=np.float64), L)
    half = 0.5 * L
    return np.where(r > half, r - L, np.where(r <= -half, r + L, r))
