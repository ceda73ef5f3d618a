"""Forward model: the photoelastic image a packing would give in a circular polariscope.

Stress of a disk loaded at its rim by point forces (plane stress, Flamant superposition): with
F_k the force on the disk at the rim point A_k, d_k = x − A_k,

    σ(x) = Σ_k −(2/π) (F_k·d_k) d_k⊗d_k / |d_k|⁴          (+ an isotropic term, left out)

and Δσ = √((σxx − σyy)² + 4σxy²). Forces are per unit thickness (2D), so σ·thickness = F/length
and f_σ is in force per length. Dark field: I = sin²(π Δσ / f_σ) inside a disk, 0 outside;
bright field: I = cos²(π Δσ / f_σ) inside, 1 outside (the polariscope's background).

Loads: contact (i, j) loads disk i at x_i + R_i n̂_ij (n̂_ij the unit minimum-image vector from
i to j) with ``contacts.force`` (on i from j) and disk j at x_j − R_j n̂_ij with its opposite; a
wall contact loads its disk at the rim point in the direction of ``wall_contacts.point``.

Pixels: ``image[r, c]`` samples x = (c + ½)/ppu, y = (r + ½)/ppu (rows along +y); the image is
round(Ly·ppu) x round(Lx·ppu). Periodic packings wrap: a disk across the box edge appears on both
sides, with the image's own period (ncol/ppu, nrow/ppu), which is the box only when Lx·ppu and
Ly·ppu are integers (otherwise the wrapped part is shifted by the rounding, under half a pixel).
A walled packing's image covers its frame. Where disks overlap a pixel belongs to the disk it
lies deepest in (smallest |x − x_i|² − R_i²).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ..errors import fail
from ..packing import Packing
from . import _kernels as K


@dataclass(frozen=True)
class Loads:
    """Rim loads of every disk, CSR by disk.

    start   : (N+1,) loads of disk i are rows start[i]:start[i+1]
    offsets : (L, 2) rim point minus disk centre (length units)
    forces  : (L, 2) force on the disk
    source  : (L,) contact index (≥ 0) or −1 − wall contact index
    side    : (L,) +1 for the contact's i side (force as stored), −1 for its j side (opposite)
    """

    start: np.ndarray
    offsets: np.ndarray
    forces: np.ndarray
    source: np.ndarray
    side: np.ndarray


def check_packing(packing) -> Packing:
    if not isinstance(packing, Packing):
        raise fail("packing", type(packing).__name__, "expected a jamstress.Packing")
    return packing


def contact_normals(packing: Packing) -> np.ndarray:
    """(M, 2) unit minimum-image vectors n̂_ij from disk i to disk j of every contact."""
    c = packing.contacts
    d = packing.positions[c.j] - packing.positions[c.i]
    if packing.periodic:
        box = np.array(packing.box)
        d -= box * np.rint(d / box)
    norm = np.hypot(d[:, 0], d[:, 1])
    bad = np.nonzero(norm == 0)[0]
    if bad.size:
        raise fail(f"contacts[{bad[0]}]", (int(c.i[bad[0]]), int(c.j[bad[0]])), "the two disks have the same centre")
    return d / norm[:, None]


def rim_loads(packing: Packing, contact_forces=None, wall_forces=None) -> Loads:
    """The packing's contacts and wall contacts as rim loads (module docstring)."""
    c, w = packing.contacts, packing.wall_contacts
    fc = c.force if contact_forces is None else np.asarray(contact_forces, np.float64)
    fw = w.force if wall_forces is None else np.asarray(wall_forces, np.float64)
    n_hat = contact_normals(packing)
    m, mw = len(c), len(w)
    disk = np.concatenate([c.i, c.j, w.i])
    offsets = np.concatenate([packing.radii[c.i, None] * n_hat, -packing.radii[c.j, None] * n_hat, np.zeros((mw, 2))])
    if mw:
        lever = w.point - packing.positions[w.i]
        norm = np.hypot(lever[:, 0], lever[:, 1])
        bad = np.nonzero(norm == 0)[0]
        if bad.size:
            raise fail(f"wall_contacts.point[{bad[0]}]", tuple(w.point[bad[0]]), "is the disk's centre")
        offsets[2 * m:] = packing.radii[w.i, None] * lever / norm[:, None]
    forces = np.concatenate([fc, -fc, fw]).reshape(-1, 2)
    source = np.concatenate([np.arange(m), np.arange(m), -1 - np.arange(mw)]).astype(np.int64)
    side = np.concatenate([np.ones(m), -np.ones(m), np.ones(mw)]).astype(np.int64)
    order = np.argsort(disk, kind="stable")
    start = np.zeros(packing.n + 1, np.int64)
    np.add.at(start, disk + 1, 1)
    return Loads(start=np.cumsum(start), offsets=np.ascontiguousarray(offsets[order]),
                 forces=np.ascontiguousarray(forces[order]), source=source[order], side=side[order])


def image_shape(packing: Packing, pixels_per_unit: float) -> tuple:
    """(rows, columns) = (round(Ly·ppu), round(Lx·ppu))."""
    ppu = check_ppu(pixels_per_unit)
    return (int(round(packing.box[1] * ppu)), int(round(packing.box[0] * ppu)))


def check_ppu(pixels_per_unit) -> float:
    return check_positive("pixels_per_unit", pixels_per_unit)


