"""G², the gradient-squared force estimate of photoelastic disks (Majmudar's thesis; PeGS; pepe).

Per pixel, with the central differences to the horizontal, vertical and two diagonal neighbours,
G² = (g_h²/4 + g_v²/4 + g_d1²/8 + g_d2²/8) / 4 (``gradient_squared``). Per disk, G² is summed
over the pixels the disk owns whose whole 3 x 3 neighbourhood lies inside it (``disk_g2``; the
rim's jump from the dark background would otherwise dominate). G² grows with the load — about
linearly in Σ|F| below a few fringes — so a calibration on rendered diametral loads
(``calibrate_g2``) turns it into a force estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import fail
from ..packing import Packing, WallContacts
from . import _kernels as K
from .forward import check_packing, check_positive, check_ppu, image_shape, pixel_owners, render


def gradient_squared(image) -> np.ndarray:
    """G² of every pixel of a 2D image (border pixels 0); (rows, columns) float64."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2 or min(img.shape) < 3:
        raise fail("image", f"array of shape {img.shape}", "expected a 2D image of at least 3 x 3 pixels")
    out = np.empty(img.shape)
    K.gradient_squared(np.ascontiguousarray(img), out)
    return out


def interior_mask(packing: Packing, pixels_per_unit: float, owners: np.ndarray | None = None,
                  margin_px: float = 1.5) -> np.ndarray:
    """Owner map restricted to pixels at least ``margin_px`` pixels inside their disk's rim (−1 elsewhere)."""
    ppu = check_ppu(pixels_per_unit)
    owners = pixel_owners(packing, ppu) if owners is None else owners
    rows, cols = np.nonzero(owners >= 0)
    i = owners[rows, cols]
    dx = (cols + 0.5) / ppu - packing.positions[i, 0]
    dy = (rows + 0.5) / ppu - packing.positions[i, 1]
    if packing.periodic:
        lx, ly = owners.shape[1] / ppu, owners.shape[0] / ppu
        dx -= lx * np.round(dx / lx)
        dy -= ly * np.round(dy / ly)
    keep = np.hypot(dx, dy) < packing.radii[i] - margin_px / ppu
    out = np.full(owners.shape, -1, np.int64)
    out[rows[keep], cols[keep]] = i[keep]
    return out


def disk_g2(image, packing: Packing, pixels_per_unit: float) -> np.ndarray:
    """(N,) sum of G² over each disk's interior pixels (``interior_mask``)."""
    packing = check_packing(packing)
    img = check_image(image, packing, pixels_per_unit)
    g2 = gradient_squared(img)
    mask = interior_mask(packing, pixels_per_unit)
    inside = mask >= 0
    return np.bincount(mask[inside], weights=g2[inside], minlength=packing.n)


def check_image(image, packing: Packing, pixels_per_unit: float) -> np.ndarray:
    """The image as float64, or a one-line error when its shape is not the packing's box at ``ppu``."""
    try:
        img = np.asarray(image, dtype=np.float64)
    except (TypeError, ValueError):
        raise fail("image", type(image).__name__, "not an array of numbers") from None
    want = image_shape(packing, pixels_per_unit)
    if img.shape != want:
        raise fail("image", f"array of shape {img.shape}",
                   f"the box {packing.box} at {float(pixels_per_unit):g} px per unit needs {want[0]} x {want[1]} pixels")
    if not np.all(np.isfinite(img)):
        raise fail("image", "array with NaN or inf", "pixel values must be finite")
    return np.ascontiguousarray(img)


@dataclass(frozen=True)
class G2Calibration:
    """G² of one disk under rendered diametral loads: ``forces`` (F) and ``g2`` (per-disk G²).

    ``force(g2)`` interpolates the table on its rising part (G² saturates and oscillates past a
    few fringes); ``slope`` is the least-squares G² = slope · F through the origin on that part.
    """

    radius: float
    pixels_per_unit: float
    f_sigma: float
    psf_sigma: float
    forces: np.ndarray
    g2: np.ndarray

    @property
    def rising(self) -> int:
        """Number of leading table rows on which G² increases with F."""
        d = np.diff(self.g2)
        bad = np.nonzero(d <= 0)[0]
        return int(bad[0] + 1) if bad.size else int(self.g2.size)

    @property
    def slope(self) -> float:
        k = self.rising
        f, g = self.forces[:k], self.g2[:k]
        return float(np.dot(f, g) / np.dot(f, f))

    def force(self, g2) -> np.ndarray:
        """Σ|F|/2 (the diametral load giving the same G²) for per-disk G² values."""
        k = self.rising
        return np.interp(np.asarray(g2, np.float64), self.g2[:k], self.forces[:k])


def calibrate_g2(radius: float, pixels_per_unit: float, f_sigma: float, *, psf_sigma: float = 0.0,
                 max_fringes: float = 3.0, points: int = 40) -> G2Calibration:
    """G² of a disk of ``radius`` under diametral loads from 0 to ``max_fringes`` fringes at its
    centre (Δσ(0) = 8F/(π·2R) = n f_σ), rendered at the given ppu and PSF. On a real setup,
    photograph one disk under known diametral loads and fit f_σ from its fringe count instead
    (docs/photoelastic.md); this table is the model's side of that comparison."""
    radius = check_positive("radius", radius)
    ppu = check_ppu(pixels_per_unit)
    f_sigma = check_positive("f_sigma", f_sigma)
    max_fringes = check_positive("max_fringes", max_fringes)
    if int(points) < 2:
        raise fail("points", points, "need at least 2 loads")
    forces = np.linspace(0.0, max_fringes * f_sigma * np.pi * radius / 4.0, int(points))
    g2 = np.empty_like(forces)
    side = 2.0 * radius + 8.0 / ppu + 8.0 * psf_sigma / ppu
    box = (side, side)
    centre = np.array([side / 2, side / 2])
    n = np.array([0.0, 1.0])
    for k, f in enumerate(forces):
        walls = WallContacts(i=[0, 0], point=[centre + radius * n, centre - radius * n], force=[-f * n, f * n])
        disk = Packing(box=box, positions=[centre], radii=[radius], periodic=False, wall_contacts=walls)
        g2[k] = disk_g2(render(disk, ppu, f_sigma, psf_sigma=psf_sigma), disk, ppu)[0]
    return G2Calibration(radius=radius, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=float(psf_sigma),
                         forces=forces, g2=g2)
