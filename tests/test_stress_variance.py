"""V_P(R) and V_τ(R) (DESIGN.md §2.7): exact Fourier form against direct circle estimators."""

import numpy as np
import pytest

import naive
import jamstress as js
from jamstress import stress as st


@pytest.fixture(scope="module")
def medium():
    return st.synthetic.random_contacts(800, 1.2, 5)


def test_chord_fractions():
    r = np.array([[1.0, 0.0]] * 5)
    d = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 2.0 - 1e-12], [2.0, 0.0], [-2.25, 0.0]])
    R = np.array(2.0)
    f = st.chord_fractions(d, r, R)
    assert f[0] == 1.0  # inside
    assert f[1] == 0.0  # outside
    assert f[2] < 1e-5  # grazing
    assert f[3] == pytest.approx(0.5)  # segment [1.5, 2.5] on the x axis: half inside
    assert f[4] == pytest.approx(0.25)  # [−2.75, −1.75]: a quarter inside
    assert st.chord_fractions(np.array([[0.0, 0.0]]), np.array([[6.0, 0.0]]), 2.0)[0] == pytest.approx(4.0 / 6.0)


def test_circle_averages_match_plain_loops():
    """Analytic chord fractions with min-image against the perpendicular-foot formula over all
    9 images (tests/naive.py)."""
    p = st.synthetic.random_contacts(200, 1.2, 6)
    c = p.contacts
    cen = np.random.default_rng(1).random((3, 2)) * p.box
    cen[0] = [0.1, 0.2]  # a circle across the corner of the box
    for q in ("pressure", "torque"):
        for R in (0.7, 3.3):
            got = st.circle_averages(p, R, cen, q)
            ref = [naive.circle_average(p.positions, p.box, c.i, c.j, c.force, x, R, q) for x in cen]
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())


def test_parseval_fourier_variance_equals_quadrature_over_all_centres():
    """(1/A)∫ (P(R;c) − P̄)² dc by a 300×300 lattice of centres equals Σ_{k≠0} |P_k|² w_R(k)²,
    at R = 1, 3 and R = L/2 − 0.3 (circles wrapping around the box)."""
    p = st.synthetic.random_contacts(8, 0.08, 2, reach=2.5)
    c = p.contacts
    assert 2 <= len(c) <= 12
    for R in (1.0, 3.0, p.box[0] / 2 - 0.3):
        ref = naive.variance_on_grid(p.positions, p.box, c.i, c.j, c.force, R, 300)
        v = st.pressure_variance(p, [R], n_max=256)
        assert v.V[0] == pytest.approx(ref, rel=2e-4)
        assert v.truncation[0] < 1e-3 * ref
        rt = naive.variance_on_grid(p.positions, p.box, c.i, c.j, c.force, R, 300, "torque")
        assert st.torque_variance(p, [R], n_max=256).V[0] == pytest.approx(rt, rel=2e-4)


def test_fourier_and_circle_estimators_agree(medium):
    """Within 2 standard errors of the circle estimator at several R (one packing: the Fourier
    value is exact for it up to the truncation estimate)."""
    R = [1.0, 2.0, 4.0, 6.0]
    vf = st.pressure_variance(medium, R)
    vc = st.pressure_variance(medium, R, method="circles", n_circles=20000, seed=0)
    assert vc.error_kind == "circles"
    assert np.all(vf.truncation < 0.05 * vc.stderr)
    assert np.all(np.abs(vf.V - vc.V) < 2 * vc.stderr), (vf.V - vc.V) / vc.stderr
    assert np.all(vc.stderr < 0.05 * vc.V)  # the comparison is sharp


def test_sample_to_sample_term():
    """Pooled over two packings of different mean pressure, V includes Var_samples(P_0)."""
    a = st.synthetic.random_contacts(500, 1.2, 7)
    g = st.contact_geometry(a)
    b = js.Packing(box=a.box, positions=a.positions, radii=a.radii,
                   contacts=js.Contacts(i=g.i, j=g.j, force=1.3 * g.force[::-1]))
    R = [2.0, 4.0]
    vf = st.pressure_variance([a, b], R, n_max=128)
    rng = np.random.default_rng(3)
    dP = st.pressure(b) - st.pressure(a)
    for t, r in enumerate(R):
        vals = np.concatenate([st.circle_averages(p, r, rng.random((10000, 2)) * a.box) for p in (a, b)])
        dev2 = (vals - vals.mean()) ** 2
        pooled, se = dev2.mean(), dev2.std() / np.sqrt(dev2.size)
        assert abs(vf.V[t] - pooled) < 3 * se
        within = 0.5 * (st.pressure_variance(a, [r], n_max=128).V[0] + st.pressure_variance(b, [r], n_max=128).V[0])
        assert vf.V[t] == pytest.approx(within + dP**2 / 4, rel=1e-10)
        assert dP**2 / 4 > 10 * se  # the term matters here


