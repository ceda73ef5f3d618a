"""Theory checks of mechanical balance (DESIGN.md §2.8, PRB 103, 054110).

Identity (any forces): k_β σ̂_αβ(k) = (1/(iA)) Σ_i F_i^α e^{−ik·x_i}, F_i the net contact force
on particle i (φ̂ = 1). It vanishes at every k when every particle is in force balance, and then
σ̂(k) = 2T_k k̂⊗t̂ − 2P_k t̂⊗t̂ with t̂ = ẑ × k̂. In general the remainder is
a (k̂⊗k̂ − t̂⊗t̂) + c (t̂⊗k̂ + k̂⊗t̂) with a = k̂·σ̂·k̂, c = t̂·σ̂·k̂, the two components of σ̂·k̂
(i.e. of the balance residual divided by |k|).
"""

from __future__ import annotations

from dataclasses import dataclass

import finufft
import numpy as np

from ._fourier import _check_tol, _finufft_eps, _modes, fourier_stress
from ._geometry import _geometry, contact_geometry, net_forces


@dataclass(frozen=True)
class BalanceCheck:
    """kx, ky; lhs = k_β σ̂_αβ and rhs = (1/iA) Σ_i F_i^α e^{−ik·x_i}, both (2, Ny, Nx);
    scale = max_k |k| · max_αβ |σ̂_αβ(k)|; identity_error = max |lhs − rhs| / scale (numerical
    accuracy, ≈ tol); balance = max_{k≠0} |lhs| / scale (≈ 0 for a balanced packing, O(1/√N)
    or more for random forces); max_net_force = max_i |F_i|."""

    kx: np.ndarray
    ky: np.ndarray
    lhs: np.ndarray
    rhs: np.ndarray
    scale: float
    identity_error: float
    balance: float
    max_net_force: float


@dataclass(frozen=True)
class DecompositionCheck:
    """residual = σ̂ − (2T k̂⊗t̂ − 2P t̂⊗t̂), (2, 2, Ny, Nx), zero at k = 0 by convention;
    relative = max_{k≠0} |residual| / max_{k≠0} |σ̂|; P, T the grids used."""

    kx: np.ndarray
    ky: np.ndarray
    residual: np.ndarray
    relative: float
    P: np.ndarray
    T: np.ndarray


def particle_transform(packing, strengths, n_max, tol: float = 1e-10) -> np.ndarray:
    """Σ_i s_i e^{−ik·x_i} on the grid (ntr, Ny, Nx) by finufft type 1 (point sources at centres)."""
    nx, ny = _modes(n_max)
    lx, ly = (float(v) for v in packing.box)
    x = np.asarray(packing.positions, dtype=np.float64)
    tx, ty = x[:, 0] / lx, x[:, 1] / ly
    px = 2 * np.pi * (tx - np.floor(tx + 0.5))
    py = 2 * np.pi * (ty - np.floor(ty + 0.5))
    c = np.ascontiguousarray(np.atleast_2d(np.asarray(strengths, dtype=np.float64)), dtype=np.complex128)
    f = finufft.nufft2d1(px, py, c, n_modes=(2 * nx + 1, 2 * ny + 1), eps=_finufft_eps(_check_tol(tol)),
                         isign=-1)
    f = np.asarray(f).reshape(c.shape[0], 2 * nx + 1, 2 * ny + 1)
    return np.swapaxes(f, 1, 2)


def balance_residual(packing, n_max, tol: float = 1e-10) -> BalanceCheck:
    """Compare k_β σ̂_αβ with (1/iA) Σ_i F_i^α e^{−ik·x_i} on the full grid (see ``BalanceCheck``)."""
    g = _geometry(packing)
    kx, ky, sigma = fourier_stress(g, n_max, tol)
    KX, KY = np.meshgrid(kx, ky)
    lhs = sigma[:, 0] * KX + sigma[:, 1] * KY
    F = net_forces(g)
    rhs = particle_transform(g, F.T, n_max, tol) / (1j * g.area)
    K = np.hypot(KX, KY)
    scale = float(np.max(K * np.max(np.abs(sigma), axis=(0, 1))))
    nz = K > 0
    return BalanceCheck(kx=kx, ky=ky, lhs=lhs, rhs=rhs, scale=scale,
                        identity_error=float(np.max(np.abs(lhs - rhs)) / scale),
                        balance=float(np.max(np.abs(lhs[:, nz])) / scale),
                        max_net_force=float(np.max(np.hypot(F[:, 0], F[:, 1]))))


