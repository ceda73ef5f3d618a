"""``analysis.analyze`` → HDF5 → ``analysis.plot`` round trips, on the real (engine-relaxed) packing."""

import json

import h5py
import numpy as np
import pytest

import jamstress as js
from jamstress import analysis
from jamstress import stress as st
from test_stress_real import FORCE_TOL, relaxed_packing

PNG = b"\x89PNG\r\n\x1a\n"


def mirrored(p):
    """x → Lx − x: another balanced packing (a different sample of the same ensemble)."""
    x = p.positions.copy()
    x[:, 0] = np.nextafter(p.box[0], 0) - x[:, 0]
    f = p.contacts.force.copy()
    f[:, 0] *= -1
    return p.replace(positions=x, contacts=js.Contacts(i=p.contacts.i, j=p.contacts.j, force=f),
                     metadata={"created_by": "mirrored"})


@pytest.fixture(scope="module")
def files(request, tmp_path_factory):
    real = relaxed_packing(request.config)
    d = tmp_path_factory.mktemp("analysis")
    a = real.save(d / "a.h5")
    b = mirrored(real).save(d / "b.h5")
    return d, a, b, real


@pytest.fixture(scope="module")
def result(files):
    d, a, b, _ = files
    out = analysis.analyze([a, b], d / "analysis.h5", n_max=24, n_bins=8, radii=[0.8, 1.5, 3.0],
                           check_n_max=8, n_circles=500, eta_range=(0.5, 3.5), nu_range=(0.3, 2.0))
    return out


def test_analyze_writes_results_with_metadata(files, result):
    d, a, b, real = files
    with h5py.File(result) as f:
        assert f.attrs["kind"] == "analysis" and f.attrs["format"] == "jamstress"
        assert json.loads(f.attrs["inputs"]) == [str(a.resolve()), str(b.resolve())]
        assert f.attrs["first_input"] == str(a.resolve())
        assert json.loads(f.attrs["input_metadata"])[1]["created_by"] == "mirrored"
        params = json.loads(f.attrs["parameters"])
        assert params["n_max"] == 24 and params["radii"] == [0.8, 1.5, 3.0] and params["variance_method"] == "fourier"
        assert f.attrs["code_version"] == js.__version__ and f.attrs["frame"] == "periodic"
        assert f["pressure_spectrum"].attrs["n_samples"] == 2
        np.testing.assert_allclose(f["inputs/box_pressure"][()], [st.pressure(real)] * 2, rtol=1e-12)
        # the stored spectrum is the ensemble spectrum of the two packings
        sp = st.pressure_spectrum([real, mirrored(real)], n_max=24, n_bins=8)
        np.testing.assert_allclose(f["pressure_spectrum/S"][()], sp.S, rtol=1e-10)
        vp = st.pressure_variance([real, mirrored(real)], [0.8, 1.5, 3.0])
        np.testing.assert_allclose(f["pressure_variance/V"][()], vp.V, rtol=1e-8)
        assert np.all(f["torque_variance/V"][()] > 0)
        # theory checks on a packing balanced to 1e-7
        assert np.all(f["checks/max_net_force"][()] < FORCE_TOL)
        assert np.all(f["checks/balance"][()] < 1e-9)
        assert np.all(f["checks/decomposition_residual"][()] < 1e-7)
        summary = json.loads(f["checks"].attrs["summary"])
        # a packing and its mirror image: their P–τ cross-correlations cancel shell by shell (|ρ| ≤ 1 holds always)
        assert summary["max_abs_cross_rho"] < 1e-8 and np.isfinite(summary["isotropy_chi2_per_dof"])
        ex = dict(f["exponents"].attrs)
    assert ex["eta_points"] == 3 and np.isfinite(ex["eta_err"])
    vp = st.pressure_variance([real, mirrored(real)], [0.8, 1.5, 3.0])
    assert ex["eta"] == pytest.approx(st.fit_eta(vp, (0.5, 3.5)).value, rel=1e-8)
    assert ex["nu_plus_eta"] == pytest.approx(ex["nu"] + ex["eta"])
    np.testing.assert_allclose(ex["eta_range"], [0.5, 3.5])