def check_positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise fail(name, value, "must be a positive number") from None
    if not (math.isfinite(v) and v > 0):
        raise fail(name, value, "must be a positive number")
    return v


def check_non_negative(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise fail(name, value, "must be a number >= 0") from None
    if not (math.isfinite(v) and v >= 0):
        raise fail(name, value, "must be a number >= 0")
    return v


def _warn_inexact_wrap(packing: Packing, ppu: float) -> None:
    if packing.periodic:
        for name, length in (("Lx", packing.box[0]), ("Ly", packing.box[1])):
            px = length * ppu
            if abs(px - round(px)) > 1e-9 * max(1.0, px):
                warnings.warn(f"{name}·ppu = {px:.6g} is not an integer: the periodic wrap of the image is off "
                              f"by {abs(px - round(px)):.3g} px", stacklevel=3)


def pixel_owners(packing: Packing, pixels_per_unit: float) -> np.ndarray:
    """(rows, columns) int64 map of the disk owning each pixel centre, −1 outside every disk."""
    packing = check_packing(packing)
    return _owners(packing, check_ppu(pixels_per_unit), image_shape(packing, pixels_per_unit))


def _owners(packing: Packing, ppu: float, shape: tuple) -> np.ndarray:
    nrow, ncol = shape
    if nrow < 1 or ncol < 1:
        raise fail("pixels_per_unit", ppu, f"gives an empty image for the box {packing.box}")
    owner = np.empty((nrow, ncol), np.int64)
    K.owner_map(packing.positions, packing.radii, ppu, nrow, ncol, packing.periodic, owner)
    return owner


def stress_difference(packing: Packing, pixels_per_unit: float) -> np.ndarray:
    """Δσ = √((σxx − σyy)² + 4σxy²) at every pixel centre, 0 outside the disks; (rows, columns) float64."""
    packing = check_packing(packing)
    ppu = check_ppu(pixels_per_unit)
    _warn_inexact_wrap(packing, ppu)
    return _stress_difference(packing, ppu, image_shape(packing, ppu))[0]


def _stress_difference(packing: Packing, ppu: float, shape: tuple) -> tuple:
    """(Δσ map, owner map) on a grid of ``shape`` pixels of size 1/ppu."""
    loads = rim_loads(packing)
    owner = _owners(packing, ppu, shape)
    out = np.empty(owner.shape)
    K.stress_difference_map(packing.positions, packing.radii, loads.start, loads.offsets, loads.forces, ppu,
                            packing.periodic, owner, out)
    return out, owner


def intensity(delta_sigma: np.ndarray, inside: np.ndarray, f_sigma: float, bright_field: bool = False) -> np.ndarray:
    """sin²(πΔσ/f_σ) (dark field) or cos² (bright field) inside, background 0 or 1 outside."""
    phase = np.pi * delta_sigma / f_sigma
    inner = np.cos(phase) ** 2 if bright_field else np.sin(phase) ** 2
    return np.where(inside, inner, 1.0 if bright_field else 0.0)


def apply_psf(image: np.ndarray, psf_sigma: float, periodic: bool, background: float) -> np.ndarray:
    """Gaussian blur of ``psf_sigma`` pixels (sampled kernel on ±int(4σ+½) px), wrapped when
    periodic, continued by ``background`` otherwise. psf_sigma = 0 returns the image."""
    if psf_sigma == 0:
        return image
    out = np.empty_like(image)
    K.blur(np.ascontiguousarray(image, np.float64), K.gaussian_weights(psf_sigma), periodic, background, out)
    return out


def render(packing: Packing, pixels_per_unit: float, f_sigma: float, *, psf_sigma: float = 0.0, noise: float = 0.0,
           seed: int = 0, bright_field: bool = False, supersample: int = 1) -> np.ndarray:
    """The polariscope image of ``packing`` (module docstring): (rows, columns) float64 in [0, 1].

    supersample : each pixel is the mean of s x s samples at ((c + (a+½)/s)/ppu, (r + (b+½)/s)/ppu);
                  1 samples the pixel centre
    psf_sigma   : Gaussian PSF in pixels, applied after supersampling (periodic for periodic packings)
    noise       : std of additive Gaussian noise (``numpy.random.default_rng(seed)``), then clipped to [0, 1]
    """
    packing = check_packing(packing)
    ppu = check_ppu(pixels_per_unit)
    f_sigma = check_positive("f_sigma", f_sigma)
    psf_sigma = check_non_negative("psf_sigma", psf_sigma)
    noise = check_non_negative("noise", noise)
    if isinstance(supersample, bool) or not isinstance(supersample, (int, np.integer)) or supersample < 1:
        raise fail("supersample", supersample, "must be an integer >= 1")
    _warn_inexact_wrap(packing, ppu)
    s = int(supersample)
    nrow, ncol = image_shape(packing, ppu)
    # the s-times finer grid's pixel centres are exactly the supersample points
    ds, owner = _stress_difference(packing, ppu * s, (nrow * s, ncol * s))
    img = intensity(ds, owner >= 0, f_sigma, bright_field)
    if s > 1:
        img = img.reshape(nrow, s, ncol, s).mean(axis=(1, 3))
    img = apply_psf(img, psf_sigma, packing.periodic, 1.0 if bright_field else 0.0)
    if noise > 0:
        img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return np.clip(img, 0.0, 1.0)
