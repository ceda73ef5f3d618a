"""Ensemble numbers from the per-sample records alone: S_P and V_P with errors over samples, ν and η with
jackknife errors."""

from __future__ import annotations

import math

import numpy as np

from ..errors import JamstressError
from .plan import JACKKNIFE_MIN_SAMPLES

# ---------------------------------------------------------------------------- ensemble numbers
def _mean_err(values) -> list:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return [None, None]
    return [float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else None]


def _nan_to_none(a) -> list:
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(a, dtype=float)]


def _spectrum_arrays(samples: list, nb: int):
    S = np.array([[np.nan if x is None else x for x in s["sp"]["S"]] for s in samples], dtype=float).reshape(-1, nb)
    C = np.array([s["sp"]["counts"] for s in samples], dtype=float).reshape(-1, nb)
    K = np.array([[0.0 if x is None else x for x in s["sp"]["k"]] for s in samples], dtype=float).reshape(-1, nb)
    return S, C, K


def _shell_mean(S: np.ndarray):
    """Mean over samples with modes in the bin and its standard error (ddof 1), as ``pressure_spectrum``."""
    fin = np.isfinite(S)
    nvalid = fin.sum(axis=0)
    mean = np.where(nvalid > 0, np.where(fin, S, 0.0).sum(axis=0) / np.maximum(nvalid, 1), np.nan)
    err = np.full(S.shape[1], np.nan)
    for b in range(S.shape[1]):
        if nvalid[b] >= 2:
            err[b] = np.std(S[fin[:, b], b], ddof=1) / math.sqrt(nvalid[b])
    return mean, err


def _jackknife(values: np.ndarray) -> float:
    s = values.size
    return float(math.sqrt((s - 1) / s * np.sum((values - values.mean()) ** 2)))


def ensemble_from_records(entry: dict) -> dict:
    """Every ensemble number of one cell entry, from its sample records and analysis parameters alone."""
    return _ensemble(entry)[0]


def leave_one_out_exponents(entry: dict) -> dict:
    """The jackknife's leave-one-out ν and η of one cell entry: ``indices`` (sample indices, ascending) and
    ``nu``, ``eta`` (arrays, the exponent without the sample of that index; None where the error is not a
    jackknife), the same fits and weights as ``ensemble_from_records``."""
    out, loo = _ensemble(entry)
    return {"indices": out["indices"], **loo}


def _ensemble(entry: dict) -> tuple[dict, dict]:
    """``ensemble_from_records``'s numbers and the leave-one-out ν and η behind its jackknife errors."""
    from .. import stress as st

    samples = sorted(entry["samples"], key=lambda s: s["index"])
    a = entry["analysis"]
    nb = len(a["k_edges"]) - 1
    out = {"n_samples": len(samples), "indices": [s["index"] for s in samples],
           "relaxed_samples": sum(1 for s in samples if s["relaxed"])}
    loo = {"nu": None, "eta": None}
    for name in ("packing_fraction", "jamming_packing_fraction", "pressure", "z", "z_mechanical", "md_steps",
                 "wall_time_s"):
        out[name] = _mean_err([s[name] for s in samples])
    if not samples:
        return out, loo
    P = np.array([s["pressure"] for s in samples])
    P2 = float(P.mean()) ** 2
    # S_P: per-sample shell means, averaged with equal weight per sample
    S, C, K = _spectrum_arrays(samples, nb)
    mean, err = _shell_mean(S)
    counts = C.sum(axis=0)
    keep = counts > 0
    kbar = (K * C).sum(axis=0) / np.maximum(counts, 1)
    k, Sk, Se = kbar[keep], mean[keep], err[keep]
    out["sp"] = {"k": _nan_to_none(k), "k_lo": _nan_to_none(np.asarray(a["k_edges"][:-1])[keep]),
                 "k_hi": _nan_to_none(np.asarray(a["k_edges"][1:])[keep]), "counts": [int(c) for c in counts[keep]],
                 "S": _nan_to_none(Sk), "S_err": _nan_to_none(Se), "S_over_P2": _nan_to_none(Sk / P2),
                 "S_over_P2_err": _nan_to_none(Se / P2)}
    # ν: fit of the ensemble S_P; error: jackknife over samples (at least JACKKNIFE_MIN_SAMPLES), else the fit's
    yerr = Se if np.any(np.isfinite(Se)) else None
    out["nu"] = out["nu_err"] = None
    out["nu_error_kind"] = ""
    try:
        f = st.fit_exponent(k, Sk, yerr, tuple(a["nu_range"]))
        out["nu"], out["nu_err"], out["nu_error_kind"] = -f.slope, f.slope_err, "fit"
        if len(samples) >= JACKKNIFE_MIN_SAMPLES:
            slopes = []
            for s in range(len(samples)):
                m, _ = _shell_mean(np.delete(S, s, axis=0))
                slopes.append(st.fit_exponent(k, m[keep], yerr, tuple(a["nu_range"])).slope)
            loo["nu"] = -np.array(slopes)
            out["nu_err"], out["nu_error_kind"] = _jackknife(loo["nu"]), "jackknife"
    except JamstressError as exc:
        out["nu_note"] = str(exc)
    # V_P: within-sample variances plus the sample-to-sample spread of the box pressure
    R = np.asarray(a["radii"])
    within = np.array([s["vp"]["within"] for s in samples], dtype=float).reshape(-1, R.size)
    V, Ve, contrib, offsets = st.combine_samples(within, np.array([s["vp"]["mean"] for s in samples]))
    out["vp"] = {"R": _nan_to_none(R), "V": _nan_to_none(V), "V_err": _nan_to_none(Ve),
                 "V_over_P2": _nan_to_none(V / P2), "V_over_P2_err": _nan_to_none(Ve / P2)}
    out["eta"] = out["eta_err"] = None
    out["eta_error_kind"] = ""
    if len(samples) >= 2:
        var = st.Variance(R=R, V=V, stderr=Ve, truncation=np.zeros(R.size), n_samples=len(samples),
                          method=a["variance_method"], error_kind="samples", quantity="pressure",
                          contributions=contrib, offsets=offsets)
        try:
            e = st.fit_eta(var, tuple(a["eta_range"]))
            out["eta"], out["eta_err"], out["eta_error_kind"] = e.value, e.err, e.error_kind
            if e.leave_one_out:
                loo["eta"] = np.array(e.leave_one_out)
        except JamstressError as exc:
            out["eta_note"] = str(exc)
    return out, loo