def test_leave_one_out_is_the_variance_of_the_sub_ensemble():
    """Fourier: row s equals pressure_variance of the ensemble without sample s. Circles: the
    last row equals the circle variance of the first S − 1 packings (the same random centres,
    which are drawn sample by sample)."""
    ps = [st.synthetic.random_contacts(300, 1.2, s, force_scale=1.0 + 0.1 * s) for s in range(4)]  # unequal ⟨P⟩
    R = [1.0, 2.0, 3.0]
    full = st.pressure_variance(ps, R, n_max=64)
    loo = full.leave_one_out()
    for s in range(len(ps)):
        rest = st.pressure_variance([p for t, p in enumerate(ps) if t != s], R, n_max=64)
        np.testing.assert_allclose(loo[s], rest.V, rtol=1e-10)
    circ = st.pressure_variance(ps, R, method="circles", n_circles=500, seed=3)
    first = st.pressure_variance(ps[:-1], R, method="circles", n_circles=500, seed=3)
    np.testing.assert_allclose(circ.leave_one_out()[-1], first.V, rtol=1e-10)
    integrated = st.pressure_variance(ps, R, n_max=64, integrated=True)
    np.testing.assert_allclose(integrated.leave_one_out(), loo * (np.pi * np.asarray(R) ** 2) ** 2, rtol=1e-12)
    with pytest.raises(js.JamstressError, match="n_samples"):
        st.pressure_variance(ps[:1], R, n_max=64).leave_one_out()


def test_random_contacts_have_normal_pressure_fluctuations():
    """Independent random contacts: V_P ∝ R^−2 (η ≈ 2) and V_P πR² ≈ S_P(k → 0)."""
    ps = [st.synthetic.random_contacts(2000, 1.2, s) for s in range(3)]
    R = np.geomspace(1.5, 6.0, 6)
    v = st.pressure_variance(ps, R)
    eta = st.fit_eta(v, (1.5, 6.0))
    assert abs(eta.value - 2.0) < 3 * eta.err + 0.05
    assert eta.err < 0.3
    s = st.pressure_spectrum(ps, n_max=8, n_bins=3)
    s0 = np.average(s.S, weights=1 / s.stderr**2)
    assert v.V[-1] * np.pi * R[-1] ** 2 == pytest.approx(s0, rel=0.3)


def test_window_integrated_torque_variance():
    """Torque-balanced network: (πR²)² V_τ ∝ R (hyperuniform); random forces: ∝ R²."""
    R = np.geomspace(1.5, 6.0, 5)
    bal = st.synthetic.balanced_contacts(2000, 1.2, 0, torque=True)
    ran = st.synthetic.random_contacts(2000, 1.2, 0)
    vb = st.torque_variance(bal, R, integrated=True)
    vr = st.torque_variance(ran, R, integrated=True)
    np.testing.assert_allclose(vb.V, st.torque_variance(bal, R).V * (np.pi * R**2) ** 2, rtol=1e-12)
    assert st.fit_exponent(R, vb.V).slope == pytest.approx(1.0, abs=0.2)
    assert st.fit_exponent(R, vr.V).slope == pytest.approx(2.0, abs=0.3)


def test_bad_input(medium):
    with pytest.raises(js.JamstressError, match="half the box") as e:
        st.pressure_variance(medium, [medium.box[0] / 2 + 0.1])
    assert "\n" not in str(e.value)
    with pytest.raises(js.JamstressError, match="half the box"):
        st.pressure_variance(medium, [medium.box[0] / 2 - 0.1], method="circles")
    with pytest.raises(js.JamstressError, match="empty ensemble"):
        st.pressure_variance([], [1.0])
    with pytest.raises(js.JamstressError, match="method"):
        st.pressure_variance(medium, [1.0], method="grid")
    with pytest.raises(js.JamstressError, match="radii"):
        st.pressure_variance(medium, [-1.0])
