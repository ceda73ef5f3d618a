"""Densities carried by the contact segments and their Fourier fields (DESIGN.md §2.5–2.7).

Each density x(r) is Σ_c prefactor·w_c δ_segment(c) / A with a weight w_c per contact
(``CONTACT_WEIGHTS``): the pressure p = −½ tr σ (w_c = F_c·r_c, prefactor ½) and the torque
density t = ½(σ_xy − σ_yx) (w_c = F_x r_y − F_y r_x, prefactor −½). ``density_fields`` gives
their exact Fourier amplitudes X_k on the grid |n_x|, |n_y| ≤ n_max in one NUFFT; spectra,
variances and walled frames build on these.
"""

from __future__ import annotations

import numpy as np

from ..errors import fail
from ._fourier import _phi, hardy_sum, wavevectors
from ._geometry import _periodic

CONTACT_WEIGHTS = {
    # name: (weights from geometry, prefactor): X_k = prefactor/A Σ_c w_c e^{−ik·m} sinc
    "pressure": (lambda g: np.einsum("ma,ma->m", g.force, g.r), 0.5),
    "torque": (lambda g: g.force[:, 0] * g.r[:, 1] - g.force[:, 1] * g.r[:, 0], -0.5),
}


def packing_list(packings) -> list:
    """One packing (or ContactGeometry) as a one-element list; a sequence as a non-empty list."""
    if hasattr(packings, "contacts") or hasattr(packings, "midpoint"):
        return [packings]
    out = list(packings)
    if not out:
        raise fail("packings", "[]", "an empty ensemble; give at least one packing")
    return out


def half_plane(nx_max, ny_max):
    """Mask (Ny, Nx) picking one of each ±k pair (k ≠ 0): n_y > 0, or n_y = 0 and n_x > 0."""
    NX, NY = np.meshgrid(np.arange(-nx_max, nx_max + 1), np.arange(-ny_max, ny_max + 1))
    return (NY > 0) | ((NY == 0) & (NX > 0))


def density_fields(packing, n_max, quantities=("pressure", "torque"), tol: float = 1e-10, phi_hat=None):
    """(kx, ky, {name: X_k grid (Ny, Nx)}, geometry) for the named densities in one NUFFT (shared nodes)."""
    g = _periodic(packing, "a Fourier spectrum")
    kx, ky = wavevectors(g.box, n_max)
    w = np.stack([CONTACT_WEIGHTS[q][0](g) for q in quantities])
    grids = hardy_sum(g, w, n_max, tol)
    phi = _phi(phi_hat, kx, ky)
    return kx, ky, {q: (phi * CONTACT_WEIGHTS[q][1] / g.area) * grids[t] for t, q in enumerate(quantities)}, g
