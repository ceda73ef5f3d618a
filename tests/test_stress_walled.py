"""Walled frames: region, windowed S(k) on the region grid, circles inside it."""

import numpy as np
import pytest
from scipy.integrate import quad

import naive

import jamstress as js
from jamstress import stress as st
from jamstress.stress import _walled as W


def with_forces(p, force):
    return js.Packing(box=p.box, positions=p.positions, radii=p.radii, periodic=p.periodic,
                      contacts=js.Contacts(i=p.contacts.i, j=p.contacts.j, force=force))


def test_region_default_margin_and_errors():
    p = st.synthetic.walled_crop(st.synthetic.random_contacts(400, 1.2, 0))
    r = st.analysis_region(p)
    assert r.margin == pytest.approx(2 * 2 * 0.3) and st.DEFAULT_MARGIN_DIAMETERS == 2.0
    assert (r.x0, r.y0) == pytest.approx((1.2, 1.2)) and r.x1 == pytest.approx(p.box[0] - 1.2)
    with pytest.raises(js.JamstressError, match="margin") as e:
        st.analysis_region(p, 0.1)  # wall-contact segments could enter the region
    assert "\n" not in str(e.value)
    with pytest.raises(js.JamstressError, match="margin"):
        st.analysis_region(p, p.box[0] / 2)
    with pytest.raises(js.JamstressError, match="does not fit inside the analysis region") as e:
        st.pressure_variance(p, [r.width / 2 + 0.1], method="circles")
    assert "\n" not in str(e.value)
    with pytest.raises(js.JamstressError, match="circles"):
        st.pressure_variance(p, [1.0])  # method="fourier" needs a periodic box
    with pytest.raises(js.JamstressError, match="window"):
        st.pressure_spectrum(p, n_max=4, window="kaiser")


def test_window_shapes_moments_and_transforms():
    t = np.linspace(0, 1, 200001)
    for kind, taper in (("tukey", 0.5), ("tukey", 1.0), ("none", 0.0), ("tukey", 0.2)):
        w = W.window_1d(t, kind, taper)
        assert w.max() == pytest.approx(1.0)
        m1, m2, m4 = W.window_moments(kind, taper)
        for m, pw in ((m1, 1), (m2, 2), (m4, 4)):
            assert np.trapezoid(w**pw, t) == pytest.approx(m, rel=1e-8)
        n = np.arange(-3, 4)
        ft = W.window_transform_1d(n, kind, taper)
        ref = [quad(lambda x: W.window_1d(np.array([x]), kind, taper)[0] * np.cos(2 * np.pi * k * x), 0, 1,
                    points=W._knots(kind, taper)[1:-1] if kind != "none" and taper < 1 else None, limit=200)[0]
               for k in n]
        np.testing.assert_allclose(ft.real, ref, atol=1e-12)
    assert W.window_1d(np.array([-0.1, 1.1]), "tukey", 0.5).tolist() == [0.0, 0.0]
    # Hann: the known series 1/2 − cos(2πt)/2
    np.testing.assert_allclose(W.window_transform_1d(np.arange(-2, 3), "tukey", 1.0), [0, -0.25, 0.5, -0.25, 0], atol=1e-14)


def test_split_segments():
    lo, hi = st.split_segments(np.array([[0.5, 0.5]]), np.array([[2.0, 1.0]]), [1.0, 2.0], [1.2])
    pieces = [(a, b) for a, b in zip(lo[0], hi[0]) if b > a]
    np.testing.assert_allclose(pieces, [(0, 0.25), (0.25, 0.7), (0.7, 0.75), (0.75, 1.0)])


