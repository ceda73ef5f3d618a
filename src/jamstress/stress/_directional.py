"""Direction-resolved spectra S_X(|k|, θ) in sectors about the axes (sheared packings: x stretched, y compressed).

Sector a of ``n_sectors`` is centred on θ_a = aπ/n_sectors and spans θ_a ± π/(2 n_sectors), θ = atan2(k_y, k_x)
mod π: sector 0 holds the wavevectors along x (the stretched axis of ``jamstress.shear``), sector n_sectors/2 those
along y (the compressed axis), and the sectors between them the diagonals. Each sample's amplitudes are those of
``pressure_spectrum`` (periodic: the Hardy field's exact Fourier coefficients; walled: the windowed ones on the
analysis region), so S(k, θ) averaged over the sectors is the shell spectrum up to the sector counts.

Errors: with ≥ 2 samples the standard error over samples of the per-sample shell means (``per_sample``); with one
sample the spread of the half-plane modes of the shell (k and −k counted once), times the window's error factor
for a walled frame. ``fit_sector_exponents`` fits S ∝ k^−ν per sector, with the jackknife over samples as its error
from 3 samples on (``fit_eta``'s rule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import fail
from ._densities import CONTACT_WEIGHTS, half_plane, packing_list
from ._fit import Exponent, fit_exponent, jackknife
from ._fourier import _modes
from ._spectra import _default_edges, _kmag, _sample_fields


@dataclass(frozen=True)
class SectorSpectrum:
    """S_X(|k|, θ) per |k| bin and sector (module doc).

    k (B,): geometric bin centres; k_lo, k_hi (B,): edges; theta (A,): sector centres (rad);
    S, stderr (B, A); counts (B, A): modes (±k both counted) over all samples;
    per_sample (n_samples, B, A): each sample's shell means (NaN where a sample has no mode);
    quantity ("pressure" | "torque"), error_kind ("samples" | "modes").
    """

    k: np.ndarray
    k_lo: np.ndarray
    k_hi: np.ndarray
    theta: np.ndarray
    S: np.ndarray
    stderr: np.ndarray
    counts: np.ndarray
    per_sample: np.ndarray
    quantity: str
    error_kind: str

    @property
    def n_samples(self) -> int:
        return int(self.per_sample.shape[0])


@dataclass(frozen=True)
class Isotropy:
    """S_X(|k|, θ) in angular sectors θ = atan2(k_y, k_x) mod π.

    k (B,), theta_edges (n_angles + 1,), S, stderr, counts (B, n_angles);
    anisotropy (B,) = (max − min)/mean over sectors; chi2 (B,) of the sectors against their
    weighted mean, with dof (B,) = sectors with data − 1 (χ²/dof ≈ 1 for an isotropic field).
    """

    k: np.ndarray
    theta_edges: np.ndarray
    S: np.ndarray
    stderr: np.ndarray
    counts: np.ndarray
    anisotropy: np.ndarray
    chi2: np.ndarray
    dof: np.ndarray


def sector_index(kx, ky, n_sectors: int, centred: bool = True) -> np.ndarray:
    """The sector (0 … n_sectors − 1) of each wavevector: sector a centred on θ = aπ/n_sectors (module doc), or
    with ``centred=False`` spanning [aπ/n_sectors, (a + 1)π/n_sectors) (``spectrum_isotropy``'s sectors)."""
    edges = np.linspace(0.0, np.pi, n_sectors + 1)
    shift = 0.5 * edges[1] if centred else 0.0
    theta = np.mod(np.arctan2(ky, kx) + shift, np.pi)
    return np.minimum(np.searchsorted(edges, theta, side="right") - 1, n_sectors - 1)


def combine_sector_samples(per_sample: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, standard error over samples) from per-sample shell means (n_samples, B, A); the error is NaN with
    fewer than 2 samples in a cell. The mean gives every sample the same weight, as ``pressure_spectrum``."""
    per_sample = np.asarray(per_sample, dtype=float)
    n = np.isfinite(per_sample).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        S = np.where(n > 0, np.nansum(per_sample, axis=0) / np.maximum(n, 1), np.nan)
    err = np.full(S.shape, np.nan)
    for cell in zip(*np.nonzero(n >= 2)):  # each cell's own nanstd: the bits of pressure_spectrum's errors
        err[cell] = np.nanstd(per_sample[(slice(None), *cell)], ddof=1) / np.sqrt(n[cell])
    return S, err


def sector_spectrum(packings, quantity: str = "pressure", n_sectors: int = 4, n_bins: int = 12, n_max=64,
                    tol: float = 1e-10, k_range=None, k_edges=None, *, margin=None, window: str = "tukey",
                    taper: float = 0.5) -> SectorSpectrum:
    """S_X(|k|, θ) of one packing or a list (module doc). ``k_edges`` (B + 1,) fixes the bins (records that must
    combine across runs); else ``n_bins`` log bins over ``k_range`` (default: the lowest mode to the largest
    complete shell). Walled frames: ``margin``, ``window``, ``taper`` as ``pressure_spectrum``."""
    if quantity not in CONTACT_WEIGHTS:
        raise fail("quantity", quantity, f"expected one of {tuple(CONTACT_WEIGHTS)}")
    if not (isinstance(n_sectors, (int, np.integer)) and n_sectors >= 1):
        raise fail("n_sectors", n_sectors, "must be a positive integer")
    plist = packing_list(packings)
    nm = _modes(n_max)
    fields = [_sample_fields(p, n_max, (quantity,), tol, None, margin, window, taper) for p in plist]
    if k_edges is None:
        edges = _default_edges([f["size"] for f in fields], [nm] * len(fields), n_bins, k_range)
    else:
        edges = np.asarray(k_edges, dtype=float)
        if edges.ndim != 1 or edges.size < 2 or not np.all(np.diff(edges) > 0) or edges[0] <= 0:
            raise fail("k_edges", list(np.atleast_1d(edges)), "expected increasing positive bin edges")
    return _sectors(fields, quantity, edges, n_sectors, True, nm)


def _sectors(fields: list, quantity: str, edges: np.ndarray, n_sectors: int, centred: bool, nm) -> SectorSpectrum:
    """The sector spectrum of the samples' amplitudes ``fields`` (``_spectra._sample_fields``) on ``edges``."""
    nb, cells = edges.size - 1, (edges.size - 1) * n_sectors
    half = half_plane(*nm)
    per_sample = np.full((len(fields), nb, n_sectors), np.nan)
    counts = np.zeros((nb, n_sectors), np.int64)
    mode_err = np.full((nb, n_sectors), np.nan)
    for s, f in enumerate(fields):
        KX, KY, K = _kmag(f["kx"], f["ky"])
        power = np.abs(f["Y"][quantity]) ** 2
        ok = (K > 0) & (K >= edges[0]) & (K <= edges[-1])
        cell = (np.clip(np.searchsorted(edges, K, side="right") - 1, 0, nb - 1) * n_sectors +
                sector_index(KX, KY, n_sectors, centred))
        cnt = np.bincount(cell[ok], minlength=cells)
        tot = np.bincount(cell[ok], power[ok], minlength=cells)
        counts += cnt.reshape(nb, n_sectors)
        with np.errstate(invalid="ignore", divide="ignore"):
            per_sample[s] = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan).reshape(nb, n_sectors)
        if len(fields) == 1:
            hk = ok & half
            nh = np.bincount(cell[hk], minlength=cells)
            s1 = np.bincount(cell[hk], power[hk], minlength=cells)
            s2 = np.bincount(cell[hk], power[hk] ** 2, minlength=cells)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = s1 / nh
                var = (s2 - nh * mean**2) / (nh - 1)
                mode_err = np.where(nh >= 2, np.sqrt(np.maximum(var, 0) / nh), np.nan).reshape(nb, n_sectors)
            mode_err = mode_err * f["factor"]
    S, err = combine_sector_samples(per_sample)
    if len(fields) == 1:
        err, kind = mode_err, "modes"
    else:
        kind = "samples"
    return SectorSpectrum(k=np.sqrt(edges[:-1] * edges[1:]), k_lo=edges[:-1], k_hi=edges[1:],
                          theta=np.arange(n_sectors) * np.pi / n_sectors + (0.0 if centred else 0.5 * np.pi / n_sectors),
                          S=S, stderr=err, counts=counts, per_sample=per_sample, quantity=quantity, error_kind=kind)


