"""Photoelastic forward model, G², inversion and detection (jamstress.photoelastic)."""

import numpy as np
import pytest

from jamstress import Contacts, JamstressError, Packing, WallContacts
from jamstress import photoelastic as pe


def brazilian_delta_sigma(x, y, radius, load):
    """Δσ of a disk under diametral compression ``load`` along the y axis (loads at (0, ±R)),
    Timoshenko & Goodier (Theory of Elasticity, §41) / Frocht: the closed-form σx, σy, τxy."""
    d = 2.0 * radius
    r1 = x * x + (radius - y) ** 2
    r2 = x * x + (radius + y) ** 2
    k = 2.0 * load / np.pi
    sx = -k * ((radius - y) * x * x / r1**2 + (radius + y) * x * x / r2**2 - 1.0 / d)
    sy = -k * ((radius - y) ** 3 / r1**2 + (radius + y) ** 3 / r2**2 - 1.0 / d)
    txy = k * ((radius - y) ** 2 * x / r1**2 - (radius + y) ** 2 * x / r2**2)
    return np.sqrt((sx - sy) ** 2 + 4.0 * txy**2), np.sqrt(r1), np.sqrt(r2)


def diametral_disk(radius=0.49, load=3.7, angle=0.61, centre=(1.3, 1.1), box=(2.6, 2.3)):
    """One disk in a walled frame, compressed by ``load`` along the diameter at ``angle``."""
    n = np.array([np.cos(angle), np.sin(angle)])
    c = np.array(centre)
    walls = WallContacts(i=[0, 0], point=[c + radius * n, c - radius * n], force=[-load * n, load * n])
    return Packing(box=box, positions=[c], radii=[radius], periodic=False, wall_contacts=walls)


def test_brazilian_disk_closed_form():
    radius, load, angle, ppu = 0.49, 3.7, 0.61, 200.0
    packing = diametral_disk(radius, load, angle)
    ds = pe.stress_difference(packing, ppu)
    rows, cols = np.indices(ds.shape)
    x = (cols + 0.5) / ppu - 1.3
    y = (rows + 0.5) / ppu - 1.1
    # rotate into the frame whose y axis is the loaded diameter
    u = np.cos(angle) * x + np.sin(angle) * y
    v = -np.sin(angle) * x + np.cos(angle) * y
    inside = x * x + y * y < radius**2
    exact, r1, r2 = brazilian_delta_sigma(-v, u, radius, load)
    away = inside & (np.minimum(r1, r2) > 0.05 * radius)
    assert away.sum() > 20000
    rel = np.abs(ds[away] - exact[away]) / exact[away]
    assert rel.max() <= 1e-12
    assert np.all(ds[~inside] == 0.0)
    # the centre: Δσ = 8P/(πd), the classic calibration value
    assert brazilian_delta_sigma(np.array(0.0), np.array(0.0), radius, load)[0] == pytest.approx(8 * load / (np.pi * 2 * radius), rel=1e-14)


def test_dark_field_intensity_and_bright_field_complement():
    packing = diametral_disk()
    ppu, f_sigma = 60.0, 2.0
    ds = pe.stress_difference(packing, ppu)
    dark = pe.render(packing, ppu, f_sigma)
    bright = pe.render(packing, ppu, f_sigma, bright_field=True)
    inside = pe.pixel_owners(packing, ppu) >= 0
    np.testing.assert_allclose(dark[inside], np.sin(np.pi * ds[inside] / f_sigma) ** 2, rtol=0, atol=1e-15)
    np.testing.assert_allclose(dark + bright, 1.0, rtol=0, atol=1e-15)
    assert np.all(dark[~inside] == 0) and np.all(bright[~inside] == 1)


def test_pixel_convention_rows_along_plus_y():
    # a disk centred on pixel (r, c) = (5, 20) of a 40 x 60 image at ppu 10
    ppu = 10.0
    packing = Packing(box=(6.0, 4.0), positions=[[2.05, 0.55]], radii=[0.32], periodic=False)
    owner = pe.pixel_owners(packing, ppu)
    assert owner.shape == (40, 60)
    rows, cols = np.nonzero(owner == 0)
    assert rows.mean() == pytest.approx(5.0) and cols.mean() == pytest.approx(20.0)
    # pixel centres within 3.2 px of the disk's: 37 of them, rows 2..8 (low rows = low y)
    assert rows.size == 37 and rows.min() == 2 and rows.max() == 8 and cols.min() == 17