@pytest.mark.parametrize("window", ["tukey", "hann", "none"])
def test_windowed_nufft_matches_quadrature_of_each_segment(window):
    """Segments crossing the region edges and the taper knots: the NUFFT of the split pieces equals
    adaptive quadrature of ∫ W e^{−ik·r} along each segment (tests/naive.py) to 1e-10 of Σ|w_c|."""
    p = st.synthetic.walled_crop(st.synthetic.random_contacts(70, 1.2, 4))
    g = st.contact_geometry(p)
    region = st.analysis_region(p, 0.9)
    kind, taper = W._window_spec(window, 0.5)
    rng = np.random.default_rng(2)
    w = rng.standard_normal(len(g))
    n_max = 12
    F, What, q = W.windowed_sums(g, w[None], region, n_max, tol=1e-10, window=window, taper=0.5)
    starts, vecs = g.positions[g.i], -g.r
    box = (region.x0, region.y0, region.width, region.height)
    for nx, ny in ((0, 0), (1, 0), (12, -12), (7, 2)):
        ref = naive.windowed_segment_sum(starts, vecs, w, box, taper if kind != "none" else 0.0, (nx, ny))
        assert abs(F[0, ny + n_max, nx + n_max] - ref) <= 1e-10 * np.sum(np.abs(w)), (nx, ny)


def test_white_noise_spectrum_is_unchanged_by_the_window():
    """Independent zero-mean forces (σ = 1) on a fixed network. Periodic: E S_P(k) =
    Σ_c |r_c|² sinc²(k·r_c/2)/(4A). Windowed: the same with each contact weighted by W(m_c)² and
    A replaced by ∫W² (W nearly constant along a contact); for uniformly spread contacts the
    two agree, i.e. the window leaves white noise unchanged. The fixed network's own density
    fluctuations make the windowed value differ by a few % here, so the test uses the weights."""
    base = st.synthetic.random_contacts(1500, 1.2, 0)
    g = st.contact_geometry(base)
    rng = np.random.default_rng(1)
    ens = [with_forces(base, rng.standard_normal(g.force.shape)) for _ in range(12)]
    walled = [st.synthetic.walled_crop(p) for p in ens]
    kr = (0.3, 3.0)
    for window in ("tukey", "hann"):
        s = st.pressure_spectrum(walled, n_max=16, n_bins=5, k_range=kr, window=window)
        assert s.frame == "walled" and s.window == window and s.error_kind == "samples"
        region = st.analysis_region(walled[0])
        kind, taper = W._window_spec(window, 0.5)
        gw = st.contact_geometry(walled[0])
        wm = (W.window_1d((gw.midpoint[:, 0] - region.x0) / region.width, kind, taper)
              * W.window_1d((gw.midpoint[:, 1] - region.y0) / region.height, kind, taper))
        U = W.window_moments(kind, taper)[1] ** 2 * region.area
        uniform = (np.sum(gw.length**2 * wm**2) / U) / (np.sum(g.length**2) / g.area)
        assert uniform == pytest.approx(1.0, abs=0.08)  # the network is nearly uniform
        kx = 2 * np.pi / region.width * np.arange(-16, 17)
        ky = 2 * np.pi / region.height * np.arange(-16, 17)
        KX, KY = np.meshgrid(kx, ky)
        K = np.hypot(KX, KY)
        for b in range(s.k.size):
            sel = (K >= s.k_lo[b]) & (K <= s.k_hi[b]) & (K > 0)
            u = 0.5 * (KX[sel][:, None] * gw.r[None, :, 0] + KY[sel][:, None] * gw.r[None, :, 1])
            expect = np.mean(np.sum(wm**2 * gw.length**2 * np.sinc(u / np.pi) ** 2, axis=1)) / (4 * U)
            assert abs(s.S[b] - expect) < 3 * s.stderr[b], (window, b, s.S[b], expect, s.stderr[b])
        assert s.stderr[-1] < 0.05 * expect  # a test with teeth: the last bin is measured to < 5 %


def test_single_walled_sample_errors_carry_the_window_factor():
    p = st.synthetic.walled_crop(st.synthetic.random_contacts(600, 1.2, 3))
    one = st.pressure_spectrum(p, n_max=10, n_bins=4, window="hann")
    flat = st.pressure_spectrum(p, n_max=10, n_bins=4, window="none")
    assert one.error_kind == "modes"
    assert W.mode_error_factor("tukey", 1.0) == pytest.approx((35 / 128) / (3 / 8) ** 2)
    assert W.mode_error_factor("none", 0.0) == 1.0
    rel_hann = one.stderr / one.S
    rel_flat = flat.stderr / flat.S
    assert np.median(rel_hann / rel_flat) == pytest.approx(W.mode_error_factor("tukey", 1.0), rel=0.35)