def spectrum_isotropy(packings, n_bins: int = 8, n_angles: int = 8, n_max=64, tol: float = 1e-10,
                      k_range=None, quantity: str = "pressure", *, margin=None, window: str = "tukey",
                      taper: float = 0.5) -> Isotropy:
    """S_X(|k|, θ) in ``n_angles`` sectors of θ ∈ [0, π), with a χ² test of isotropy per |k| bin.

    Walled frames: windowed amplitudes on the region grid (as ``pressure_spectrum``); the sector
    errors of a single sample then carry the window's error factor."""
    if quantity not in CONTACT_WEIGHTS:
        raise fail("quantity", quantity, f"expected one of {tuple(CONTACT_WEIGHTS)}")
    if not (isinstance(n_angles, (int, np.integer)) and n_angles >= 2):
        raise fail("n_angles", n_angles, "must be an integer >= 2")
    plist = packing_list(packings)
    nm = _modes(n_max)
    fields = [_sample_fields(p, n_max, (quantity,), tol, None, margin, window, taper) for p in plist]
    edges = _default_edges([f["size"] for f in fields], [nm] * len(fields), n_bins, k_range)
    sec = _sectors(fields, quantity, edges, int(n_angles), False, nm)
    S, E, C = sec.S, sec.stderr, sec.counts
    with np.errstate(invalid="ignore", divide="ignore"):
        good = np.isfinite(S) & np.isfinite(E) & (E > 0)
        wgt = np.where(good, 1.0 / np.where(good, E, 1.0) ** 2, 0.0)
        mean = np.sum(wgt * np.where(good, S, 0), axis=1) / np.sum(wgt, axis=1)
        chi2 = np.sum(np.where(good, ((S - mean[:, None]) / np.where(good, E, 1.0)) ** 2, 0.0), axis=1)
        dof = np.sum(good, axis=1) - 1
        aniso = (np.nanmax(S, axis=1) - np.nanmin(S, axis=1)) / np.nanmean(S, axis=1)
    keep = C.sum(axis=1) > 0
    return Isotropy(k=sec.k[keep], theta_edges=np.linspace(0.0, np.pi, n_angles + 1), S=S[keep], stderr=E[keep],
                    counts=C[keep], anisotropy=aniso[keep], chi2=chi2[keep], dof=dof[keep])


