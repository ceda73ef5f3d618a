"""Direction-resolved spectra S_X(|k|, θ) in sectors about the axes, their exponents with jackknife errors, and the
growth exponent of window-summed variances (jamstress.stress._directional, fit_growth)."""

import numpy as np
import pytest

import jamstress as js
from jamstress import stress as st


def _swap_axes(p):
    """The packing mirrored in the diagonal: x ↔ y for the box, the positions and the forces."""
    c = p.contacts
    return js.Packing(box=p.box[::-1], positions=p.positions[:, ::-1], radii=p.radii,
                      contacts=js.Contacts(i=c.i, j=c.j, force=c.force[:, ::-1]))


def test_one_sector_is_the_shell_spectrum_and_sectors_average_back_to_it():
    ens = [st.synthetic.random_contacts(400, 1.2, s) for s in range(3)]
    shell = st.pressure_spectrum(ens, n_max=12, n_bins=4)
    edges = np.append(shell.k_lo, shell.k_hi[-1])
    one = st.sector_spectrum(ens, n_sectors=1, n_max=12, k_edges=edges)
    np.testing.assert_allclose(one.S[:, 0], shell.S, rtol=1e-12)
    np.testing.assert_allclose(one.stderr[:, 0], shell.stderr, rtol=1e-12)
    assert one.error_kind == "samples" and one.n_samples == 3
    four = st.sector_spectrum(ens, n_sectors=4, n_max=12, k_edges=edges)
    np.testing.assert_array_equal(four.counts.sum(axis=1), shell.counts)
    # per sample, the count-weighted mean over sectors is the shell mean
    for s in range(3):
        single = st.pressure_spectrum(ens[s], n_max=12, n_bins=4)
        c = st.sector_spectrum(ens[s], n_sectors=4, n_max=12, k_edges=edges)
        np.testing.assert_allclose(np.nansum(c.S * c.counts, axis=1) / c.counts.sum(axis=1), single.S, rtol=1e-12)


def test_sectors_are_centred_on_the_axes_and_follow_a_mirror_of_the_packing():
    """Sector a is centred on θ = aπ/4; mirroring x ↔ y maps θ → π/2 − θ: sectors 0 ↔ 2, 1 and 3 onto themselves."""
    kx = np.array([1.0, 0.0, 1.0, -1.0, 1.0, np.cos(0.39), np.cos(0.40)])
    ky = np.array([0.0, 1.0, 1.0, 1.0, -1e-9, np.sin(0.39), np.sin(0.40)])
    np.testing.assert_array_equal(st.sector_index(kx, ky, 4), [0, 2, 1, 3, 0, 0, 1])  # edges at π/8 ≈ 0.3927
    p = st.synthetic.random_contacts(600, 1.2, 3)
    a = st.sector_spectrum(p, n_sectors=4, n_max=12, n_bins=3, quantity="torque")
    b = st.sector_spectrum(_swap_axes(p), n_sectors=4, n_max=12, n_bins=3, quantity="torque")
    np.testing.assert_allclose(b.S, a.S[:, [2, 1, 0, 3]], rtol=1e-9)
    np.testing.assert_array_equal(b.counts, a.counts[:, [2, 1, 0, 3]])


def test_aligned_contacts_suppress_the_sector_along_them():
    """Contacts nearly along x: S_P rolls off along k_x only (sinc²(k_x r_x/2)), so at large k sector 0 (k along x)
    lies below sector 2 (k along y), beyond the errors."""
    p = st.synthetic.random_contacts(4000, 1.2, 0)
    g = st.contact_geometry(p)
    keep = np.abs(g.normal[:, 1]) < 0.2
    aligned = js.Packing(box=p.box, positions=p.positions, radii=p.radii,
                         contacts=js.Contacts(i=g.i[keep], j=g.j[keep], force=g.force[keep]))
    sec = st.sector_spectrum(aligned, n_sectors=4, n_max=32, n_bins=3, k_range=(1.0, 4.0))
    assert sec.error_kind == "modes"
    assert sec.S[-1, 0] + 3 * sec.stderr[-1, 0] < sec.S[-1, 2] - 3 * sec.stderr[-1, 2]