def periodic_pair(shift=(0.0, 0.0)):
    """Two touching disks straddling the corner of a periodic box, pushed together."""
    box = np.array([3.0, 2.5])
    x0 = np.array([0.1, 0.2]) + shift
    n = np.array([np.cos(2.5), np.sin(2.5)])
    x1 = x0 + (0.35 + 0.49 - 0.01) * n
    contacts = Contacts(i=[0], j=[1], force=[-1.5 * n + 0.3 * np.array([-n[1], n[0]])])
    return Packing(box=tuple(box), positions=[x0, x1], radii=[0.35, 0.49], contacts=contacts)


def test_periodic_wrap_is_a_pixel_roll():
    ppu = 40.0  # Lx·ppu = 120, Ly·ppu = 100: the wrap is exact
    base = pe.render(periodic_pair(), ppu, 1.0, psf_sigma=1.3)
    moved = pe.render(periodic_pair((7 / ppu, 11 / ppu)), ppu, 1.0, psf_sigma=1.3)
    np.testing.assert_allclose(moved, np.roll(base, (11, 7), axis=(0, 1)), rtol=0, atol=1e-9)
    # the disk across the corner shows on all four sides
    owner = pe.pixel_owners(periodic_pair(), ppu)
    assert (owner[0] >= 0).any() and (owner[-1] >= 0).any() and (owner[:, 0] >= 0).any() and (owner[:, -1] >= 0).any()


def test_inexact_wrap_is_announced():
    with pytest.warns(UserWarning, match="not an integer"):
        pe.render(periodic_pair(), 40.3, 1.0)