def _weights_or_none(err: np.ndarray, S: np.ndarray):
    """The errors to weight a fit with (a NaN error drops its point), or None (an unweighted fit) where some error
    vanishes to rounding, as for samples that are mirror images of each other along this sector's axis."""
    finite = np.isfinite(err)
    if not finite.any() or np.any(err[finite] <= 1e-9 * np.abs(S[finite])):
        return None
    return err


def fit_sector_exponents(sectors: SectorSpectrum, k_range, name: str = "nu") -> tuple[Exponent, ...]:
    """ν_a from S(k, θ_a) ∝ k^−ν_a over ``k_range``, one per sector. With ≥ 3 samples the error is the jackknife
    over samples (the same weighted fit of each leave-one-out ensemble), else the fit's error. A hyperuniform
    sector (S → 0 as k → 0) has ν < 0."""
    out = []
    for a in range(sectors.theta.size):
        err = _weights_or_none(sectors.stderr[:, a], sectors.S[:, a])
        f = fit_exponent(sectors.k, sectors.S[:, a], err, k_range)
        if sectors.n_samples < 3:
            out.append(Exponent(name, -f.slope, f.slope_err, f))
            continue
        keep = np.ones(sectors.n_samples, bool)
        slopes = []
        for s in range(sectors.n_samples):
            keep[s] = False
            S_loo, _ = combine_sector_samples(sectors.per_sample[keep, :, a])
            keep[s] = True
            slopes.append(fit_exponent(sectors.k, S_loo, err, k_range).slope)
        slopes = np.asarray(slopes)
        out.append(Exponent(name, -f.slope, jackknife(slopes), f, "jackknife", tuple(float(-v) for v in slopes)))
    return tuple(out)