def test_analyze_stores_the_sector_spectra_and_the_window_sum_growth(files, result):
    """The direction-resolved part: each quantity's sector spectra as ``stress.sector_spectrum`` gives them, ν per
    sector, and the growth exponents of the window sums as ``fit_growth`` of (πR²)² V."""
    _, _, _, real = files
    ens = [real, mirrored(real)]
    with h5py.File(result) as f:
        for q in ("pressure", "torque"):
            sec = st.sector_spectrum(ens, q, n_sectors=4, n_bins=8, n_max=24)
            np.testing.assert_allclose(f[f"{q}_sectors/S"][()], sec.S, rtol=1e-10)
            np.testing.assert_allclose(f[f"{q}_sectors/theta"][()], np.arange(4) * np.pi / 4)
            np.testing.assert_array_equal(f[f"{q}_sectors/counts"][()], sec.counts)
            want = [e.value for e in st.fit_sector_exponents(sec, (0.3, 2.0))]
            np.testing.assert_allclose(f[f"{q}_sectors"].attrs["nu"], want, rtol=1e-8)
        ex = dict(f["exponents"].attrs)
    vt = st.torque_variance(ens, [0.8, 1.5, 3.0], integrated=True)
    assert ex["torque_sum_growth"] == pytest.approx(st.fit_growth(vt, (0.5, 3.5)).value, rel=1e-8)
    assert np.isfinite(ex["pressure_sum_growth"]) and np.isfinite(ex["torque_sum_growth_err"])


def test_plot_round_trip_writes_png_and_pdf(files, result, tmp_path):
    paths = analysis.plot(result, tmp_path / "figs")
    names = sorted(p.name for p in paths)
    assert names == sorted(f"{s}.{e}" for s in ("pressure_spectrum", "torque_spectrum", "pressure_variance",
                                                 "torque_window_sums", "pressure_sectors", "force_chains")
                           for e in ("png", "pdf"))
    for p in paths:
        assert p.exists() and p.stat().st_size > 2000
        if p.suffix == ".png":
            assert p.read_bytes()[:8] == PNG
        else:
            assert p.read_bytes()[:5] == b"%PDF-"


def test_plot_needs_a_packing_for_the_force_chains(files, result, tmp_path):
    d, a, b, real = files
    moved = tmp_path / "analysis.h5"
    moved.write_bytes(result.read_bytes())
    with h5py.File(moved, "a") as f:
        f.attrs["first_input"] = str(tmp_path / "gone.h5")
    with pytest.raises(js.JamstressError, match="first_input") as e:
        analysis.plot(moved, tmp_path / "figs")
    assert "\n" not in str(e.value)
    paths = analysis.plot(moved, tmp_path / "figs", packings=b, formats=("png",))  # explicit file
    assert (tmp_path / "figs" / "force_chains.png").stat().st_size > 2000 and len(paths) == 6


def test_walled_round_trip(files, tmp_path):
    d, a, b, real = files
    crop = st.synthetic.walled_crop(real)
    path = crop.save(tmp_path / "walled.h5")
    out = analysis.analyze([path], tmp_path / "w.h5", n_max=12, n_bins=5, radii=[0.8, 1.6], n_circles=300)
    with h5py.File(out) as f:
        assert f.attrs["frame"] == "walled"
        assert f["pressure_variance"].attrs["method"] == "circles"
        assert f["pressure_spectrum"].attrs["window"] == "tukey"
        region = json.loads(f.attrs["regions"])[0]
        assert region[0] == pytest.approx(4 * real.radii.max())
        assert np.all(np.isnan(f["checks/decomposition_residual"][()]))
        # interior particles of the crop keep their balance (the crop cut no contact inside the region)
        assert f["checks/max_net_force"][0] < FORCE_TOL
    paths = analysis.plot(out, tmp_path / "wf")
    assert all(p.stat().st_size > 2000 for p in paths)


def test_bad_inputs_are_one_line_errors(files, result, tmp_path):
    d, a, b, real = files
    empty = real.replace(contacts=js.Contacts.empty()).save(tmp_path / "empty.h5")
    walled = st.synthetic.walled_crop(real).save(tmp_path / "walled.h5")
    nan = tmp_path / "nan.h5"
    nan.write_bytes(a.read_bytes())
    with h5py.File(nan, "a") as f:
        f["packing/contacts/force"][0, 0] = np.nan
    cases = [([tmp_path / "missing.h5"], "missing.h5"), ([result], "analysis"), ([empty], "contacts"),
             ([a, walled], "walled.h5"), ([nan], "nan.h5"), ([], "empty ensemble")]
    for inputs, what in cases:
        with pytest.raises(js.JamstressError, match=what) as e:
            analysis.analyze(inputs, tmp_path / "out.h5")
        assert "\n" not in str(e.value)
    with pytest.raises(js.JamstressError, match="nan.h5.*force") as e:
        analysis.analyze([nan], tmp_path / "out.h5")
    with pytest.raises(js.JamstressError, match="radii"):
        analysis.analyze([a], tmp_path / "out.h5", radii=[1e3])
    with pytest.raises(js.JamstressError, match="not a jamstress file|analysis"):
        analysis.plot(a, tmp_path / "figs")
    assert not (tmp_path / "out.h5").exists()
