"""Packing construction, random initial states, HDF5 files and bad input."""

import os
import warnings

import h5py
import numpy as np
import pytest
from conftest import overlapping_packing

import jamstress as js
import naive


def test_default_masses_and_inertia_are_2d_disks():
    p = js.Packing(box=(10, 10), positions=[[1, 1], [5, 5]], radii=[0.35, 0.49])
    np.testing.assert_allclose(p.masses, np.pi * np.array([0.35, 0.49]) ** 2, rtol=1e-15)
    np.testing.assert_allclose(p.inertia, 0.5 * p.masses * p.radii**2, rtol=1e-15)
    s = js.Packing(box=(10, 10), positions=[[1, 1], [5, 5]], radii=[0.35, 0.49], convention="sphere", density=2.0)
    np.testing.assert_allclose(s.masses, 2.0 * 4 / 3 * np.pi * s.radii**3, rtol=1e-15)
    np.testing.assert_allclose(s.inertia, 0.4 * s.masses * s.radii**2, rtol=1e-15)


def test_positions_are_wrapped_into_the_box():
    p = js.Packing(box=(10, 8), positions=[[-1, 9], [21, -0.5]], radii=[0.4, 0.4])
    np.testing.assert_allclose(p.positions, [[9, 1], [1, 7.5]])


@pytest.mark.parametrize("n, phi", [(1000, 0.3), (2000, 0.05), (500, 0.5)])
def test_random_packing_has_no_contact_and_requested_density(n, phi):
    p = js.Packing.random(n=n, packing_fraction=phi, seed=3)
    assert p.n == n
    assert abs(p.packing_fraction - phi) < 1e-12
    assert np.sum(p.radii == 0.35) == n // 2 and np.sum(p.radii == 0.49) == n - n // 2
    d = naive.min_image(p.positions[:, None, :] - p.positions[None, :, :], p.box)
    dist = np.hypot(d[..., 0], d[..., 1]) + np.eye(n) * 1e9
    assert np.all(dist > p.radii[:, None] + p.radii[None, :])
    sim = js.Simulation(p, js.HertzMindlin(), dt=2e-4)
    assert len(sim.contacts) == 0 and np.all(sim.forces == 0)


def test_random_packing_is_reproducible():
    a = js.Packing.random(n=300, packing_fraction=0.4, seed=9)
    b = js.Packing.random(n=300, packing_fraction=0.4, seed=9)
    c = js.Packing.random(n=300, packing_fraction=0.4, seed=10)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.radii, b.radii)
    assert not np.array_equal(a.positions, c.positions)


def test_random_packing_too_dense_is_a_clear_error():
    with pytest.raises(js.JamstressError, match="packing_fraction = 0.8"):
        js.Packing.random(n=200, packing_fraction=0.8, seed=1, max_attempts_per_particle=50)


@pytest.mark.parametrize("kwargs, field", [
    (dict(positions=[[np.nan, 1], [2, 2]]), r"positions\[0, 0\] = nan"),
    (dict(positions=[[np.inf, 1], [2, 2]]), r"positions\[0, 0\] = inf"),
    (dict(radii=[0.4, -0.1]), r"radii\[1\] = -0.1"),
    (dict(radii=[0.4, 0.0]), r"radii\[1\] = 0.0"),
    # a length mismatch names both arrays and both lengths
    (dict(radii=[0.4, 0.4, 0.4]), r"positions, radii = 'lengths 2, 3': expected one entry per particle in each"),
    (dict(velocities=[[0, 0]]), r"velocities, radii = 'lengths 1, 2'"),
    (dict(omegas=[0, 0, 0]), r"omegas, radii = 'lengths 3, 2'"),
    (dict(box=(1.5, 10)), r"box = \(1.5, 10.0\): smaller than two largest diameters"),
    (dict(box=(-1, 10)), r"box = \(-1.0, 10.0\): box lengths must be positive"),
    (dict(masses=[1.0, 0.0]), r"masses\[1\] = 0.0"),
    (dict(convention="cube"), r"convention = 'cube'"),
    (dict(contacts=js.Contacts(i=[0], j=[5])), r"contacts.j\[0\] = 5"),
])
def test_bad_packing_input_is_a_one_line_error(kwargs, field):
    base = dict(box=(10, 10), positions=[[1, 1], [5, 5]], radii=[0.4, 0.4])
    base.update(kwargs)
    with pytest.raises(js.JamstressError, match=field) as err:
        js.Packing(**base)
    assert "\n" not in str(err.value)