def test_psf_preserves_light_and_noise_is_seeded_and_clipped():
    packing = periodic_pair()
    sharp = pe.render(packing, 40.0, 1.0)
    blurred = pe.render(packing, 40.0, 1.0, psf_sigma=2.0)
    assert blurred.sum() == pytest.approx(sharp.sum(), rel=1e-12)  # periodic blur conserves the total
    assert np.abs(blurred - sharp).max() > 0.05
    a = pe.render(packing, 40.0, 1.0, noise=0.02, seed=3)
    b = pe.render(packing, 40.0, 1.0, noise=0.02, seed=3)
    c = pe.render(packing, 40.0, 1.0, noise=0.02, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.min() >= 0 and a.max() <= 1
    inside = sharp > 0.1
    assert np.std((a - sharp)[inside & (sharp < 0.9)]) == pytest.approx(0.02, rel=0.1)


def test_supersample_converges_to_the_area_average():
    packing = diametral_disk(load=1.0)
    coarse = pe.render(packing, 30.0, 1.0, supersample=3)
    fine = pe.render(packing, 90.0, 1.0)
    np.testing.assert_allclose(coarse, fine.reshape(coarse.shape[0], 3, coarse.shape[1], 3).mean(axis=(1, 3)),
                               rtol=0, atol=1e-12)


@pytest.mark.parametrize("kwargs, field", [
    ({"f_sigma": 0.0}, "f_sigma"), ({"f_sigma": -1.0}, "f_sigma"), ({"pixels_per_unit": 0}, "pixels_per_unit"),
    ({"psf_sigma": -1.0}, "psf_sigma"), ({"noise": float("nan")}, "noise"), ({"supersample": 0}, "supersample"),
])
def test_render_bad_input_is_one_line(kwargs, field):
    args = {"pixels_per_unit": 40.0, "f_sigma": 1.0, **kwargs}
    with pytest.raises(JamstressError, match=f"^{field} = ") as err:
        pe.render(periodic_pair(), **args)
    assert "\n" not in str(err.value)


# --------------------------------------------------------------------------------------- G²


def test_gradient_squared_of_a_ramp_is_half_the_squared_gradient():
    rows, cols = np.indices((7, 9), dtype=float)
    a, b = 0.03, -0.02
    g2 = pe.gradient_squared(a * cols + b * rows)
    # (g_h²/4 + g_v²/4 + g_d1²/8 + g_d2²/8)/4 with g_h = 2a, g_v = 2b, g_d = 2(a ∓ b)
    np.testing.assert_allclose(g2[1:-1, 1:-1], 0.5 * (a * a + b * b), rtol=1e-12)
    assert np.all(g2[0] == 0) and np.all(g2[:, -1] == 0)


def test_g2_calibration_inverts_itself_and_rises_with_the_load():
    cal = pe.calibrate_g2(0.49, 60.0, 1.0, max_fringes=1.5, points=12)
    assert cal.rising == 12 and cal.g2[0] == 0.0
    assert np.all(np.diff(cal.g2) > 0)
    load = 0.5 * (cal.forces[4] + cal.forces[5])
    disk = diametral_disk(load=load, box=(1.2, 1.2), centre=(0.6, 0.6))
    g2 = pe.disk_g2(pe.render(disk, 60.0, 1.0), disk, 60.0)
    assert cal.force(g2)[0] == pytest.approx(load, rel=0.02)


def test_image_shape_must_match_the_box():
    disk = diametral_disk()
    with pytest.raises(JamstressError, match=r"^image = 'array of shape \(10, 10\)': the box"):
        pe.disk_g2(np.zeros((10, 10)), disk, 60.0)


# --------------------------------------------------------------------------------------- inversion

DATA = __import__("pathlib").Path(__file__).parent / "data"


def centre_fringes(packing, f_sigma=1.0):
    """Fringe order Δσ/f_σ at every disk's centre from the packing's own forces."""
    from jamstress.photoelastic import _kernels as K

    loads = pe.rim_loads(packing)
    return np.array([K.stress_difference_at(0.0, 0.0, loads.offsets, loads.forces, loads.start[i], loads.start[i + 1])
                     for i in range(packing.n)]) / f_sigma


def round_trip_errors(packing, solution):
    f = packing.contacts.force
    g = solution.packing.contacts.force
    mag = np.hypot(f[:, 0], f[:, 1])
    err = np.hypot(*(g - f).T)
    return mag, err


def test_round_trip_on_a_relaxed_packing():
    # N = 64 relaxed at P = 72 (benchmarks/photo_packings.py); 40 px per small diameter, densest disk at
    # 1.5 fringes, a modelled 1 px PSF and 2 % noise; every 2nd pixel fitted to keep the test short
    packing = Packing.load(DATA / "photo_packing_n64.h5")
    assert packing.metadata["compression"]["pressure"] == pytest.approx(72, rel=0.01)
    ppu = round(packing.box[0] * 40 / 0.7) / packing.box[0]
    f_sigma = centre_fringes(packing).max() / 1.5
    image = pe.render(packing, ppu, f_sigma, psf_sigma=1.0, noise=0.02, seed=5)
    blind = packing.replace(contacts=Contacts(i=packing.contacts.i, j=packing.contacts.j))  # forces withheld
    sol = pe.solve(image, blind, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=1.0, pixel_stride=2)
    mag, err = round_trip_errors(packing, sol)
    assert np.mean(err <= 0.05 * (mag + 0.4 * mag.mean())) >= 0.95
    big = mag > mag.mean()
    assert np.median(err[big] / mag[big]) <= 0.01
    # the two sides of a contact agree, and the residual is the noise
    assert np.median(sol.mismatch) < 0.02
    fitted = np.isfinite(sol.residual)
    assert np.median(sol.residual[fitted]) == pytest.approx(0.02, rel=0.15)


def test_refinement_puts_a_disk_on_a_wrong_branch_back_from_its_neighbours():
    # a disk fitted on a wrong fringe branch (LM started at 2.5 x its true loads) stands out by its
    # rms residual; the refinement refits it from its neighbours' forces and recovers the truth
    import dataclasses

    from jamstress.photoelastic import inversion as inv

    packing = Packing.load(DATA / "photo_packing_n64.h5")
    ppu = round(packing.box[0] * 40 / 0.7) / packing.box[0]
    f_sigma = centre_fringes(packing).max() / 1.5
    image = pe.render(packing, ppu, f_sigma, psf_sigma=1.0, noise=0.02, seed=5)
    opts = inv.SolveOptions(pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=1.0, pixel_stride=2)
    problems = inv._disk_problems(image, packing, opts, pe.pixel_owners(packing, ppu), None)
    fits = [inv.fit_disk(p, opts) for p in problems]
    loads = pe.rim_loads(packing)
    d = int(np.argmax(np.diff(loads.start)))  # the disk with the most contacts
    true = loads.forces[loads.start[d]:loads.start[d + 1]]
    x = np.empty(2 * len(true))
    x[0::2] = 2.5 * np.einsum("kd,kd->k", true, problems[d].basis[:, 0])
    x[1::2] = 2.5 * np.einsum("kd,kd->k", true, problems[d].basis[:, 1])
    wrong = inv.fit_disk(dataclasses.replace(problems[d], starts=[x]), opts)
    assert np.abs(wrong.forces - true).max() > 0.3 * np.abs(true).max()  # really on another branch
    assert wrong.rms > 3 * np.median([f.rms for f in fits if np.isfinite(f.rms)])
    fits[d] = wrong
    fixed, stats = inv._refine(packing, problems, fits, opts, 1, 8)
    assert stats["replaced"] >= 1
    assert np.abs(fixed[d].forces - true).max() < 0.02 * np.abs(true).max()
    assert fixed[d].rms < 1.2 * np.median([f.rms for f in fits if np.isfinite(f.rms)])
    assert fixed[d].cpu_seconds > wrong.cpu_seconds  # the refit's time is counted
    # a refit never raises a disk's cost
    assert all(a.cost <= b.cost for a, b in zip(fixed, fits))


def test_solve_is_the_function_and_inversion_the_module():
    import types

    assert callable(pe.solve) and isinstance(pe.inversion, types.ModuleType)
    assert pe.solve is pe.inversion.solve


def test_solve_does_not_depend_on_the_worker_count():
    packing = Packing.load(DATA / "photo_packing_n64.h5")
    ppu = round(packing.box[0] * 30 / 0.7) / packing.box[0]
    f_sigma = centre_fringes(packing).max()
    image = pe.render(packing, ppu, f_sigma)
    one = pe.solve(image, packing, pixels_per_unit=ppu, f_sigma=f_sigma, starts=1)
    two = pe.solve(image, packing, pixels_per_unit=ppu, f_sigma=f_sigma, starts=1, workers=2, chunk=16)
    assert np.array_equal(one.packing.contacts.force, two.packing.contacts.force)


def test_solve_bad_input_is_one_line():
    packing = Packing.load(DATA / "photo_packing_n64.h5")
    ppu = 20.0
    image = np.zeros(pe.image_shape(packing, ppu))
    for kwargs, pattern in [({"f_sigma": 0.0}, "^f_sigma = 0.0: "), ({"f_sigma": 1.0, "workers": 0}, "^workers = 0: ")]:
        with pytest.raises(JamstressError, match=pattern):
            pe.solve(image, packing, pixels_per_unit=ppu, **kwargs)
    with pytest.raises(JamstressError, match=r"^image = 'array of shape \(5, 7\)'"):
        pe.solve(np.zeros((5, 7)), packing, pixels_per_unit=ppu, f_sigma=1.0)
    disk = diametral_disk(centre=(0.3, 1.1))  # radius 0.49 reaches past x = 0
    with pytest.raises(JamstressError, match=r"^positions\[0\] = .*reaches \d+ px outside"):
        pe.solve(np.zeros(pe.image_shape(disk, 50.0)), disk, pixels_per_unit=50.0, f_sigma=1.0)


# --------------------------------------------------------------------------------------- CLI and files


def test_cli_render_solve_analyze(tmp_path):
    from typer.testing import CliRunner

    from jamstress.cli import app

    runner = CliRunner()
    src = DATA / "photo_packing_n64.h5"
    packing = Packing.load(src)
    ppu = round(packing.box[0] * 30 / 0.7) / packing.box[0]
    f_sigma = centre_fringes(packing).max()
    png = tmp_path / "image.png"
    res = runner.invoke(app, ["photoelastic", "render", str(src), "-o", str(png), "--ppu", str(float(ppu)),
                              "--f-sigma", str(float(f_sigma)), "--bits", "16"])
    assert res.exit_code == 0, res.output
    image = pe.read_image(png)
    np.testing.assert_allclose(image, pe.render(packing, ppu, f_sigma), atol=0.5 / 65535 + 1e-12)
    out = tmp_path / "solved.h5"
    res = runner.invoke(app, ["photoelastic", "solve", str(png), "--packing", str(src), "--ppu", str(float(ppu)),
                              "--f-sigma", str(float(f_sigma)), "-o", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    solved = Packing.load(out)
    mag, err = round_trip_errors(packing, type("S", (), {"packing": solved}))
    assert np.median(err / mag) < 0.02  # 30 px per small diameter, 16-bit quantised, no noise
    res = runner.invoke(app, ["analyze", str(out), "-o", str(tmp_path / "a.h5"), "--n-max", "8", "--n-bins", "4"])
    assert res.exit_code == 0, res.output
    assert "V_τ,sum ∝ R^" in res.output  # the walled frame's summary line, with the window sums' growth
    # bad input: one line, exit status 2, no file
    for args, text in [(["photoelastic", "solve", str(tmp_path / "none.png"), "--packing", str(src), "--ppu", "5",
                         "--f-sigma", "1", "-o", str(tmp_path / "x.h5")], "no such image file"),
                       (["photoelastic", "solve", str(src), "--packing", str(src), "--ppu", "5", "--f-sigma", "1",
                         "-o", str(tmp_path / "x.h5")], "not a readable image"),
                       (["photoelastic", "solve", str(png), "--packing", str(src), "--ppu", "5", "--f-sigma", "1",
                         "-o", str(tmp_path / "x.h5")], "image = "),
                       (["photoelastic", "render", str(src), "-o", str(tmp_path / "y.png"), "--ppu", "5",
                         "--f-sigma", "-2"], "f_sigma = -2.0")]:
        res = runner.invoke(app, args)
        assert res.exit_code == 2 and text in res.output and res.output.count("\n") == 1, res.output
    assert not (tmp_path / "x.h5").exists() and not (tmp_path / "y.png").exists()


def test_read_image_channels_and_orientation(tmp_path):
    import imageio.v3 as iio

    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[0, :, 1] = 255  # top row of the picture, green
    iio.imwrite(tmp_path / "c.png", rgb)
    green = pe.read_image(tmp_path / "c.png", channel=1)
    assert green.shape == (4, 5) and np.all(green[-1] == 1.0) and np.all(green[:-1] == 0.0)  # top = largest y
    with pytest.raises(JamstressError, match="colour picture with 3 channels"):
        pe.read_image(tmp_path / "c.png")
    with pytest.raises(JamstressError, match="^channel = 3: "):
        pe.read_image(tmp_path / "c.png", channel=3)


@pytest.mark.validation
def test_round_trip_issue_criteria_at_200_disks():
    # issue 17: >= 150 disks relaxed at P = 72, 100 px per small diameter, densest disk at 1.5 fringes,
    # 1 px PSF (modelled), 2 % noise: >= 95 % of contacts within 0.05 (|F| + 0.4 <|F|>), median relative
    # error <= 1 % above the mean force (benchmarks/photo_roundtrip.py prints the same numbers)
    packing = Packing.load(DATA / "photo_packing_n200.h5")
    assert packing.n >= 150 and packing.metadata["compression"]["pressure"] == pytest.approx(72, rel=0.01)
    ppu = round(packing.box[0] * 100 / 0.7) / packing.box[0]
    f_sigma = centre_fringes(packing).max() / 1.5
    image = pe.render(packing, ppu, f_sigma, psf_sigma=1.0, noise=0.02, seed=1)
    blind = packing.replace(contacts=Contacts(i=packing.contacts.i, j=packing.contacts.j))
    sol = pe.solve(image, blind, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=1.0, workers=2)
    mag, err = round_trip_errors(packing, sol)
    assert np.mean(err <= 0.05 * (mag + 0.4 * mag.mean())) >= 0.95
    big = mag > mag.mean()
    assert np.median(err[big] / mag[big]) <= 0.01


@pytest.mark.validation
def test_round_trip_at_three_fringes_with_the_refinement():
    # beyond the issue's 1.5 fringes: the densest disk at 3 fringes (median disk 0.84), where the
    # scan alone leaves disks on wrong fringe branches (A 91 % with the old coarse scan, 97 % with the
    # fine one); the neighbour refinement brings every contact back (benchmarks/photo_roundtrip.py)
    packing = Packing.load(DATA / "photo_packing_n200.h5")
    ppu = round(packing.box[0] * 100 / 0.7) / packing.box[0]
    f_sigma = centre_fringes(packing).max() / 3.0
    image = pe.render(packing, ppu, f_sigma, psf_sigma=1.0, noise=0.02, seed=1)
    blind = packing.replace(contacts=Contacts(i=packing.contacts.i, j=packing.contacts.j))
    sol = pe.solve(image, blind, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=1.0)
    mag, err = round_trip_errors(packing, sol)
    assert np.mean(err <= 0.05 * (mag + 0.4 * mag.mean())) >= 0.99
    big = mag > mag.mean()
    assert np.median(err[big] / mag[big]) <= 0.01
    assert sol.info["refine"]["replaced"] > 0
    assert np.nanmax(sol.residual) < 0.03  # no disk left with unmatched fringes
