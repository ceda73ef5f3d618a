"""Disks and contacts of a real photograph (scikit-image's circular Hough transform; PeGS' recipe).

1. Disks: Canny edges of the "normal" (unpolarised) image, ``skimage.transform.hough_circle``
   over the radius range in pixels, ``hough_circle_peaks`` with a minimum centre distance of the
   smallest radius; a peak whose accumulator is under ``min_score`` (the fraction of its rim
   found as edge) is not a disk. Two circles that overlap by more than 20 % of the smaller radius
   keep the stronger one; the other is reported as ``duplicates``.
2. Length unit: the small-disk diameter (as ``jamstress import pegs``): twice the median radius
   of the disks below the midpoint of the radius range found, so ppu = that diameter in pixels.
3. Contacts: pairs whose detected rims are within ``gap`` x their mean radius (Hough radii of
   blurred edges come out a few pixels small), kept when the mean G² of the fringe
   image in a small circle (radius ``probe`` x R) just inside each rim point, on both sides,
   exceeds ``contact_g2`` (default: 2 x the median over the interior pixels of all disks of the
   G² of the fringe image, a noise floor of the unloaded interior). Walls, as in PeGS: a disk whose
   rim is within ``gap`` x R of a frame edge gets a wall contact at its rim point facing that edge
   when the same G² test passes on its side.
4. Reported, not dropped: ``missed`` lists bright regions of the normal image (Otsu threshold) of
   at least half the smallest disk's area that no detected disk covers; ``doubtful`` lists disks
   whose interior is less than half bright in the normal image; ``clipped`` those reaching past the image.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import fail
from ..packing import Contacts, Packing, WallContacts
from .gsquared import gradient_squared


@dataclass
class Detection:
    """Detected disks (pixels, rows along +y) and the walled packing built from them."""

    centres_px: np.ndarray      # (N, 2) x, y in pixels
    radii_px: np.ndarray        # (N,)
    scores: np.ndarray          # (N,) Hough accumulator (fraction of rim on edges)
    packing: Packing            # walled, length unit = small-disk diameter
    pixels_per_unit: float
    missed: list = field(default_factory=list)      # (x, y, area) px of uncovered bright regions
    doubtful: list = field(default_factory=list)    # disk indices with a mostly dark interior
    duplicates: list = field(default_factory=list)  # (x, y, r) px of dropped overlapping circles
    clipped: list = field(default_factory=list)     # disk indices reaching past the image
    rejected_contacts: int = 0                       # geometric contacts failing the G² test

    def summary(self) -> str:
        return (f"{len(self.radii_px)} disks, {len(self.packing.contacts)} contacts, "
                f"{len(self.packing.wall_contacts)} wall contacts, {self.rejected_contacts} touching pairs without "
                f"load, {len(self.missed)} possibly missed, {len(self.doubtful)} doubtful, "
                f"{len(self.duplicates)} duplicates dropped, {len(self.clipped)} clipped")


def detect_disks(normal, radii_px, *, min_score: float = 0.35, sigma: float = 2.0, max_disks: int = 100000):
    """(centres (N, 2) px, radii (N,) px, scores (N,), duplicates) of circles in the normal image."""
    from skimage.feature import canny
    from skimage.transform import hough_circle, hough_circle_peaks

    img = np.asarray(normal, np.float64)
    if img.ndim != 2:
        raise fail("normal", f"array of shape {img.shape}", "expected a 2D grey image")
    try:
        rmin, rmax = (float(v) for v in radii_px)
    except (TypeError, ValueError):
        raise fail("radii_px", radii_px, "expected (min, max) disk radius in pixels") from None
    if not (0 < rmin <= rmax):
        raise fail("radii_px", radii_px, "expected 0 < min <= max")
    edges = canny(img, sigma=sigma)
    radii = np.arange(int(np.floor(rmin)), int(np.ceil(rmax)) + 1)
    acc = hough_circle(edges, radii, normalize=True)
    _, cx, cy, r = hough_circle_peaks(acc, radii, min_xdistance=int(rmin), min_ydistance=int(rmin),
                                      threshold=min_score, total_num_peaks=max_disks)
    score = acc[np.searchsorted(radii, r), cy, cx]
    order = np.argsort(-score, kind="stable")
    keep, dupes = [], []
    for k in order:
        ok = True
        for q in keep:
            d = np.hypot(cx[k] - cx[q], cy[k] - cy[q])
            if r[k] + r[q] - d > 0.2 * min(r[k], r[q]):
                ok = False
                break
        (keep if ok else dupes).append(k)
    keep = np.array(sorted(keep), np.int64)
    # image columns/rows are pixel indices: centres at +0.5 in the model's coordinates
    centres = np.stack([cx[keep] + 0.5, cy[keep] + 0.5], axis=1).astype(np.float64)
    return centres, r[keep].astype(np.float64), score[keep], [(float(cx[k] + 0.5), float(cy[k] + 0.5), float(r[k]))
                                                            for k in dupes]


def _probe_g2(g2, centre, radius, direction, probe):
    """Mean G² in a circle of radius probe·R centred (1 − 1.5 probe)·R from the centre along ``direction``."""
    nrow, ncol = g2.shape
    rad = probe * radius
    px = centre + (1.0 - 1.5 * probe) * radius * direction
    r0, r1 = int(max(0, np.floor(px[1] - rad))), int(min(nrow - 1, np.ceil(px[1] + rad)))
    c0, c1 = int(max(0, np.floor(px[0] - rad))), int(min(ncol - 1, np.ceil(px[0] + rad)))
    rows, cols = np.mgrid[r0:r1 + 1, c0:c1 + 1]
    inside = (cols + 0.5 - px[0]) ** 2 + (rows + 0.5 - px[1]) ** 2 <= rad * rad
    return float(g2[rows[inside], cols[inside]].mean()) if inside.any() else 0.0


def detect_packing(normal, fringes, *, radii_px=None, gap: float = 0.15, probe: float = 0.2,
                   contact_g2: float | None = None, min_score: float = 0.3) -> Detection:
    """Disks from ``normal``, contacts from geometry + G² of ``fringes`` (module docstring).

    Both images: (rows, columns) with rows along +y (``read_image``). radii_px : (min, max) disk
    radius in pixels (default: 1 % to 10 % of the shorter image side). The image edges are the
    frame's walls: crop both images to the frame first. Returns a ``Detection`` whose walled packing
    has the image as its box, lengths in small-disk diameters."""
    from skimage.filters import threshold_otsu

    normal = np.asarray(normal, np.float64)
    fringes = np.asarray(fringes, np.float64)
    if normal.shape != fringes.shape:
        raise fail("fringes", f"image of shape {fringes.shape}", f"the normal image is {normal.shape}")
    if radii_px is None:
        side = min(normal.shape)
        radii_px = (0.01 * side, 0.1 * side)
    centres, radii, scores, dupes = detect_disks(normal, radii_px, min_score=min_score)
    if radii.size == 0:
        raise fail("radii_px", tuple(radii_px), "no disks found in the normal image in this radius range")
    nrow, ncol = normal.shape
    x0, y0, x1, y1 = 0.0, 0.0, float(ncol), float(nrow)
    mid = 0.5 * (radii.min() + radii.max())
    small = radii[radii <= mid] if radii.max() > 1.2 * radii.min() else radii
    ppu = 2.0 * float(np.median(small))
    # reported, not dropped
    clipped = [int(k) for k in np.nonzero((centres[:, 0] - radii < x0) | (centres[:, 0] + radii > x1)
                                          | (centres[:, 1] - radii < y0) | (centres[:, 1] + radii > y1))[0]]
    bright = normal > threshold_otsu(normal)
    rows, cols = np.indices(normal.shape)
    covered = np.zeros(normal.shape, bool)
    doubtful = []
    for k in range(radii.size):
        r0, r1 = max(0, int(centres[k, 1] - radii[k])), min(nrow, int(centres[k, 1] + radii[k]) + 1)
        c0, c1 = max(0, int(centres[k, 0] - radii[k])), min(ncol, int(centres[k, 0] + radii[k]) + 1)
        sub = (cols[r0:r1, c0:c1] + 0.5 - centres[k, 0]) ** 2 + (rows[r0:r1, c0:c1] + 0.5 - centres[k, 1]) ** 2 \
            <= (radii[k] + 2) ** 2
        covered[r0:r1, c0:c1] |= sub
        if bright[r0:r1, c0:c1][sub].mean() < 0.5:
            doubtful.append(k)
    from scipy import ndimage

    labels, count = ndimage.label(bright & ~covered)
    missed = []
    if count:
        areas = ndimage.sum_labels(np.ones_like(labels), labels, index=np.arange(1, count + 1))
        com = ndimage.center_of_mass(np.ones_like(labels), labels, index=np.arange(1, count + 1))
        for a, (cy, cx) in zip(areas, com):
            if a >= 0.5 * np.pi * radii.min() ** 2:
                missed.append((float(cx + 0.5), float(cy + 0.5), float(a)))
    # contacts: geometry + G² on both sides
    g2 = gradient_squared(fringes)
    interior = np.zeros(normal.shape, bool)
    for k in range(radii.size):
        r0, r1 = max(0, int(centres[k, 1] - radii[k])), min(nrow, int(centres[k, 1] + radii[k]) + 1)
        c0, c1 = max(0, int(centres[k, 0] - radii[k])), min(ncol, int(centres[k, 0] + radii[k]) + 1)
        interior[r0:r1, c0:c1] |= ((cols[r0:r1, c0:c1] + 0.5 - centres[k, 0]) ** 2
                                   + (rows[r0:r1, c0:c1] + 0.5 - centres[k, 1]) ** 2 <= (0.8 * radii[k]) ** 2)
    threshold = 2.0 * float(np.median(g2[interior])) if contact_g2 is None else float(contact_g2)
    ci, cj, rejected = [], [], 0
    for a in range(radii.size):
        d = centres - centres[a]
        dist = np.hypot(d[:, 0], d[:, 1])
        for b in np.nonzero((dist - radii - radii[a] < gap * 0.5 * (radii + radii[a])) & (np.arange(radii.size) > a))[0]:
            n = d[b] / dist[b]
            if (_probe_g2(g2, centres[a], radii[a], n, probe) > threshold
                    and _probe_g2(g2, centres[b], radii[b], -n, probe) > threshold):
                ci.append(a)
                cj.append(b)
            else:
                rejected += 1
    wi, wp = [], []
    for k in range(radii.size):
        for gap_k, n in ((centres[k, 0] - radii[k] - x0, (-1.0, 0.0)), (x1 - centres[k, 0] - radii[k], (1.0, 0.0)),
                       (centres[k, 1] - radii[k] - y0, (0.0, -1.0)), (y1 - centres[k, 1] - radii[k], (0.0, 1.0))):
            n = np.array(n)
            if gap_k < gap * radii[k] and _probe_g2(g2, centres[k], radii[k], n, probe) > threshold:
                wi.append(k)
                wp.append(centres[k] + radii[k] * n)
    origin = np.array([x0, y0])
    box = ((x1 - x0) / ppu, (y1 - y0) / ppu)
    pos = (centres - origin) / ppu
    walls = WallContacts(i=np.array(wi, np.int64), point=(np.array(wp).reshape(-1, 2) - origin) / ppu,
                         force=np.zeros((len(wi), 2)))
    packing = Packing(box=box, positions=np.clip(pos, 0.0, box), radii=radii / ppu, periodic=False,
                      contacts=Contacts(i=np.array(ci, np.int64), j=np.array(cj, np.int64)), wall_contacts=walls,
                      metadata={"source": "photoelastic detection", "length_unit": "small diameter",
                                "pixels_per_unit": ppu, "contact_g2": threshold})
    return Detection(centres_px=centres, radii_px=radii, scores=scores, packing=packing, pixels_per_unit=ppu,
                     missed=missed, doubtful=doubtful, duplicates=dupes, clipped=clipped, rejected_contacts=rejected)