def test_contact_length_mismatch_names_both_arrays():
    with pytest.raises(js.JamstressError, match=r"^contacts.force, contacts.i = 'lengths 2, 1': expected one entry per "
                       r"contact in each$"):
        js.Contacts(i=[0], j=[1], force=[[1.0, 0.0], [0.0, 1.0]])


@pytest.mark.parametrize("kwargs, field", [
    (dict(kn=-1.0), "kn = -1.0"), (dict(mu=float("nan")), "mu = nan"), (dict(lever_arm="middle"), "lever_arm = 'middle'"),
    (dict(gamma_t=-2.0), "gamma_t = -2.0"), (dict(tangential_damping=2), "tangential_damping = 2"),
])
def test_bad_model_parameters(kwargs, field):
    with pytest.raises(js.JamstressError, match=field):
        js.HertzMindlin(**kwargs)


def test_lammps_null_defaults_and_dampflag():
    m = js.HertzMindlin(kn=7.0, gamma_n=4.0)
    assert m.effective_kt == 2.0 and m.effective_gamma_t == 2.0
    assert js.HertzMindlin(kn=7.0, gamma_n=4.0, gamma_t=3.0, tangential_damping=False).effective_gamma_t == 0.0
    assert m.lammps_pair_commands() == ["pair_style gran/hertz/history 7.0 NULL 4.0 NULL 0.5 1", "pair_coeff * *"]


