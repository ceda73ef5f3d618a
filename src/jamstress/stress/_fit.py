"""Power-law exponents: ν from S_P(k) ∝ k^−ν at small k, η from V_P(R) ∝ R^−η at R ≪ L."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import fail


@dataclass(frozen=True)
class FitResult:
    """Straight-line fit ln y = intercept + slope·ln x.

    slope_err: the weighted least-squares error, scaled by √(χ²/dof) when that exceeds 1
    (Birge ratio; unweighted fits use the residual scatter). n_points: points in range.
    """

    slope: float
    slope_err: float
    intercept: float
    intercept_err: float
    chi2: float
    dof: int
    n_points: int
    x_range: tuple


@dataclass(frozen=True)
class Exponent:
    """An exponent (ν or η) = −slope, with its error and the underlying fit.

    error_kind: "fit" (the fit's slope_err) or "jackknife" (over samples, see ``fit_eta``).
    leave_one_out: with "jackknife", the exponent of each leave-one-out ensemble (sample order); else empty.
    """

    name: str
    value: float
    err: float
    fit: FitResult
    error_kind: str = "fit"
    leave_one_out: tuple = ()


def fit_exponent(x, y, yerr=None, x_range=None) -> FitResult:
    """Weighted least squares of ln y against ln x over ``x_range`` = (x_min, x_max) (inclusive).

    ``yerr`` (standard errors of y) gives weights 1/σ², σ = yerr/y on ln y. Points with y ≤ 0 or
    non-finite values are dropped. Needs ≥ 2 points (≥ 3 for an error without ``yerr``).
    """
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise fail("y", f"shape {y.shape}", f"must match x {x.shape}")
    e = None if yerr is None else np.asarray(yerr, dtype=np.float64).ravel()
    if e is not None and e.shape != x.shape:
        raise fail("yerr", f"shape {e.shape}", f"must match x {x.shape}")
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if e is not None:
        ok &= np.isfinite(e) & (e > 0)
    if x_range is not None:
        lo, hi = (float(v) for v in x_range)
        if not lo < hi:
            raise fail("x_range", x_range, "expected (x_min, x_max) with x_min < x_max")
        ok &= (x >= lo) & (x <= hi)
    else:
        lo, hi = (float(x[ok].min()), float(x[ok].max())) if ok.any() else (np.nan, np.nan)
    n = int(ok.sum())
    need = 2 if e is not None else 3
    if n < need:
        raise fail("x_range", x_range, f"only {n} usable points in range; need {need}")
    lx, ly = np.log(x[ok]), np.log(y[ok])
    s = np.ones(n) if e is None else e[ok] / y[ok]
    w = 1.0 / s**2
    A = np.stack([np.ones(n), lx], axis=1)
    cov = np.linalg.inv(A.T @ (w[:, None] * A))
    beta = cov @ (A.T @ (w * ly))
    res = ly - A @ beta
    chi2 = float(np.sum(w * res**2))
    dof = n - 2
    if e is None:
        scale = np.sqrt(chi2 / dof) if dof > 0 else np.nan
    else:
        scale = max(1.0, np.sqrt(chi2 / dof)) if dof > 0 else 1.0
    return FitResult(slope=float(beta[1]), slope_err=float(np.sqrt(cov[1, 1]) * scale), intercept=float(beta[0]),
                     intercept_err=float(np.sqrt(cov[0, 0]) * scale), chi2=chi2, dof=dof, n_points=n,
                     x_range=(lo, hi))


def fit_nu(spectrum, k_range) -> Exponent:
    """ν from S_P(k) ∝ k^−ν over ``k_range`` (a ``Spectrum``)."""
    f = fit_exponent(spectrum.k, spectrum.S, spectrum.stderr if np.any(np.isfinite(spectrum.stderr)) else None, k_range)
    return Exponent("nu", -f.slope, f.slope_err, f)


def jackknife(values) -> float:
    """The jackknife error of an estimate from its leave-one-out values: √((S−1)/S Σ_s (v_s − mean v)²)."""
    v = np.asarray(values, dtype=np.float64)
    return float(np.sqrt((v.size - 1) / v.size * np.sum((v - v.mean()) ** 2)))


def _variance_exponent(variance, R_range, name: str, sign: float) -> Exponent:
    """sign × the slope of ln V against ln R, with ``fit_eta``'s error rule."""
    err = variance.stderr if np.all(variance.stderr > 0) else None
    f = fit_exponent(variance.R, variance.V, err, R_range)
    if variance.n_samples < 3 or variance.contributions is None:
        return Exponent(name, sign * f.slope, f.slope_err, f)
    slopes = np.array([fit_exponent(variance.R, v, err, R_range).slope for v in variance.leave_one_out()])
    return Exponent(name, sign * f.slope, jackknife(slopes), f, "jackknife", tuple(float(sign * s) for s in slopes))


def fit_eta(variance, R_range) -> Exponent:
    """η from V_P(R) ∝ R^−η over ``R_range`` (a ``Variance``; fit only R ≪ L).

    The values V(R) at different R come from the same circles and samples, so their errors are
    strongly correlated and the fit's slope_err (which treats them as independent) is not the
    error of η. With ≥ 3 samples the error is therefore the jackknife over samples: the same
    weighted fit of each leave-one-out ensemble, err² = (S−1)/S Σ_s (η_s − mean η_s)². With fewer
    samples it is the fit's slope_err (error_kind "fit").
    """
    return _variance_exponent(variance, R_range, "eta", -1.0)


def fit_growth(variance, R_range) -> Exponent:
    """a from V(R) ∝ R^a over ``R_range``, with ``fit_eta``'s errors: the growth of a window-summed variance
    (``integrated=True``), e.g. a = d − 1 = 1 for the torque summed over a disk window when every particle's net
    torque vanishes (only the contacts cut by the window's boundary contribute)."""
    return _variance_exponent(variance, R_range, "growth", 1.0)
