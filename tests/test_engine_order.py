"""The engine's own spatial order: the same physics whatever the input numbering, views in the user's order."""

import numpy as np
import pytest

import jamstress as js


def _dense_moving_packing(n=300, seed=4):
    """A compressed random packing with overlaps, velocities, spins and nonzero springs on its contacts."""
    rng = np.random.default_rng(seed)
    q = js.Packing.random(n=n, packing_fraction=0.6, seed=seed)
    f = np.sqrt(0.6 / 0.87)
    q = q.replace(box=tuple(f * np.asarray(q.box)), positions=f * q.positions,
                  velocities=0.05 * rng.normal(size=(n, 2)), omegas=0.05 * rng.normal(size=n))
    sim = js.Simulation(q, js.HertzMindlin(kn=2e5, gamma_n=500.0, mu=0.5), dt=2e-4, check_dt=False)
    sim.run(300)  # contacts with history
    return sim.packing


def _permuted(p: js.Packing, perm: np.ndarray) -> js.Packing:
    """``p`` with particle k of the result being particle perm[k] of ``p`` (ids, contacts follow)."""
    where = np.empty_like(perm)
    where[perm] = np.arange(perm.shape[0])
    c = p.contacts
    return p.replace(positions=p.positions[perm], radii=p.radii[perm], velocities=p.velocities[perm],
                     omegas=p.omegas[perm], masses=p.masses[perm], inertia=p.inertia[perm], ids=p.ids[perm],
                     contacts=js.Contacts(i=where[c.j], j=where[c.i], force=-c.force, spring=-c.spring))


def _by_id(p: js.Packing, name: str) -> np.ndarray:
    return getattr(p, name)[np.argsort(p.ids)]


def _evolve(p: js.Packing, **options) -> js.Simulation:
    sim = js.Simulation(p, js.HertzMindlin(kn=2e5, gamma_n=500.0, mu=0.5, lever_arm="lammps"), dt=2e-4,
                        check_dt=False, **options)
    sim.run(400)
    sim.deform(0.997)
    sim.run(400)
    return sim


@pytest.mark.parametrize("threads", [1, 2])
def test_two_input_orders_evolve_to_the_same_state_bit_for_bit(threads):
    """A random renumbering of the input changes no bit of the trajectory, id by id: the engine's
    internal order depends on the positions only (measured tolerance: 0)."""
    if threads > js.simulation.numba.config.NUMBA_NUM_THREADS:
        pytest.skip("one numba thread only")
    p = _dense_moving_packing()
    perm = np.random.default_rng(7).permutation(p.n)
    a = _evolve(p, threads=threads).packing
    b = _evolve(_permuted(p, perm), threads=threads).packing
    assert len(a.contacts) > p.n  # a dense, loaded packing
    for name in ("positions", "velocities", "omegas"):
        assert _by_id(a, name).tobytes() == _by_id(b, name).tobytes(), name
    contacts = [{(int(q.ids[i]), int(q.ids[j])): (tuple(fr), tuple(sp)) if q.ids[i] < q.ids[j] else (tuple(-fr), tuple(-sp))
                 for i, j, fr, sp in zip(q.contacts.i, q.contacts.j, q.contacts.force, q.contacts.spring)}
                for q in (a, b)]
    assert {tuple(sorted(k)): v for k, v in contacts[0].items()} == {tuple(sorted(k)): v for k, v in contacts[1].items()}


def test_views_keep_the_users_order_and_the_unsorted_engine_agrees():
    """Views come back in the input's order; against ``sort="off"`` (the input's order inside the engine,
    the engine's bits before it sorted) the state differs only by the rounding of other summation orders."""
    p = _permuted(_dense_moving_packing(), np.random.default_rng(8).permutation(300))
    sorted_sim, plain = _evolve(p), _evolve(p, sort="off")
    assert not np.array_equal(sorted_sim.engine_order, np.arange(p.n))
    assert np.array_equal(plain.engine_order, np.arange(p.n))
    np.testing.assert_allclose(sorted_sim.positions, plain.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(sorted_sim.forces, plain.forces, rtol=0, atol=1e-6 * np.abs(plain.forces).max())
    out = sorted_sim.packing
    assert np.array_equal(out.ids, p.ids) and np.array_equal(out.radii, p.radii)
    c = out.contacts
    assert np.all(c.i < c.j) and np.all(np.diff(c.i * p.n + c.j) > 0)  # sorted by (i, j), in the user's indices
    net = np.zeros((p.n, 2))  # the contacts' forces summed per particle (force on i, its opposite on j)
    np.add.at(net, c.i, c.force)
    np.add.at(net, c.j, -c.force)
    np.testing.assert_allclose(net, sorted_sim.forces, rtol=0, atol=1e-9 * np.abs(sorted_sim.forces).max())


def test_renumbering_keeps_contacts_and_continues_the_physics():
    """``renumber`` permutes the engine arrays and re-forms the pair list: the contacts seen by the user
    are unchanged, and the next steps agree with an unrenumbered run to rounding."""
    p = _dense_moving_packing()
    a = js.Simulation(p, js.HertzMindlin(kn=2e5, gamma_n=500.0, mu=0.5), dt=2e-4, check_dt=False, sort="off")
    b = js.Simulation(p, js.HertzMindlin(kn=2e5, gamma_n=500.0, mu=0.5), dt=2e-4, check_dt=False, sort="off")
    before = b.contacts
    b.renumber()
    assert b.sorts == 1 and not np.array_equal(b.engine_order, np.arange(p.n))
    after = b.contacts
    for name in ("i", "j", "force", "spring"):
        assert np.array_equal(getattr(before, name), getattr(after, name)), name
    a.run(200)
    b.run(200)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.contacts.spring, a.contacts.spring, rtol=0, atol=1e-12)


def test_auto_sort_renumbers_a_mixing_gas_and_resumes_bitwise(tmp_path):
    """In a hot gas the disks mix; ``sort="auto"`` renumbers at a run boundary once pairs have spread,
    and a checkpoint taken before that renumbering resumes to the same bits."""
    rng = np.random.default_rng(5)
    p = js.Packing.random(n=400, packing_fraction=0.4, seed=5)
    p = p.replace(velocities=3.0 * rng.normal(size=(400, 2)))
    model = js.HertzMindlin(kn=2e5, gamma_n=50.0, mu=0.5)
    sim = js.Simulation(p, model, dt=1e-4, check_dt=False, sort="auto")
    sim.run(500)
    sim.save(tmp_path / "c.h5")
    for _ in range(30):
        sim.run(500)
    assert sim.sorts >= 1
    resumed = js.Simulation.load(tmp_path / "c.h5")
    for _ in range(30):
        resumed.run(500)
    assert resumed.sorts == sim.sorts
    for name in ("positions", "velocities", "omegas", "forces"):
        assert getattr(resumed, name).tobytes() == getattr(sim, name).tobytes(), name


def test_sort_must_be_a_known_rule():
    with pytest.raises(js.JamstressError, match="sort"):
        js.Simulation(js.Packing.random(n=20, packing_fraction=0.3, seed=1), js.HertzMindlin(), dt=1e-4, sort="never")