def test_sector_exponents_carry_the_jackknife_of_refits_without_each_sample():
    ens = [st.synthetic.random_contacts(300, 1.2, s) for s in range(4)]
    kw = dict(n_sectors=2, n_max=12, n_bins=5)
    sec = st.sector_spectrum(ens, **kw)
    kr = (sec.k[0] * 0.99, sec.k[-1] * 1.01)
    nus = st.fit_sector_exponents(sec, kr)
    assert len(nus) == 2 and all(nu.error_kind == "jackknife" for nu in nus)
    edges = np.append(sec.k_lo, sec.k_hi[-1])
    for a, nu in enumerate(nus):
        direct = []  # the slow obvious reference: the whole analysis of each leave-one-out ensemble
        for s in range(4):
            sub = st.sector_spectrum([e for t, e in enumerate(ens) if t != s], k_edges=edges, **kw)
            err = sec.stderr[:, a]
            direct.append(-st.fit_exponent(sec.k, sub.S[:, a], err, kr).slope)
        np.testing.assert_allclose(nu.leave_one_out, direct, rtol=1e-10)
        assert nu.err == pytest.approx(st.jackknife(direct), rel=1e-10)
        assert nu.value == pytest.approx(-st.fit_exponent(sec.k, sec.S[:, a], sec.stderr[:, a], kr).slope)
    few = st.fit_sector_exponents(st.sector_spectrum(ens[:2], **kw), kr)
    assert all(nu.error_kind == "fit" for nu in few)


def test_growth_exponent_of_a_power_law_variance_and_its_jackknife():
    R = np.geomspace(1.0, 10.0, 6)
    rng = np.random.default_rng(1)
    contrib = 3.0 * R[None, :] ** 1.0 * (1 + 0.05 * rng.standard_normal((5, R.size)))
    v = st.Variance(R=R, V=contrib.mean(0), stderr=contrib.std(0, ddof=1) / np.sqrt(5), truncation=np.zeros(R.size),
                    n_samples=5, method="circles", error_kind="samples", quantity="torque", integrated=True,
                    n_max=None, n_circles=100, contributions=contrib, offsets=np.zeros_like(contrib))
    a = st.fit_growth(v, (1.0, 10.0))
    eta = st.fit_eta(v, (1.0, 10.0))
    assert a.name == "growth" and a.error_kind == "jackknife"
    assert a.value == pytest.approx(-eta.value) and a.err == pytest.approx(eta.err)
    assert abs(a.value - 1.0) < 4 * a.err and a.err < 0.05


def test_bad_input_is_one_line():
    p = st.synthetic.random_contacts(100, 1.2, 4)
    with pytest.raises(js.JamstressError, match="n_sectors"):
        st.sector_spectrum(p, n_sectors=0, n_max=4)
    with pytest.raises(js.JamstressError, match="quantity"):
        st.sector_spectrum(p, quantity="shear", n_max=4)
    with pytest.raises(js.JamstressError, match="k_edges"):
        st.sector_spectrum(p, n_max=4, k_edges=[2.0, 1.0])


def _aligned(p):
    """The packing's contacts nearly along x only: an anisotropic stress field (S_P rolls off along k_x)."""
    g = st.contact_geometry(p)
    keep = np.abs(g.normal[:, 1]) < 0.2
    return js.Packing(box=p.box, positions=p.positions, radii=p.radii,
                      contacts=js.Contacts(i=g.i[keep], j=g.j[keep], force=g.force[keep]))


def test_walled_crops_measure_the_periodic_sector_spectra_and_their_anisotropy():
    """An anisotropic periodic ensemble and walled crops of it (0.9 L windows at random origins: what an experiment's
    frame sees): the sector spectra agree within 3σ, and the crops see sector 0 (k ∥ x) below sector 2 (k ∥ y)."""
    rng = np.random.default_rng(12)
    ens = [_aligned(st.synthetic.random_contacts(2000, 1.2, 200 + s)) for s in range(6)]
    L = ens[0].box[0]
    crops = [st.synthetic.walled_crop(p, origin=rng.random(2) * L, size=(0.9 * L, 0.9 * L)) for p in ens]
    kw = dict(n_sectors=4, n_max=24, n_bins=3, k_range=(1.0, 4.0))
    periodic, walled = st.sector_spectrum(ens, **kw), st.sector_spectrum(crops, **kw)
    z = (periodic.S - walled.S) / np.hypot(periodic.stderr, walled.stderr)
    assert np.all(np.abs(z) < 3), z
    assert walled.S[-1, 0] + 3 * walled.stderr[-1, 0] < walled.S[-1, 2] - 3 * walled.stderr[-1, 2]
