"""Quasi-static pure shear (jamstress.shearing): the deformation against LAMMPS fix deform, the protocol's
bookkeeping, the stress convention, the elastic energy, kill -9 and resume bit for bit, one-line errors."""

import functools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import jamstress as js
from interrupted_runs import assert_same_result, kill_at_checkpoint_cycle
from jamstress.shearing import affine_bulk_modulus, elastic_energy

JAMSTRESS = str(Path(sys.executable).parent / "jamstress")
MODEL = js.HertzMindlin(mu=0.5)


@functools.lru_cache(maxsize=None)
def _compressed(n: int = 48, seed: int = 2) -> js.CompressionResult:
    """A small frictional packing at P = 10, relaxed to 1e-7 (about 3 s)."""
    return js.compress(js.Packing.random(n=n, packing_fraction=0.6, seed=seed), MODEL, strain_step=2e-3,
                       target_pressure=10.0)


def test_pure_shear_keeps_the_area_logs_the_strain_and_loads_the_compressed_axis():
    start = _compressed().packing
    r = js.shear(start, MODEL, strain_step=1e-3, max_strain=0.01)
    log, s = r.log, r.summary
    cycles = math.ceil(0.01 / math.log1p(1e-3) - 1e-9)
    assert s["cycles"] == cycles == len(log["cycle"]) - 1 and log["cycle"][0] == 0  # row 0: the start
    np.testing.assert_allclose(log["strain"], np.arange(cycles + 1) * math.log1p(1e-3), rtol=1e-15)
    np.testing.assert_allclose(np.prod(r.packing.box), np.prod(start.box), rtol=1e-13)  # constant area
    np.testing.assert_allclose(r.packing.box[0] / start.box[0], math.exp(log["strain"][-1]), rtol=1e-12)
    assert np.all(log["converged"]) and s["relaxed"] and np.all(log["max_force"][1:] < 1e-7)
    # x stretched, y compressed: y carries more of the load, (σxx − σyy)/2 of the tension-positive σ̄ grows
    assert log["deviatoric_stress"][-1] > log["deviatoric_stress"][0] + 0.1 * log["pressure"][0]
    sigma = js.stress.box_stress(r.packing)
    np.testing.assert_allclose(s["deviatoric_stress"], 0.5 * (sigma[0, 0] - sigma[1, 1]), rtol=1e-12)
    np.testing.assert_allclose(s["pressure"], js.stress.pressure(r.packing), rtol=1e-12)
    assert np.all(log["md_steps"][1:] > 1) and log["energy_drop"][0] == 0.0
    assert r.packing.metadata["shear"]["strain"] == s["strain"]


def test_elastic_energy_of_two_disks_is_hertz_plus_the_mindlin_spring():
    """Two disks of radii 0.5 and 0.7 overlapping by δ with a spring ξ: (2/5) k_n √R* δ^{5/2} + ½ k_t √(R*δ)|ξ|²."""
    delta, xi = 0.01, np.array([[0.0, 2e-3]])
    p = js.Packing(box=(10.0, 10.0), positions=np.array([[3.0, 5.0], [3.0 + 1.2 - delta, 5.0]]),
                   radii=np.array([0.5, 0.7]),
                   contacts=js.Contacts(i=np.array([0]), j=np.array([1]), force=np.zeros((1, 2)), spring=xi))
    model = js.HertzMindlin(kn=2e5, kt=5e4)
    reff = 0.5 * 0.7 / 1.2
    want = 0.4 * 2e5 * math.sqrt(reff) * delta**2.5 + 0.5 * 5e4 * math.sqrt(reff * delta) * 4e-6
    assert elastic_energy(p, model) == pytest.approx(want, rel=1e-12)


def test_holding_the_pressure_rescales_the_area_and_keeps_every_cycle_within_the_tolerance():
    start = _compressed().packing
    p0 = js.stress.pressure(start)
    r = js.shear(start, MODEL, strain_step=1e-3, max_strain=0.01, hold_pressure=p0, pressure_tolerance=0.01)
    log, s = r.log, r.summary
    assert np.all(np.abs(log["pressure"][1:] - p0) <= 0.01 * p0) and s["relaxed"]
    at_constant_area = js.shear(start, MODEL, strain_step=1e-3, max_strain=0.01)
    assert abs(at_constant_area.summary["pressure"] - p0) > 0.01 * p0  # the shear alone moves P out of the band
    assert s["pressure_tries"] > 0 and s["hold_pressure"] == p0
    assert not np.isclose(np.prod(r.packing.box), np.prod(start.box), rtol=1e-6)  # the area moved
    (lx, ly), (lx0, ly0) = r.packing.box, start.box
    np.testing.assert_allclose(0.5 * math.log(lx / ly * ly0 / lx0), s["strain"], rtol=1e-12)  # γ: rescales keep it
    with pytest.warns(RuntimeWarning, match="final state not relaxed"):
        capped = js.shear(start, MODEL, strain_step=1e-3, max_strain=0.002, max_relax_steps=1, hold_pressure=p0,
                          pressure_tolerance=0.99)  # in the band without a rescale: the capped relaxation is logged
    assert capped.summary["pressure_tries"] == 0 and not np.any(capped.log["converged"][1:])


