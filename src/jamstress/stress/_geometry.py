"""Contact geometry of a static packing, box stress and pressure (DESIGN.md §2.5).

A packing is duck-typed: ``p.box`` -> (Lx, Ly); ``p.positions`` (N, 2); ``p.radii`` (N,);
``p.contacts`` with ``.i``, ``.j`` (M,) particle indices and ``.force`` (M, 2), the force on i
from j. The branch vector is r_ij = x_i − x_j wrapped into (−L/2, L/2] (minimum image), the
contact segment runs from x_i to x_i − r_ij, its midpoint is m = x_i − r_ij/2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import fail
from ..geometry import minimum_image


@dataclass(frozen=True)
class ContactGeometry:
    """Per-contact geometry and forces of one packing.

    i, j        : (M,) int64 particle indices
    r           : (M, 2) branch vectors r_ij = x_i − x_j (minimum image)
    midpoint    : (M, 2) bond midpoints x_i − r_ij/2, wrapped into [0, Lx) x [0, Ly)
    length      : (M,) |r_ij|
    normal      : (M, 2) unit normal n = r_ij/|r_ij| (from j to i)
    tangent     : (M, 2) unit tangent t = ẑ × n = (−n_y, n_x)
    force       : (M, 2) force on i from j
    f_n, f_t    : (M,) components F·n (> 0 repulsive) and F·t
    force_n, force_t : (M, 2) the normal and tangential force vectors (f_n n, f_t t)
    box         : (Lx, Ly);  area : Lx·Ly;  positions : (N, 2) particle centres
    periodic    : False for a walled frame (``packing.periodic``): r_ij is then not wrapped; the
                  spectra then window an analysis region (``_walled``) and the variance takes
                  circles inside it (method="circles")
    """

    i: np.ndarray
    j: np.ndarray
    r: np.ndarray
    midpoint: np.ndarray
    length: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    force: np.ndarray
    f_n: np.ndarray
    f_t: np.ndarray
    box: tuple
    n_particles: int
    positions: np.ndarray
    periodic: bool = True

    @property
    def area(self) -> float:
        return float(self.box[0] * self.box[1])

    @property
    def force_n(self) -> np.ndarray:
        return self.f_n[:, None] * self.normal

    @property
    def force_t(self) -> np.ndarray:
        return self.f_t[:, None] * self.tangent

    def __len__(self) -> int:
        return int(self.i.shape[0])


def _box(packing) -> tuple:
    try:
        lx, ly = (float(v) for v in packing.box)
    except (TypeError, ValueError):
        raise fail("packing.box", getattr(packing, "box", None), "expected (Lx, Ly)") from None
    if not (np.isfinite(lx) and np.isfinite(ly) and lx > 0 and ly > 0):
        raise fail("packing.box", (lx, ly), "box lengths must be positive and finite")
    return lx, ly


def contact_geometry(packing, *, allow_empty: bool = False) -> ContactGeometry:
    """Branch vectors, midpoints and the normal/tangential split of the contact forces.

    Raises a one-line ``JamstressError`` for a packing without contacts (unless ``allow_empty``),
    non-finite positions or forces, or bad indices.
    """
    box = _box(packing)
    x = np.asarray(packing.positions, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2:
        raise fail("packing.positions", f"array of shape {x.shape}", "expected shape (N, 2)")
    if not np.all(np.isfinite(x)):
        raise fail("packing.positions", "non-finite values", "positions must be finite")
    n = x.shape[0]
    c = getattr(packing, "contacts", None)
    if c is None or getattr(c, "i", None) is None or len(c.i) == 0:
        if not allow_empty:
            raise fail("packing.contacts", "no contacts", "the stress of a packing without contacts is zero; nothing to analyse")
        i = np.zeros(0, np.int64)
        j = np.zeros(0, np.int64)
        f = np.zeros((0, 2))
    else:
        i = np.asarray(c.i, dtype=np.int64)
        j = np.asarray(c.j, dtype=np.int64)
        f = getattr(c, "force", None)
        if f is None:
            raise fail("packing.contacts.force", None, "contact forces are needed for the stress")
        f = np.asarray(f, dtype=np.float64)
    m = i.shape[0]
    if j.shape != (m,) or f.shape != (m, 2):
        raise fail("packing.contacts", f"i {i.shape}, j {j.shape}, force {f.shape}", "expected (M,), (M,), (M, 2)")
    bad = np.nonzero(~np.all(np.isfinite(f), axis=1))[0]
    if bad.size:
        raise fail(f"packing.contacts.force[{bad[0]}]", tuple(f[bad[0]]), "contact forces must be finite")
    for name, arr in (("i", i), ("j", j)):
        badi = np.nonzero((arr < 0) | (arr >= n))[0]
        if badi.size:
            raise fail(f"packing.contacts.{name}[{badi[0]}]", int(arr[badi[0]]), f"not a particle index in [0, {n})")
    periodic = bool(getattr(packing, "periodic", True))
    r = minimum_image(x[i] - x[j], box) if periodic else x[i] - x[j]
    length = np.hypot(r[:, 0], r[:, 1])
    zero = np.nonzero(length == 0.0)[0]
    if zero.size:
        raise fail(f"packing.contacts[{zero[0]}]", (int(i[zero[0]]), int(j[zero[0]])), "coincident particle centres")
    nrm = r / length[:, None] if m else np.zeros((0, 2))
    tan = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1) if m else np.zeros((0, 2))
    mid = np.mod(x[i] - 0.5 * r, np.asarray(box)) if periodic else x[i] - 0.5 * r
    return ContactGeometry(i=i, j=j, r=r, midpoint=mid, length=length, normal=nrm, tangent=tan, force=f,
                           f_n=np.einsum("ma,ma->m", f, nrm), f_t=np.einsum("ma,ma->m", f, tan),
                           box=box, n_particles=n, positions=x, periodic=periodic)


def _geometry(obj, allow_empty: bool = False) -> ContactGeometry:
    return obj if isinstance(obj, ContactGeometry) else contact_geometry(obj, allow_empty=allow_empty)


def _periodic(obj, what: str) -> ContactGeometry:
    """The geometry of a periodic packing, or a one-line error naming ``what`` for a walled one."""
    g = _geometry(obj)
    if not g.periodic:
        raise fail("packing.periodic", False, f"{what} needs a periodic packing (walled frames: the spectra window "
                   "an analysis region, the variance takes method='circles')")
    return g


def box_stress(packing) -> np.ndarray:
    """Static contact stress σ̄_αβ = −(1/A) Σ_c F_c^α r_c^β, (2, 2) (DESIGN §2.5, kinetic part excluded).

    Particle–particle contacts only (wall contacts of a walled frame are not included)."""
    g = _geometry(packing)
    return -np.einsum("ma,mb->ab", g.force, g.r) / g.area


def wall_stress(packing) -> np.ndarray:
    """The walls' part of a walled frame's mean stress, (2, 2): −(1/A) Σ_w F_w^α (x_i − p_w)^β over its wall
    contacts (force F_w on disk i at the wall point p_w), so that ``box_stress + wall_stress`` is the frame's
    stress with every contact's branch from the disk centre to the contact point; zeros without wall contacts."""
    w = packing.wall_contacts
    if w is None or len(w) == 0:
        return np.zeros((2, 2))
    arm = np.asarray(packing.positions)[w.i] - w.point
    return -np.einsum("ma,mb->ab", w.force, arm) / float(np.prod(packing.box))


def pressure(packing) -> float:
    """P = −½ tr σ̄ = (1/2A) Σ_c F_c·r_c, > 0 in compression (LAMMPS ``compute pressure NULL virial`` in 2D)."""
    g = _geometry(packing)
    return float(np.einsum("ma,ma->", g.force, g.r) / (2.0 * g.area))


def net_forces(packing) -> np.ndarray:
    """(N, 2) net contact force on every particle: Σ_c over contacts, +F on i and −F on j."""
    g = _geometry(packing, allow_empty=True)
    out = np.zeros((g.n_particles, 2))
    for a in range(2):
        out[:, a] = np.bincount(g.i, g.force[:, a], g.n_particles) - np.bincount(g.j, g.force[:, a], g.n_particles)
    return out


def net_torques(packing) -> np.ndarray:
    """(N,) net contact torque with the seed lever arm: τ_ij = −½ (r_ij × F_ij)·ẑ on i and on j alike."""
    g = _geometry(packing, allow_empty=True)
    tau = -0.5 * (g.r[:, 0] * g.force[:, 1] - g.r[:, 1] * g.force[:, 0])
    return np.bincount(g.i, tau, g.n_particles) + np.bincount(g.j, tau, g.n_particles)
