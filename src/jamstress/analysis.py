"""``jamstress analyze`` and ``jamstress plot``: ensemble stress analysis to one HDF5 file, and figures.

``analyze(inputs, output, ...)`` loads packings (``Packing.load``), all periodic or all walled,
and computes, averaged over the ensemble (DESIGN.md §2.5–2.8):

- S_P(k), S_τ(k) (log shells; walled frames: windowed on the analysis region, see
  ``jamstress.stress._walled``), V_P(R) ("fourier" for periodic, "circles" for walled frames),
  V_τ(R) (same method), the box pressure and packing fraction of each input;
- ν from S_P ∝ k^−ν over ``nu_range`` and η from V_P ∝ R^−η over ``eta_range``, and ν + η.
  Defaults (reduced units, d̄ the mean particle diameter, L the shorter box or region side):
  ``nu_range = (0, 2π/(4 d̄))``, i.e. every wavelength longer than four diameters;
  ``eta_range = (2 d̄, L/4)``: circles of at least two diameters and R ≪ L.
  A fit with too few points is stored as NaN with the reason in attribute ``note``;
- by direction: S_P(k, θ), S_τ(k, θ) in 4 sectors centred on the axes and the diagonals
  (``stress.sector_spectrum``, at most 8 log bins) with ν per sector over ``nu_range``, and the growth
  exponents a of the window sums, (πR²)² V_X(R) ∝ R^a over ``eta_range`` (the window-torque law:
  a_τ = d − 1 = 1);
- theory checks: per packing, the mechanical-balance residual max|k_β σ̂_αβ| relative to
  max|k|·max|σ̂| and the largest net force (periodic; walled: net force of the particles inside
  the region, wall contacts included), the decomposition residual σ̂ − (2T k̂⊗t̂ − 2P t̂⊗t̂), and
  for the ensemble the P–τ correlation coefficient per k bin and the χ²/dof of S_P's isotropy.

Defaults: ``radii`` = 8 values geometrically spaced from one mean diameter to the largest
usable radius (periodic: L/4; walled: a quarter of the region's shorter side), ``n_max`` = 64,
``n_bins`` = 16, ``tol`` = 1e-10 (NUFFT tolerance), ``check_n_max`` = 16 (grid of the theory
checks), ``n_circles`` = 2000, ``margin`` = 2 largest diameters (walled).

The output (attrs ``kind = "analysis"``) holds groups ``pressure_spectrum``, ``torque_spectrum``
(datasets k, k_lo, k_hi, S, stderr, counts), ``pressure_variance``, ``torque_variance`` (R, V,
stderr, truncation), ``exponents`` (attrs nu, nu_err, eta, eta_err, nu_plus_eta, ranges, the
error kinds: η's error is the jackknife over samples when there are ≥ 3, see ``stress.fit_eta``),
``pressure_sectors``, ``torque_sectors`` (datasets k, k_lo, k_hi, theta, S, stderr, counts; attrs nu, nu_err per
sector, nu_error_kind, note), ``exponents`` also ``pressure_sum_growth``, ``torque_sum_growth`` (+ ``_err``,
``_error_kind``), ``checks`` (per-input datasets and a JSON ``summary`` attribute), ``inputs`` (box_pressure,
packing_fraction, n_contacts, n_particles per input), and attributes ``inputs`` (JSON list of
absolute paths), ``input_metadata`` (JSON list), ``parameters`` (JSON), ``frame``,
``first_input`` (for the force-chain figure), ``jamstress_version`` and ``git_commit``.

``plot(analysis_path, outdir, packings=None)`` writes PNG and PDF of S_P (k⁻¹ guide), S_τ, V_P
(R⁻¹ and R⁻² guides), the torque's window sums (R¹ guide), S_P by sector and the force chains of ``packings`` (a path or Packing; default the
analysis' first input, re-loaded from the stored path). Returns the written paths.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from .errors import JamstressError, fail
from .provenance import git_commit

DEFAULTS = {"n_max": 64, "n_bins": 16, "tol": 1e-10, "check_n_max": 16, "n_circles": 2000, "n_radii": 8,
            "window": "tukey", "taper": 0.5, "seed": 0}
SPECTRUM_FIELDS = ("k", "k_lo", "k_hi", "S", "stderr", "counts")
VARIANCE_FIELDS = ("R", "V", "stderr", "truncation")
SECTOR_FIELDS = ("k", "k_lo", "k_hi", "theta", "S", "stderr", "counts")
N_SECTORS = 4  # sectors centred on the axes and the diagonals (stress.sector_spectrum): x, π/4, y, 3π/4


def _load(paths):
    from .packing import Packing

    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise fail("inputs", "[]", "an empty ensemble; give at least one packing file")
    packings = []
    for p in paths:
        try:
            pk = Packing.load(p)
        except JamstressError as exc:  # some field errors of the file do not name it
            raise _prefix(p, exc) from None
        if len(pk.contacts) == 0:
            raise JamstressError(f"{p}: /packing/contacts is empty; the stress of a packing without contacts is zero")
        f = pk.contacts.force
        if not np.any(f):
            raise JamstressError(f"{p}: /packing/contacts/force is all zero; the stress analysis needs contact forces")
        packings.append(pk)
    periodic = {pk.periodic for pk in packings}
    if len(periodic) > 1:
        first = next(p for p, pk in zip(paths, packings) if pk.periodic != packings[0].periodic)
        raise JamstressError(f"{first}: /packing periodic = {not packings[0].periodic} differs from {paths[0]}; "
                             "analyse periodic and walled packings separately")
    return paths, packings


def _prefix(path, exc):
    msg = str(exc)
    if msg.startswith(str(path)):
        return JamstressError(msg)
    if msg.startswith("contacts.") or msg.startswith("wall_contacts.") or msg.startswith("positions"):
        msg = "/packing/" + msg  # a field of the file
    return JamstressError(f"{path}: {msg}")


def _default_radii(packings, regions, n):
    d = 2.0 * float(np.mean(np.concatenate([p.radii for p in packings])))
    if regions:
        rmax = 0.25 * min(min(r.size) for r in regions)
    else:
        rmax = 0.25 * min(min(p.box) for p in packings)
    if rmax <= d:
        raise fail("radii", None, f"the box is too small for a default range of radii (largest usable {rmax:.3g} ≤ one diameter {d:.3g})")
    return np.geomspace(d, rmax, n)


def _fit(fn, obj, rng):
    try:
        e = fn(obj, rng)
        return e.value, e.err, e.fit.n_points, e.error_kind, ""
    except JamstressError as exc:
        return math.nan, math.nan, 0, "", str(exc)


def _write_dataclass(group, obj, fields):
    for name in fields:
        group.create_dataset(name, data=np.asarray(getattr(obj, name)))


def analyze(inputs, output, *, n_max: int = DEFAULTS["n_max"], radii=None, n_bins: int = DEFAULTS["n_bins"],
            tol: float = DEFAULTS["tol"], nu_range=None, eta_range=None, margin=None,
            window: str = DEFAULTS["window"], taper: float = DEFAULTS["taper"],
            n_circles: int = DEFAULTS["n_circles"], check_n_max: int = DEFAULTS["check_n_max"],
            seed: int = DEFAULTS["seed"]) -> Path:
    """Analyse an ensemble of packing files into one HDF5 file (see module doc); returns ``output``."""
    from . import stress as st
    from ._version import __version__
    from .h5 import atomic_h5

    paths, packings = _load(inputs)
    output = Path(output)
    walled = not packings[0].periodic
    frame = "walled" if walled else "periodic"
    regions = []
    if walled:
        for p, pk in zip(paths, packings):
            try:
                regions.append(st.analysis_region(pk, margin))
            except JamstressError as exc:
                raise _prefix(p, exc) from None
    R = _default_radii(packings, regions, DEFAULTS["n_radii"]) if radii is None else np.asarray(radii, dtype=float)
    dbar = 2.0 * float(np.mean(np.concatenate([p.radii for p in packings])))
    side = min(min(r.size) for r in regions) if walled else min(min(p.box) for p in packings)
    nu_range = (0.0, 2 * np.pi / (4 * dbar)) if nu_range is None else tuple(float(v) for v in nu_range)
    eta_range = (2 * dbar, side / 4) if eta_range is None else tuple(float(v) for v in eta_range)
    kw = {"margin": margin, "window": window, "taper": taper}
    method = "circles" if walled else "fourier"

    # per-input basics and checks (errors name the file)
    per = {"box_pressure": [], "packing_fraction": [], "n_contacts": [], "n_particles": [], "balance": [],
           "balance_identity_error": [], "max_net_force": [], "decomposition_residual": []}
    for idx, (p, pk) in enumerate(zip(paths, packings)):
        try:
            per["box_pressure"].append(st.pressure(pk))
            per["packing_fraction"].append(pk.packing_fraction)
            per["n_contacts"].append(len(pk.contacts))
            per["n_particles"].append(pk.n)
            if walled:
                b, fmax = _walled_balance(pk, regions[idx])
                per["balance"].append(b)
                per["balance_identity_error"].append(math.nan)
                per["max_net_force"].append(fmax)
                per["decomposition_residual"].append(math.nan)
            else:
                bc = st.balance_residual(pk, check_n_max, tol)
                per["balance"].append(bc.balance)
                per["balance_identity_error"].append(bc.identity_error)
                per["max_net_force"].append(bc.max_net_force)
                per["decomposition_residual"].append(st.decomposition_residual(pk, check_n_max, tol).relative)
        except JamstressError as exc:
            raise _prefix(p, exc) from None

    try:
        cross = st.cross_spectrum(packings, n_bins=n_bins, n_max=n_max, tol=tol, **kw)
        sp, stau = cross.pressure, cross.torque
        iso = st.spectrum_isotropy(packings, n_bins=min(n_bins, 8), n_angles=8, n_max=n_max, tol=tol, **kw)
        vkw = {"n_circles": n_circles, "seed": seed}
        if walled:
            vkw["margin"] = margin
        vp = st.pressure_variance(packings, R, method, **vkw)
        vt = st.torque_variance(packings, R, method, **vkw)
        sectors = {q: st.sector_spectrum(packings, q, n_sectors=N_SECTORS, n_bins=min(n_bins, 8), n_max=n_max, tol=tol,
                                         **kw) for q in ("pressure", "torque")}
    except JamstressError as exc:
        raise JamstressError(f"{paths[0]} (ensemble of {len(paths)}): {exc}") from None
    nu, nu_err, nu_n, nu_err_kind, nu_note = _fit(st.fit_nu, sp, nu_range)
    eta, eta_err, eta_n, eta_err_kind, eta_note = _fit(st.fit_eta, vp, eta_range)
    growth = {q: _fit(st.fit_growth, v.window_sums(), eta_range) for q, v in (("pressure", vp), ("torque", vt))}
    rho = cross.rho
    iso_ok = iso.dof > 0
    summary = {
        "max_balance": float(np.nanmax(per["balance"])), "max_net_force": float(np.nanmax(per["max_net_force"])),
        "max_decomposition_residual": float(np.nanmax(per["decomposition_residual"])) if not walled else math.nan,
        "max_abs_cross_rho": float(np.nanmax(np.abs(rho))) if rho.size else math.nan,
        "mean_abs_cross_rho": float(np.nanmean(np.abs(rho))) if rho.size else math.nan,
        "isotropy_chi2_per_dof": float(np.sum(iso.chi2[iso_ok]) / np.sum(iso.dof[iso_ok])) if iso_ok.any() else math.nan,
        "max_anisotropy": float(np.nanmax(iso.anisotropy)) if iso.anisotropy.size else math.nan,
    }
    params = {"n_max": n_max, "radii": [float(r) for r in R], "n_bins": n_bins, "tol": tol, "nu_range": list(nu_range),
              "eta_range": list(eta_range), "margin": margin, "window": window, "taper": taper,
              "n_circles": n_circles, "check_n_max": check_n_max, "seed": seed, "variance_method": method}
    try:
        with atomic_h5(output) as f:
            f.attrs["kind"] = "analysis"
            f.attrs["frame"] = frame
            f.attrs["inputs"] = json.dumps([str(p.resolve()) for p in paths])
            f.attrs["first_input"] = str(paths[0].resolve())
            f.attrs["input_metadata"] = json.dumps([pk.metadata for pk in packings], default=str)
            f.attrs["parameters"] = json.dumps(params)
            f.attrs["code_version"] = __version__
            f.attrs["git_commit"] = git_commit()
            f.attrs["n_samples"] = len(paths)
            if walled:
                f.attrs["regions"] = json.dumps([r.as_tuple() for r in regions])
            for name, obj in (("pressure_spectrum", sp), ("torque_spectrum", stau), ("cross_spectrum", cross.cross)):
                g = f.create_group(name)
                _write_dataclass(g, obj, SPECTRUM_FIELDS)
                g.attrs["error_kind"] = obj.error_kind
                g.attrs["n_samples"] = obj.n_samples
                g.attrs["frame"] = obj.frame
                g.attrs["window"] = obj.window or "none (periodic)"
            f["cross_spectrum"].create_dataset("rho", data=rho)
            for name, obj in (("pressure_variance", vp), ("torque_variance", vt)):
                g = f.create_group(name)
                _write_dataclass(g, obj, VARIANCE_FIELDS)
                g.attrs["method"] = obj.method
                g.attrs["error_kind"] = obj.error_kind
            for q, sec in sectors.items():
                g = f.create_group(f"{q}_sectors")
                _write_dataclass(g, sec, SECTOR_FIELDS)
                g.attrs["error_kind"] = sec.error_kind
                try:
                    fits = st.fit_sector_exponents(sec, nu_range)
                    g.attrs["nu"], g.attrs["nu_err"] = [e.value for e in fits], [e.err for e in fits]
                    g.attrs["nu_error_kind"], g.attrs["note"] = fits[0].error_kind, ""
                except JamstressError as exc:  # too few bins in nu_range: NaN, the reason in "note"
                    g.attrs["nu"] = g.attrs["nu_err"] = np.full(N_SECTORS, np.nan)
                    g.attrs["nu_error_kind"], g.attrs["note"] = "", str(exc)
            g = f.create_group("exponents")
            for q, (value, err, _, kind, _) in growth.items():
                g.attrs[f"{q}_sum_growth"], g.attrs[f"{q}_sum_growth_err"] = value, err
                g.attrs[f"{q}_sum_growth_error_kind"] = kind
            for k_, v in (("nu", nu), ("nu_err", nu_err), ("eta", eta), ("eta_err", eta_err),
                          ("nu_plus_eta", nu + eta), ("nu_plus_eta_err", math.hypot(nu_err, eta_err)),
                          ("nu_points", nu_n), ("eta_points", eta_n), ("nu_error_kind", nu_err_kind),
                          ("eta_error_kind", eta_err_kind)):
                g.attrs[k_] = v
            g.attrs["nu_range"] = np.asarray(nu_range)
            g.attrs["eta_range"] = np.asarray(eta_range)
            notes = (nu_note and f"nu: {nu_note}", eta_note and f"eta: {eta_note}",
                     *(fit[4] and f"{q}_sum_growth: {fit[4]}" for q, fit in growth.items()))
            g.attrs["note"] = "; ".join(x for x in notes if x)
            g = f.create_group("checks")
            for k_ in ("balance", "balance_identity_error", "max_net_force", "decomposition_residual"):
                g.create_dataset(k_, data=np.asarray(per[k_], dtype=float))
            g.create_dataset("isotropy_k", data=iso.k)
            g.create_dataset("isotropy_chi2", data=iso.chi2)
            g.create_dataset("isotropy_dof", data=iso.dof)
            g.attrs["summary"] = json.dumps(summary)
            g = f.create_group("inputs")
            for k_ in ("box_pressure", "packing_fraction", "n_contacts", "n_particles"):
                g.create_dataset(k_, data=np.asarray(per[k_]))
    except OSError as exc:
        raise JamstressError(f"{output}: cannot write ({exc})") from None
    return output


def _walled_balance(pk, region):
    """(max |F_i| / mean |F_c|, max |F_i|) over particles inside the region, wall contacts included."""
    from . import stress as st

    F = st.net_forces(pk)
    w = pk.wall_contacts
    if len(w):
        for a in range(2):
            F[:, a] += np.bincount(w.i, w.force[:, a], pk.n)
    x = pk.positions
    inside = (x[:, 0] > region.x0) & (x[:, 0] < region.x1) & (x[:, 1] > region.y0) & (x[:, 1] < region.y1)
    if not inside.any():
        return math.nan, math.nan
    fmax = float(np.max(np.hypot(F[inside, 0], F[inside, 1])))
    scale = float(np.mean(np.hypot(pk.contacts.force[:, 0], pk.contacts.force[:, 1])))
    return fmax / scale, fmax


# ---------------------------------------------------------------------------- reading and plotting
def load_analysis(path) -> dict:
    """Read an analysis file into a dict of SimpleNamespace objects (one-line errors naming the field)."""
    from .h5 import open_jamstress

    path = Path(path)
    out = {}
    with open_jamstress(path, "analysis") as f:
        for name, fields in (("pressure_spectrum", SPECTRUM_FIELDS), ("torque_spectrum", SPECTRUM_FIELDS),
                             ("pressure_variance", VARIANCE_FIELDS), ("torque_variance", VARIANCE_FIELDS)):
            if name not in f:
                raise JamstressError(f"{path}: missing group /{name}")
            vals = {}
            for fld in fields:
                if fld not in f[name]:
                    raise JamstressError(f"{path}: missing dataset /{name}/{fld}")
                vals[fld] = f[name][fld][()]
            vals.update({k: (v.decode() if isinstance(v, bytes) else v) for k, v in f[name].attrs.items()})
            out[name] = SimpleNamespace(**vals)
        for name in ("pressure_sectors", "torque_sectors"):  # analyses written before the sectors lack them
            if name in f:
                out[name] = SimpleNamespace(**{fld: f[name][fld][()] for fld in SECTOR_FIELDS},
                                            **{k: v for k, v in f[name].attrs.items()})
        out["exponents"] = dict(f["exponents"].attrs) if "exponents" in f else {}
        out["checks"] = json.loads(f["checks"].attrs.get("summary", "{}")) if "checks" in f else {}
        attrs = dict(f.attrs)
    for key in ("inputs", "parameters", "input_metadata"):
        try:
            attrs[key] = json.loads(attrs.get(key, "null"))
        except (TypeError, json.JSONDecodeError):
            raise JamstressError(f"{path}: attribute '{key}' is not valid JSON") from None
    out["attrs"] = attrs
    return out


def plot(analysis_path, outdir, packings=None, *, formats=("png", "pdf")) -> list:
    """PNG and PDF figures of an analysis file (see module doc); returns the written paths."""
    from . import plotting
    from .packing import Packing

    analysis_path = Path(analysis_path)
    res = load_analysis(analysis_path)
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise JamstressError(f"{outdir}: exists and is not a directory")
    outdir.mkdir(parents=True, exist_ok=True)
    n = res["attrs"].get("n_samples", 1)
    ex = res["exponents"]
    written = []
    ax = plotting.plot_pressure_spectrum(res["pressure_spectrum"])
    ax.set_title(f"pressure spectrum, {n} sample(s); ν = {ex.get('nu', math.nan):.3g} ± {ex.get('nu_err', math.nan):.2g}",
                 fontsize=9)
    written += plotting.save_figure(ax, outdir / "pressure_spectrum", formats)
    ax = plotting.plot_torque_spectrum(res["torque_spectrum"])
    ax.set_title(f"torque-density spectrum, {n} sample(s)", fontsize=9)
    written += plotting.save_figure(ax, outdir / "torque_spectrum", formats)
    ax = plotting.plot_pressure_variance(res["pressure_variance"])
    ax.set_title(f"pressure variance ({res['pressure_variance'].method}); η = {ex.get('eta', math.nan):.3g} ± "
                 f"{ex.get('eta_err', math.nan):.2g}", fontsize=9)
    written += plotting.save_figure(ax, outdir / "pressure_variance", formats)
    tv = res["torque_variance"]
    ax = plotting.plot_window_sums(tv.R, tv.V, tv.stderr)
    ax.set_title(f"torque summed over disk windows; V_τ,sum ∝ R^a, a = {ex.get('torque_sum_growth', math.nan):.3g} ± "
                 f"{ex.get('torque_sum_growth_err', math.nan):.2g}", fontsize=9)
    written += plotting.save_figure(ax, outdir / "torque_window_sums", formats)
    if "pressure_sectors" in res:
        sec = res["pressure_sectors"]
        ax = plotting.plot_sector_spectra(sec.k, sec.S, sec.stderr, sec.theta)
        ax.set_title("pressure spectrum by direction (θ from the x axis)", fontsize=9)
        written += plotting.save_figure(ax, outdir / "pressure_sectors", formats)

    if packings is None:
        first = res["attrs"].get("first_input")
        if not first:
            raise JamstressError(f"{analysis_path}: attribute 'first_input' missing; pass the packing for the force chains")
        if not Path(first).exists():
            raise JamstressError(f"{analysis_path}: first_input = {first!r} no longer exists; pass packings= (a packing file) for the force chains")
        packings = first
    if isinstance(packings, (list, tuple)):
        if not packings:
            raise fail("packings", "[]", "give a packing (or file) for the force chains")
        packings = packings[0]
    pk = Packing.load(packings) if isinstance(packings, (str, Path)) else packings
    region = None
    if not pk.periodic:
        from .stress import analysis_region

        margin = (res["attrs"].get("parameters") or {}).get("margin")
        region = analysis_region(pk, margin).as_tuple()
    ax = plotting.force_chains(pk, region=region)
    written += plotting.save_figure(ax, outdir / "force_chains", formats)
    return written