def decomposition(kx, ky, P, T) -> np.ndarray:
    """2T k̂⊗t̂ − 2P t̂⊗t̂ on the grid, (2, 2, Ny, Nx); t̂ = ẑ × k̂ = (−k̂_y, k̂_x); zero at k = 0."""
    KX, KY = np.meshgrid(kx, ky)
    K = np.hypot(KX, KY)
    with np.errstate(invalid="ignore", divide="ignore"):
        khat = np.stack([np.where(K > 0, KX / K, 0.0), np.where(K > 0, KY / K, 0.0)])
    that = np.stack([-khat[1], khat[0]])
    return 2.0 * T * khat[:, None] * that[None, :] - 2.0 * P * that[:, None] * that[None, :]


def decomposition_residual(packing, n_max, tol: float = 1e-10) -> DecompositionCheck:
    """σ̂ − (2T k̂⊗t̂ − 2P t̂⊗t̂); ≈ 0 at k ≠ 0 only when the packing is in force balance."""
    g = _geometry(packing)
    kx, ky, sigma = fourier_stress(g, n_max, tol)
    P = -0.5 * (sigma[0, 0] + sigma[1, 1])
    T = 0.5 * (sigma[0, 1] - sigma[1, 0])
    res = sigma - decomposition(kx, ky, P, T)
    nx, ny = _modes(n_max)
    res[:, :, ny, nx] = 0.0
    nz = np.ones(P.shape, bool)
    nz[ny, nx] = False
    rel = float(np.max(np.abs(res[:, :, nz])) / np.max(np.abs(sigma[:, :, nz])))
    return DecompositionCheck(kx=kx, ky=ky, residual=res, relative=rel, P=P, T=T)


@dataclass(frozen=True)
class ForceBalance:
    """Per-particle mechanical balance of a packing's contact (and wall) forces.

    net_force  : (N, 2) Σ of the forces on each particle (``net_forces`` plus the wall forces)
    net_torque : (N,) Σ (p − x_i) × F, contact points p on the particle surface along the branch
                 (r_i from the centre) or the given wall contact point
    force_scale: (N,) Σ |F| over the particle's contacts
    relative   : (N,) |net_force| / force_scale (NaN for particles without contacts)
    """

    net_force: np.ndarray
    net_torque: np.ndarray
    force_scale: np.ndarray
    relative: np.ndarray

    def summary(self) -> dict:
        rel = self.relative[np.isfinite(self.relative)]
        if rel.size == 0:
            return {"particles_with_contacts": 0}
        return {"particles_with_contacts": int(rel.size), "median_relative": float(np.median(rel)),
                "max_relative": float(rel.max()), "mean_relative": float(rel.mean())}


def force_balance(packing) -> ForceBalance:
    """Net force and torque on every particle from its contacts and wall contacts, with contact points
    on the surfaces (lever arms r_i, r_j along the branch); experiments are never exactly balanced."""
    g = contact_geometry(packing, allow_empty=True)
    n = g.n_particles
    radii = np.asarray(packing.radii, dtype=np.float64)
    net = net_forces(g)
    mag = np.hypot(g.force[:, 0], g.force[:, 1])
    scale = np.bincount(g.i, mag, n) + np.bincount(g.j, mag, n)
    cross = g.normal[:, 0] * g.force[:, 1] - g.normal[:, 1] * g.force[:, 0]
    torque = -(np.bincount(g.i, radii[g.i] * cross, n) + np.bincount(g.j, radii[g.j] * cross, n))
    w = getattr(packing, "wall_contacts", None)
    if w is not None and len(w):
        lever = w.point - g.positions[w.i]
        np.add.at(net, w.i, w.force)
        np.add.at(scale, w.i, np.hypot(w.force[:, 0], w.force[:, 1]))
        np.add.at(torque, w.i, lever[:, 0] * w.force[:, 1] - lever[:, 1] * w.force[:, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(scale > 0, np.hypot(net[:, 0], net[:, 1]) / scale, np.nan)
    return ForceBalance(net_force=net, net_torque=torque, force_scale=scale, relative=rel)