def test_the_affine_bulk_modulus_is_the_derivative_of_the_hertz_pressure_under_affine_compression():
    p = _compressed().packing
    model = MODEL
    c = p.contacts

    def normal_pressure(eps):  # every length × (1 − ε): (1/2A) Σ k_n √R* δ^{3/2} d at the scaled positions
        scale = 1.0 - eps
        d = js.geometry.minimum_image((p.positions[c.i] - p.positions[c.j]) * scale, np.asarray(p.box) * scale)
        dist = np.hypot(d[:, 0], d[:, 1])
        ri, rj = p.radii[c.i], p.radii[c.j]
        delta = np.maximum(ri + rj - dist, 0.0)
        force = model.kn * np.sqrt(ri * rj / (ri + rj)) * delta**1.5
        return np.sum(force * dist) / (2.0 * np.prod(p.box) * scale**2)

    h = 1e-7
    numeric = (normal_pressure(h) - normal_pressure(-h)) / (2 * h)
    assert affine_bulk_modulus(p, model, normal_pressure(0.0)) == pytest.approx(numeric, rel=1e-6)


@pytest.mark.lammps
def test_the_deformation_matches_lammps_fix_deform_x_scale_y_scale_remap_x():
    """fix deform 1 x scale 1.01 y scale 1/1.01 remap x over 400 steps (the box changes at the end of each step)
    on a dense frictional packing: the numba engine's run(1) + deform(L(s)/L(s−1)) gives LAMMPS' positions,
    within 1e-9 of the box, at every 50th step (8 cycles of 50 steps)."""
    lammps_runner = pytest.importorskip("lammps_runner")
    if not lammps_runner.lammps_available():
        pytest.skip("LAMMPS (pip install lammps mpich) is not available")
    p = js.Packing.random(n=120, packing_fraction=0.5, seed=7)
    f = math.sqrt(0.5 / 0.84)
    start = js.Packing(box=(p.box[0] * f, p.box[1] * f), positions=p.positions * f, radii=p.radii)
    model = js.HertzMindlin(lever_arm="lammps")
    dt, steps, every, skin, scale = 2e-4, 400, 50, 0.1, (1.01, 1.0 / 1.01)
    ref = lammps_runner.run_lammps(start.box, start.positions, start.radii, pair_commands=model.lammps_pair_commands(),
                                   dt=dt, n_steps=steps, every=every, skin=skin, deform_scale=scale)
    sim = js.Simulation(start.replace(masses=ref["masses"], inertia=None), model, dt, skin=skin)
    box0 = np.array(start.box)

    def length(s):
        return box0 * (1.0 + (np.array(scale) - 1.0) * s / steps)

    worst = 0.0
    for s in range(1, steps + 1):
        sim.run(1)
        fx, fy = length(s) / length(s - 1)
        sim.deform(float(fx), float(fy))
        if s % every == 0:
            k = s // every
            np.testing.assert_allclose(sim.box, ref["box_hi"][k] - ref["box_lo"][k], rtol=1e-14)
            got = js.geometry.minimum_image(sim.positions - (ref["positions"][k] - ref["box_lo"][k]), sim.box)
            worst = max(worst, float(np.abs(got).max() / sim.box.max()))
    print("max position difference / box", worst)
    assert 0.0 < worst <= 1e-9  # not zero: two engines' rounding
    assert sim.contact_summary()["z"] > 3  # contacts all along


SHEAR_RUN = ["--max-strain", "0.02", "--strain-step", "1e-3", "--force-tol", "1e-5", "--checkpoint-every", "0", "--quiet"]


@pytest.mark.parametrize("hold", [(), ("--hold-pressure", "10")], ids=["constant-area", "constant-pressure"])
def test_kill_9_of_a_shear_run_then_resume_gives_the_uninterrupted_bits(tmp_path, hold):
    start = tmp_path / "packing.h5"
    _compressed().save(start)
    run = [*SHEAR_RUN, *hold]
    whole = tmp_path / "whole.h5"
    subprocess.run([JAMSTRESS, "shear", str(start), "-o", str(whole), *run], check=True, capture_output=True)
    out = tmp_path / "part.h5"
    ckpt = Path(f"{out}.ckpt.h5")
    proc = subprocess.Popen([JAMSTRESS, "shear", str(start), "-o", str(out), *run], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    kill_at_checkpoint_cycle(proc, ckpt, 10, timeout=300)
    assert not out.exists()
    subprocess.run([JAMSTRESS, "shear", str(start), "-o", str(out), *run, "--resume"], check=True,
                   capture_output=True)
    assert_same_result(whole, out, js.read_shear_log)
    assert not ckpt.exists()
    if hold:  # the rescales happened, and their count survived the kill
        summary = js.Packing.load(out).metadata["shear"]
        assert summary["pressure_tries"] > 0 and summary["hold_pressure"] == 10.0
        assert summary["pressure_tries"] == js.Packing.load(whole).metadata["shear"]["pressure_tries"]


def test_bad_input_is_one_line(tmp_path):
    start = _compressed().packing
    with pytest.raises(js.JamstressError, match=r"^strain_step = 0\.5") as err:
        js.shear(start, MODEL, strain_step=0.5)
    assert "\n" not in str(err.value)
    with pytest.raises(js.JamstressError, match="^backend = 'cuda': shear runs on the numba backend only"):
        js.Shearer(start, MODEL, js.ShearSettings(), backend="cuda")
    ckpt = tmp_path / "c.h5"
    assert js.Compressor(js.Packing.random(n=16, packing_fraction=0.5, seed=1), MODEL, js.CompressSettings(),
                         checkpoint=ckpt).run(stop_after_cycles=1) is None
    with pytest.raises(js.JamstressError, match="the checkpoint of a compress run, not of a shear run"):
        js.resume_shear(ckpt)
    res = subprocess.run([JAMSTRESS, "shear", str(tmp_path / "missing.h5"), "--quiet"], capture_output=True, text=True)
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0 and "no such file" in res.stderr
