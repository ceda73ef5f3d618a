"""Power-law fits for ν and η."""

import numpy as np
import pytest

import jamstress as js
from jamstress import stress as st


def test_exact_power_law():
    x = np.geomspace(0.1, 10, 20)
    f = st.fit_exponent(x, 3.0 * x**-1.3)
    assert f.slope == pytest.approx(-1.3, abs=1e-12)
    assert np.exp(f.intercept) == pytest.approx(3.0, rel=1e-12)
    assert f.slope_err < 1e-10


def test_range_and_weights():
    x = np.geomspace(0.1, 10, 30)
    y = np.where(x < 1, x**-1.0, x**-2.0)
    assert st.fit_exponent(x, y, x_range=(0.1, 0.9)).slope == pytest.approx(-1.0, abs=1e-12)
    assert st.fit_exponent(x, y, x_range=(1.0, 10)).slope == pytest.approx(-2.0, abs=1e-12)


def test_error_is_calibrated():
    """Over many noisy draws with known errors, the scatter of the slope matches slope_err."""
    rng = np.random.default_rng(0)
    x = np.geomspace(1, 10, 12)
    yerr = 0.05 * x**-1.0
    slopes, errs = [], []
    for _ in range(400):
        y = x**-1.0 + yerr * rng.standard_normal(x.size)
        f = st.fit_exponent(x, y, yerr)
        slopes.append(f.slope)
        errs.append(f.slope_err)
    assert np.std(slopes) == pytest.approx(np.mean(errs), rel=0.15)
    assert np.mean(slopes) == pytest.approx(-1.0, abs=3 * np.std(slopes) / 20)


def _correlated_ensemble(rng, R, samples):
    """A Variance whose samples differ in amplitude and slope (errors correlated across R),
    with small independent noise on top: the situation of V_P(R) from one set of packings."""
    amp = np.exp(0.3 * rng.standard_normal((samples, 1)))
    slope = 2.0 + 0.3 * rng.standard_normal((samples, 1))
    offsets = np.repeat(0.05 * rng.standard_normal((samples, 1)), R.size, axis=1)
    offsets -= offsets.mean(axis=0)
    contributions = amp * R**-slope * (1 + 0.02 * rng.standard_normal((samples, R.size))) + offsets**2
    return st.Variance(R=R, V=contributions.mean(axis=0), stderr=contributions.std(axis=0, ddof=1) / np.sqrt(samples),
                       truncation=np.zeros(R.size), n_samples=samples, method="fourier", error_kind="samples",
                       quantity="pressure", contributions=contributions, offsets=offsets)


def test_eta_error_is_the_calibrated_jackknife():
    """Over many ensembles with correlated errors, the scatter of η matches its jackknife error,
    while the fit's independent-points slope_err does not (here it is > 2× too large)."""
    rng = np.random.default_rng(1)
    R = np.geomspace(2.0, 4.0, 4)
    fits = [st.fit_eta(_correlated_ensemble(rng, R, 6), (2.0, 4.0)) for _ in range(400)]
    assert {e.error_kind for e in fits} == {"jackknife"}
    scatter = np.std([e.value for e in fits])
    assert np.mean([e.err for e in fits]) == pytest.approx(scatter, rel=0.15)
    assert np.mean([e.fit.slope_err for e in fits]) > 2 * scatter
    two = _correlated_ensemble(rng, R, 2)
    assert st.fit_eta(two, (2.0, 4.0)).error_kind == "fit"


def test_too_few_points():
    with pytest.raises(js.JamstressError, match="usable points"):
        st.fit_exponent([1.0, 2.0, 3.0], [1.0, 0.5, 0.3], x_range=(2.5, 10))
