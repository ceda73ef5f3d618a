"""Spectra S_X(k) = A⟨|X_k|²⟩ of the pressure and torque density (DESIGN.md §2.7), their
cross-correlation (by direction, and the isotropy test: ``_directional``).

Shell averages: modes k ≠ 0 are binned by |k| in logarithmic bins; S in a bin is the mean over
the bin's modes of each sample, then the mean over samples (equal weight per sample).

Standard errors (``error_kind``):
- "samples" (≥ 2 samples with modes in the bin): std over the per-sample shell means (ddof = 1)
  divided by √(number of samples);
- "modes" (a single sample): std over the bin's independent modes divided by √(their number),
  where k and −k count once (|X_k| = |X_−k| for a real field), so the error treats the
  half-plane modes as independent draws. NaN where the bin has a single independent mode.
Counts are the number of modes (k and −k both counted) summed over samples.

Walled frames (``Packing(periodic=False)``): the spectra are computed on the analysis region
(frame minus ``margin``) with a window, on the region's own k grid; see ``_walled`` for the
estimator, its normalisation (white noise unchanged) and the error factor of single samples.
``margin``, ``window`` and ``taper`` are ignored for periodic packings.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import fail
from ._densities import density_fields, half_plane, packing_list
from ._fourier import _modes
from ._geometry import _geometry
from ._walled import analysis_region, windowed_fields


@dataclass(frozen=True)
class Spectrum:
    """Shell-averaged spectrum. Arrays have one entry per non-empty bin.

    k        : mean |k| of the modes in the bin (over all samples)
    k_lo, k_hi : bin edges;  S : the spectrum;  stderr : its standard error (see module doc)
    counts   : modes in the bin (±k both counted), summed over samples
    n_samples, error_kind ("samples" | "modes"), quantity ("pressure" | "torque" | "cross")
    kx, ky, map : the 2D map A⟨X_k X'_k*⟩ (real part) on the grid when ``maps=True`` (all
                  samples must share the box), else None
    frame    : "periodic" or "walled";  window : the window of walled samples (None if periodic)
    region   : (x0, y0, x1, y1) analysis region of the first walled sample, else None
    """

    k: np.ndarray
    k_lo: np.ndarray
    k_hi: np.ndarray
    S: np.ndarray
    stderr: np.ndarray
    counts: np.ndarray
    n_samples: int
    error_kind: str
    quantity: str
    kx: np.ndarray | None = None
    ky: np.ndarray | None = None
    map: np.ndarray | None = None
    frame: str = "periodic"
    window: str | None = None
    region: tuple | None = None


@dataclass(frozen=True)
class CrossSpectrum:
    """P–τ cross-correlation C(k) = A⟨Re P_k T_k*⟩ with S_P, S_τ on the same bins and the
    correlation coefficient rho = C / √(S_P S_τ) (≈ 0 by isotropy and mirror symmetry)."""

    cross: Spectrum
    pressure: Spectrum
    torque: Spectrum

    @property
    def rho(self) -> np.ndarray:
        return self.cross.S / np.sqrt(self.pressure.S * self.torque.S)


def _sample_fields(p, n_max, quantities, tol, phi_hat, margin, window, taper) -> dict:
    """Normalised amplitudes Y_q (S = |Y|², cross = Re Y_P Y_τ*) of one sample, periodic or walled.

    Returns dict(kx, ky, Y, size (the box or the analysis region), factor (single-sample error
    factor), walled (bool), info (window info or None))."""
    g = _geometry(p)
    if g.periodic:
        kx, ky, X, g = density_fields(g, n_max, quantities, tol, phi_hat)
        rt = np.sqrt(g.area)
        return {"kx": kx, "ky": ky, "Y": {q: rt * v for q, v in X.items()}, "size": g.box, "factor": 1.0,
                "walled": False, "info": None}
    region = analysis_region(p, margin)
    kx, ky, Y, info = windowed_fields(g, quantities, region, n_max, tol, window, taper, phi_hat)
    return {"kx": kx, "ky": ky, "Y": Y, "size": region.size, "factor": info["error_factor"], "walled": True,
            "info": info}


def _kmag(kx, ky):
    KX, KY = np.meshgrid(kx, ky)
    return KX, KY, np.hypot(KX, KY)


def _default_edges(boxes, n_max_list, n_bins, k_range):
    if k_range is None:
        k_lo = min(2 * np.pi / max(b) for b in boxes)
        # complete shells only: |k| up to the largest circle inside every sample's grid
        k_hi = min(2 * np.pi * min(n / L for n, L in zip(nm, b)) for nm, b in zip(n_max_list, boxes))
    else:
        k_lo, k_hi = (float(v) for v in k_range)
        if not (0 < k_lo < k_hi):
            raise fail("k_range", k_range, "expected 0 < k_min < k_max")
    if not (isinstance(n_bins, (int, np.integer)) and n_bins >= 1):
        raise fail("n_bins", n_bins, "must be a positive integer")
    return np.geomspace(k_lo * (1 - 1e-9), k_hi * (1 + 1e-9), int(n_bins) + 1)


def _binned(samples, edges, quantity, want_map):
    """samples: list of (KX, KY, |k|, values (Ny,Nx) real, half-plane mask). Returns Spectrum."""
    nb = edges.size - 1
    per_mean = np.full((len(samples), nb), np.nan)
    ksum = np.zeros(nb)
    counts = np.zeros(nb, np.int64)
    mode_err = np.full(nb, np.nan)
    for s, (KX, KY, K, val, half) in enumerate(samples):
        ok = (K > 0) & (K >= edges[0]) & (K <= edges[-1])
        b = np.clip(np.searchsorted(edges, K[ok], side="right") - 1, 0, nb - 1)
        cnt = np.bincount(b, minlength=nb)
        tot = np.bincount(b, val[ok], minlength=nb)
        ksum += np.bincount(b, K[ok], minlength=nb)
        counts += cnt
        with np.errstate(invalid="ignore", divide="ignore"):
            per_mean[s] = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)
        if len(samples) == 1:
            hk = ok & half
            bh = np.clip(np.searchsorted(edges, K[hk], side="right") - 1, 0, nb - 1)
            nh = np.bincount(bh, minlength=nb)
            s1 = np.bincount(bh, val[hk], minlength=nb)
            s2 = np.bincount(bh, val[hk] ** 2, minlength=nb)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = s1 / nh
                var = (s2 - nh * mean**2) / (nh - 1)
                mode_err = np.where(nh >= 2, np.sqrt(np.maximum(var, 0) / nh), np.nan)
    keep = counts > 0
    nvalid = np.sum(np.isfinite(per_mean), axis=0)
    fin = np.isfinite(per_mean)
    S = np.where(nvalid > 0, np.sum(np.where(fin, per_mean, 0.0), axis=0) / np.maximum(nvalid, 1), np.nan)
    if len(samples) >= 2:
        with np.errstate(invalid="ignore", divide="ignore"):
            sd = np.array([np.nanstd(per_mean[:, b], ddof=1) if nvalid[b] >= 2 else np.nan for b in range(nb)])
            err = sd / np.sqrt(np.maximum(nvalid, 1))
        kind = "samples"
    else:
        err = mode_err
        kind = "modes"
    kmap = None
    kx = ky = None
    if want_map:
        shapes = {v[3].shape for v in samples}
        if len(shapes) != 1 or any(not np.allclose(samples[0][0], v[0]) or not np.allclose(samples[0][1], v[1]) for v in samples):
            raise fail("maps", True, "the 2D map needs every sample on the same k grid (same box and n_max)")
        kmap = np.mean([v[3] for v in samples], axis=0)
        kx, ky = samples[0][0][0], samples[0][1][:, 0]
    return Spectrum(k=(ksum / np.maximum(counts, 1))[keep], k_lo=edges[:-1][keep], k_hi=edges[1:][keep], S=S[keep],
                    stderr=err[keep], counts=counts[keep], n_samples=len(samples), error_kind=kind, quantity=quantity,
                    kx=kx, ky=ky, map=kmap)


def _spectra(packings, quantities, n_bins, n_max, tol, k_range, phi_hat, maps, margin=None, window="tukey",
             taper=0.5):
    plist = packing_list(packings)
    need = tuple(q for q in ("pressure", "torque") if q in quantities or "cross" in quantities)
    fields = [_sample_fields(p, n_max, need, tol, phi_hat, margin, window, taper) for p in plist]
    nm = _modes(n_max)
    edges = _default_edges([f["size"] for f in fields], [nm] * len(fields), n_bins, k_range)
    half = half_plane(*nm)
    walled = [f for f in fields if f["walled"]]
    frame = "walled" if walled and len(walled) == len(fields) else ("mixed" if walled else "periodic")
    extra = {"frame": frame, "window": walled[0]["info"]["window"] if walled else None,
             "region": walled[0]["info"]["region"] if walled else None}
    out = {}
    for q in quantities:
        samples = []
        for f in fields:
            KX, KY, K = _kmag(f["kx"], f["ky"])
            Y = f["Y"]
            if q == "cross":
                val = np.real(Y["pressure"] * np.conj(Y["torque"]))
            else:
                val = np.abs(Y[q]) ** 2
            samples.append((KX, KY, K, val, half))
        sp = _binned(samples, edges, q, maps)
        if len(fields) == 1 and fields[0]["factor"] != 1.0:
            sp = dataclasses.replace(sp, stderr=sp.stderr * fields[0]["factor"])
        out[q] = dataclasses.replace(sp, **extra)
    return out


def pressure_spectrum(packings, n_bins: int = 24, n_max=64, tol: float = 1e-10, k_range=None,
                      phi_hat=None, maps: bool = False, *, margin=None, window: str = "tukey",
                      taper: float = 0.5) -> Spectrum:
    """S_P(k) = A⟨|P_k|²⟩ over log shells of |k| (k ≠ 0) and samples (see module doc for errors).

    ``packings``: one packing or a sequence; ``k_range``: (k_min, k_max), default from the
    smallest non-zero |k| to the largest complete shell 2π n_max / L.
    Walled packings: ``margin`` (default 2 largest diameters), ``window`` ("tukey" | "hann" |
    "none") and ``taper`` (Tukey taper fraction) define the windowed estimator on the analysis
    region's own grid k = 2π n / (region size) (module ``_walled``).
    """
    return _spectra(packings, ("pressure",), n_bins, n_max, tol, k_range, phi_hat, maps, margin, window,
                    taper)["pressure"]


def torque_spectrum(packings, n_bins: int = 24, n_max=64, tol: float = 1e-10, k_range=None,
                    phi_hat=None, maps: bool = False, *, margin=None, window: str = "tukey",
                    taper: float = 0.5) -> Spectrum:
    """S_τ(k) = A⟨|T_k|²⟩, T_k = ½(σ̂_xy − σ̂_yx); as ``pressure_spectrum`` (walled frames too)."""
    return _spectra(packings, ("torque",), n_bins, n_max, tol, k_range, phi_hat, maps, margin, window,
                    taper)["torque"]


def cross_spectrum(packings, n_bins: int = 24, n_max=64, tol: float = 1e-10, k_range=None,
                   phi_hat=None, maps: bool = False, *, margin=None, window: str = "tukey",
                   taper: float = 0.5) -> CrossSpectrum:
    """C_Pτ(k) = A⟨Re P_k T_k*⟩ with S_P and S_τ on the same bins, one transform per packing
    (walled frames: the windowed amplitudes of ``pressure_spectrum``)."""
    o = _spectra(packings, ("pressure", "torque", "cross"), n_bins, n_max, tol, k_range, phi_hat, maps, margin,
                 window, taper)
    return CrossSpectrum(cross=o["cross"], pressure=o["pressure"], torque=o["torque"])
