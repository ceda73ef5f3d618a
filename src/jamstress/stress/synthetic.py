"""Synthetic packings with known stress statistics, for tests and for validating an analysis.

- ``random_contacts``: random positions, contacts between nearby particles, independent random
  force vectors (no balance): flat S_P(k) at small k, V_P ∝ R^−2.
- ``balanced_contacts``: the same network with forces projected onto exact force balance
  (and optionally torque balance, seed lever arm): k_β σ̂_αβ = 0 at every k.
- ``walled_crop``: a walled frame cut out of a periodic packing (tests of the walled analysis).
- ``triangular_lattice``: equal disks on a triangular lattice under isotropic compression
  (optionally a uniform tangential force): in exact force balance, P known in closed form.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from ..errors import fail
from ..geometry import minimum_image
from ..packing import Contacts, Packing
from ._geometry import contact_geometry


def _make_packing(box, positions, radii, i, j, force):
    """A ``jamstress.Packing`` with these contacts (forces on i from j)."""
    return Packing(box=tuple(float(b) for b in box), positions=positions, radii=radii,
                   contacts=Contacts(i=i, j=j, force=force))


def random_contacts(n: int = 400, density: float = 1.2, seed: int = 0, *, reach: float = 1.1,
                    radius: float = 0.3, aspect_ratio: float = 1.0, force_scale: float = 1.0):
    """Random (Poisson) positions, a contact for every pair closer than ``reach``, random forces.

    The box has ``n/density`` area; forces are independent N(0, force_scale²) per component plus
    a repulsive normal mean ``force_scale`` (so P > 0). Radii are ``radius`` (they matter only for
    bookkeeping; branch vectors are centre differences).
    """
    rng = np.random.default_rng(seed)
    area = n / density
    ly = np.sqrt(area / aspect_ratio)
    box = np.array([aspect_ratio * ly, ly])
    x = rng.random((n, 2)) * box
    tree = cKDTree(x, boxsize=box)
    pairs = np.array(sorted(tree.query_pairs(reach)), dtype=np.int64).reshape(-1, 2)
    if pairs.shape[0] == 0:
        raise fail("reach", reach, "no pair of particles within reach; raise density or reach")
    i, j = pairs[:, 0], pairs[:, 1]
    r = minimum_image(x[i] - x[j], box)
    nrm = r / np.linalg.norm(r, axis=1)[:, None]
    force = force_scale * (rng.standard_normal((i.size, 2)) + nrm)
    return _make_packing(box, x, np.full(n, radius), i, j, force)


def _equilibrium_matrix(i, j, r, n, torque: bool):
    """B with (B f)[2p+a] = net force component a on particle p; rows 2n+p = net seed torque."""
    m = i.size
    rows, cols, vals = [], [], []
    for a in range(2):
        rows += [2 * i + a, 2 * j + a]
        cols += [2 * np.arange(m) + a] * 2
        vals += [np.ones(m), -np.ones(m)]
    if torque:
        # τ_c = −½ (r_x f_y − r_y f_x), applied to i and to j
        for p in (i, j):
            rows += [2 * n + p, 2 * n + p]
            cols += [2 * np.arange(m) + 1, 2 * np.arange(m)]
            vals += [-0.5 * r[:, 0], 0.5 * r[:, 1]]
    nrows = 3 * n if torque else 2 * n
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(nrows, 2 * m))


def balance_forces(packing, *, torque: bool = False, iterations: int = 4):
    """The packing with its contact forces projected onto exact force (and torque) balance.

    Orthogonal projection f ← f − Bᵀ(BBᵀ)⁺Bf onto the null space of the equilibrium matrix B,
    done by LSQR with iterative refinement; the result balances to ≈ 1e-12 of the force scale.
    """
    g = contact_geometry(packing)
    n = g.n_particles
    B = _equilibrium_matrix(g.i, g.j, g.r, n, torque)
    f = g.force.ravel().copy()
    for _ in range(iterations):
        y = spla.lsqr(B.T, f, atol=1e-15, btol=1e-15, iter_lim=20 * B.shape[0])[0]
        f = f - B.T @ y
    return _make_packing(g.box, np.asarray(packing.positions), np.asarray(packing.radii), g.i, g.j, f.reshape(-1, 2))


def balanced_contacts(n: int = 400, density: float = 1.2, seed: int = 0, *, torque: bool = False, **kw):
    """``random_contacts`` projected onto exact force balance (and torque balance if ``torque``)."""
    return balance_forces(random_contacts(n, density, seed, **kw), torque=torque)


def triangular_lattice(nx: int = 8, ny: int = 8, spacing: float = 1.0, *, normal_force: float = 1.0,
                       tangential_force: float = 0.0, overlap: float = 0.01, offset=(0.0, 0.0)):
    """Equal disks on a triangular lattice (``ny`` even) with uniform contact forces.

    Each of the 3N contacts carries F = normal_force·n + tangential_force·t on i (n = r̂_ij,
    t = ẑ × n). Every particle is in exact force balance; P = 3 N normal_force spacing / (2A),
    σ̄ = −P·I. With a tangential force, each particle feels the net torque −3·spacing·tangential_force.
    """
    if ny % 2:
        raise fail("ny", ny, "must be even for a periodic triangular lattice")
    a = float(spacing)
    box = np.array([nx * a, ny * a * np.sqrt(3) / 2])
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
    ix, iy = ix.ravel(), iy.ravel()
    x = np.stack([(ix + 0.5 * (iy % 2)) * a, iy * a * np.sqrt(3) / 2], axis=1) + np.asarray(offset)
    idx = lambda cx, cy: (cx % nx) + nx * (cy % ny)  # noqa: E731
    odd = iy % 2
    nbrs = [idx(ix + 1, iy), idx(ix + odd, iy + 1), idx(ix + odd - 1, iy + 1)]
    i = np.concatenate([np.arange(nx * ny)] * 3)
    j = np.concatenate(nbrs)
    r = minimum_image(x[i] - x[j], box)
    nrm = r / np.linalg.norm(r, axis=1)[:, None]
    tan = np.stack([-nrm[:, 1], nrm[:, 0]], axis=1)
    force = normal_force * nrm + tangential_force * tan
    radius = 0.5 * a * (1.0 + overlap)
    return _make_packing(box, x, np.full(nx * ny, radius), i, j, force)


def walled_crop(packing, origin=(0.0, 0.0), size=None, *, whole_disks: bool = False):
    """A walled frame (``periodic=False``) cut out of a periodic packing, for testing walled analyses.

    The frame is [0, w] x [0, h] = the periodic box from ``origin`` (wrapped) of ``size`` (default
    the whole box). Particles with centres in the frame (``whole_disks``: only those lying wholly inside
    it, as an experiment's walls hold them) are kept with their contacts whose bond
    does not leave the frame (in the periodic packing its minimum-image bond); the contacts cut
    by the frame edges are dropped and no wall contacts are added. Inside the frame, away from its
    edges, the stress field is the periodic packing's.
    """
    g = contact_geometry(packing)
    L = np.asarray(g.box)
    size = L if size is None else np.asarray(size, dtype=np.float64)
    if size.shape != (2,) or np.any(size <= 0) or np.any(size > L):
        raise fail("size", tuple(np.atleast_1d(size)), f"expected (w, h) with 0 < w <= {L[0]:g}, 0 < h <= {L[1]:g}")
    x = np.mod(g.positions - np.asarray(origin, dtype=np.float64), L)
    keep = np.all(x <= size, axis=1)
    if whole_disks:
        r = np.asarray(packing.radii, dtype=np.float64)[:, None]
        keep &= np.all((x - r >= 0) & (x + r <= size), axis=1)
    new = -np.ones(g.n_particles, np.int64)
    new[keep] = np.arange(int(keep.sum()))
    both = keep[g.i] & keep[g.j]
    plain = x[g.i] - x[g.j]
    same = both & np.all(np.abs(plain - g.r) < 1e-9 * L.max(), axis=1)
    radii = np.asarray(packing.radii)[keep]
    contacts = Contacts(i=new[g.i[same]], j=new[g.j[same]], force=g.force[same])
    return Packing(box=tuple(float(s) for s in size), positions=x[keep], radii=radii, contacts=contacts, periodic=False,
                   metadata={"created_by": "stress.synthetic.walled_crop", "origin": [float(v) for v in origin]})