def test_time_step_beyond_stability_bound_warns():
    p = js.Packing.random(n=50, packing_fraction=0.3, seed=1)
    with pytest.warns(RuntimeWarning, match="dt = 0.01: above"):
        js.Simulation(p, js.HertzMindlin(kn=2e5), dt=1e-2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        js.Simulation(p, js.HertzMindlin(kn=2e5), dt=2e-4)
    with pytest.raises(js.JamstressError, match="dt = -1"):
        js.Simulation(p, js.HertzMindlin(), dt=-1)


def test_hdf5_round_trip_is_exact(tmp_path):
    p = overlapping_packing(n=100, seed=2)
    model = js.HertzMindlin(kn=1e5, mu=0.3, lever_arm="contact")
    sim = js.Simulation(p, model, dt=5e-5, check_dt=False)
    sim.run(200)
    q = sim.packing
    path = q.save(tmp_path / "p.h5", model=model, metadata={"protocol": "test", "seed": 2})
    r = js.Packing.load(path)
    for name in ("positions", "radii", "masses", "inertia", "velocities", "omegas", "ids"):
        assert np.array_equal(getattr(q, name), getattr(r, name)), name
    assert r.box == q.box
    for name in ("i", "j", "force", "spring"):
        assert np.array_equal(getattr(q.contacts, name), getattr(r.contacts, name)), name
    assert len(r.contacts) > 50
    assert r.metadata["protocol"] == "test"
    from jamstress.h5 import load_model

    assert js.HertzMindlin.from_dict(load_model(path)) == model
    with h5py.File(path) as f:
        assert f.attrs["format"] == "jamstress" and f.attrs["schema_version"] == 1
        assert f.attrs["jamstress_version"] == js.__version__


def test_springs_of_a_loaded_packing_seed_the_history(tmp_path):
    """A new Simulation from a saved packing continues with the saved springs (not zeros)."""
    p = overlapping_packing(n=100, seed=6)
    model = js.HertzMindlin(kn=2e5, gamma_n=50.0, mu=0.5)
    sim = js.Simulation(p, model, dt=5e-5, check_dt=False)
    sim.run(300)
    sim.packing.save(tmp_path / "p.h5")
    again = js.Simulation(js.Packing.load(tmp_path / "p.h5"), model, dt=5e-5, check_dt=False)
    a = {(i, j): s for i, j, s in zip(sim.contacts.i, sim.contacts.j, sim.contacts.spring)}
    b = {(i, j): s for i, j, s in zip(again.contacts.i, again.contacts.j, again.contacts.spring)}
    assert set(a) == set(b)
    # the setup call (no history increment) only applies the Coulomb rescale to sliding contacts
    unchanged = sum(np.array_equal(a[k], b[k]) for k in a)
    assert unchanged > 0.5 * len(a)


def test_truncated_and_foreign_files_fail_clearly(tmp_path):
    p = overlapping_packing(n=50, seed=1)
    path = p.save(tmp_path / "p.h5")
    data = path.read_bytes()
    (tmp_path / "cut.h5").write_bytes(data[: len(data) // 2])
    with pytest.raises(js.JamstressError, match="cut.h5: not a readable HDF5 file"):
        js.Packing.load(tmp_path / "cut.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(js.JamstressError, match="other.h5: not a jamstress file"):
        js.Packing.load(tmp_path / "other.h5")
    with h5py.File(path, "a") as f:
        del f["packing/radii"]
    with pytest.raises(js.JamstressError, match="missing dataset /packing/radii"):
        js.Packing.load(path)
    with pytest.raises(js.JamstressError, match="no such file"):
        js.Packing.load(tmp_path / "absent.h5")


def test_failed_save_leaves_existing_file_intact(tmp_path):
    p = overlapping_packing(n=50, seed=1)
    path = p.save(tmp_path / "p.h5")
    before = path.read_bytes()
    with pytest.raises(js.JamstressError, match="metadata"):
        p.save(path, metadata={"bad": object()})
    assert path.read_bytes() == before
    assert [f for f in os.listdir(tmp_path) if f != "p.h5"] == []


def test_walled_frame_packing_round_trip(tmp_path):
    walls = js.WallContacts(i=[0], point=[[0.0, 1.0]], force=[[2.5, 0.1]])
    p = js.Packing(box=(10, 10), positions=[[0.4, 1], [5, 5]], radii=[0.4, 0.4], periodic=False, wall_contacts=walls)
    assert np.array_equal(p.positions, [[0.4, 1], [5, 5]])
    r = js.Packing.load(p.save(tmp_path / "w.h5"))
    assert r.periodic is False and np.array_equal(r.wall_contacts.force, walls.force)
    with pytest.raises(js.JamstressError, match=r"positions\[1\] = \(11.0, 5.0\): outside the frame"):
        js.Packing(box=(10, 10), positions=[[0.4, 1], [11, 5]], radii=[0.4, 0.4], periodic=False)
    sim = js.Simulation(p, js.HertzMindlin(), dt=1e-4)  # a walled frame runs inside its walls (tests/test_walls.py)
    assert sim.walled and np.array_equal(sim.box, p.box) and not sim.packing.periodic


def test_spatial_sort_is_a_relabelling(tmp_path):
    """Renumbering along cells keeps every particle (by id) and every contact, with the same forces."""
    p = overlapping_packing(n=120, seed=9)
    sim = js.Simulation(p, js.HertzMindlin(), dt=5e-5, check_dt=False)
    sim.run(20)
    q = sim.packing
    perm = np.random.default_rng(0).permutation(q.n)  # random labels, then sort them back along cells
    inv = np.argsort(perm)
    q = q.replace(positions=q.positions[perm], radii=q.radii[perm], velocities=q.velocities[perm],
                  omegas=q.omegas[perm], masses=q.masses[perm], inertia=q.inertia[perm], ids=q.ids[perm],
                  contacts=js.Contacts(i=inv[q.contacts.i], j=inv[q.contacts.j], force=q.contacts.force,
                                       spring=q.contacts.spring))
    s = q.spatially_sorted()
    by_id, q_by_id = np.argsort(s.ids), np.argsort(q.ids)
    assert np.array_equal(s.positions[by_id], q.positions[q_by_id]) and np.array_equal(s.radii[by_id], q.radii[q_by_id])
    pairs_q = {(int(q.ids[i]), int(q.ids[j])): tuple(f) for i, j, f in zip(q.contacts.i, q.contacts.j, q.contacts.force)}
    pairs_s = {(int(s.ids[i]), int(s.ids[j])): tuple(f) for i, j, f in zip(s.contacts.i, s.contacts.j, s.contacts.force)}
    assert pairs_q == pairs_s
    # neighbours are close in index after sorting
    c = js.Simulation(s, js.HertzMindlin(), dt=5e-5, check_dt=False).contacts
    c0 = js.Simulation(q, js.HertzMindlin(), dt=5e-5, check_dt=False).contacts
    assert np.median(np.abs(c.i - c.j)) < 0.5 * np.median(np.abs(c0.i - c0.j))