def test_periodic_packing_and_its_walled_crop_agree():
    """A periodic ensemble analysed as periodic, and walled crops of it (frame = a 0.9 L x 0.9 L window at a
    random origin, so the crops see less than the whole box): V_P at R well inside the region and
    S_P at mid k agree within the combined standard errors (3σ)."""
    rng = np.random.default_rng(11)
    ens = [st.synthetic.random_contacts(2000, 1.2, 100 + s) for s in range(6)]
    L = ens[0].box[0]
    crops = [st.synthetic.walled_crop(p, origin=rng.random(2) * L, size=(0.9 * L, 0.9 * L)) for p in ens]
    R = [1.5, 3.0, 6.0]
    vp = st.pressure_variance(ens, R)
    vw = st.pressure_variance(crops, R, method="circles", n_circles=400, seed=5)
    assert vw.error_kind == "samples" and vw.method == "circles"
    z = (vp.V - vw.V) / np.hypot(vp.stderr, vw.stderr)
    assert np.all(np.abs(z) < 3), z
    assert np.all(vw.stderr < 0.2 * vw.V)
    kr = (0.5, 2.5)
    sp = st.pressure_spectrum(ens, n_max=24, n_bins=4, k_range=kr)
    sw = st.pressure_spectrum(crops, n_max=24, n_bins=4, k_range=kr)
    zs = (sp.S - sw.S) / np.hypot(sp.stderr, sw.stderr)
    assert np.all(np.abs(zs) < 3), zs
    # the torque spectrum of the crops works too and has the right scale
    tp = st.torque_spectrum(ens, n_max=24, n_bins=4, k_range=kr)
    tw = st.torque_spectrum(crops, n_max=24, n_bins=4, k_range=kr)
    assert np.all(np.abs(tp.S - tw.S) < 3 * np.hypot(tp.stderr, tw.stderr))


def test_cross_spectrum_and_isotropy_of_walled_frames():
    """The walled crop measures the same P–τ correlation as the periodic original (bins with ≥ 100
    modes; the realisation's own correlation, not zero, at this size)."""
    q = st.synthetic.random_contacts(1500, 1.2, 6)
    p = st.synthetic.walled_crop(q)
    c = st.cross_spectrum(p, n_max=12, n_bins=4)
    cp = st.cross_spectrum(q, n_max=12, n_bins=4)
    assert c.cross.frame == "walled" and cp.cross.frame == "periodic"
    many = c.cross.counts >= 100
    assert many.sum() >= 2 and np.all(np.abs(c.rho - cp.rho)[many] < 0.1)
    iso = st.spectrum_isotropy(p, n_bins=3, n_angles=4, n_max=12)
    ok = iso.dof > 0
    assert np.sum(iso.chi2[ok]) / np.sum(iso.dof[ok]) < 3.0


def test_whole_disk_crops_keep_only_disks_inside_the_frame_and_the_contacts_between_them():
    p = st.synthetic.random_contacts(800, 1.2, 21)
    size = (0.7 * p.box[0], 0.6 * p.box[1])
    centres = st.synthetic.walled_crop(p, size=size)
    whole = st.synthetic.walled_crop(p, size=size, whole_disks=True)
    r = whole.radii[:, None]
    assert np.all((whole.positions - r >= 0) & (whole.positions + r <= np.asarray(size)))
    inside = np.all((centres.positions - centres.radii[:, None] >= 0) &
                    (centres.positions + centres.radii[:, None] <= np.asarray(size)), axis=1)
    assert 0 < whole.n == inside.sum() < centres.n
    np.testing.assert_array_equal(whole.positions, centres.positions[inside])
    kept = inside[centres.contacts.i] & inside[centres.contacts.j]
    np.testing.assert_array_equal(whole.contacts.force, centres.contacts.force[kept])
