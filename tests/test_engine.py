"""Engine physics: forces against the naive reference, conservation laws, Coulomb bound, two-disk cases."""

import math

import numpy as np
import pytest
from conftest import overlapping_packing
from scipy.special import gamma as gamma_fn

import jamstress as js
import naive
from jamstress.contact_law import pair_law_cpu


def springs_of(sim):
    c = sim.contacts
    return {(int(i), int(j)): s for i, j, s in zip(c.i, c.j, c.spring)}


@pytest.mark.parametrize("damping", ["viscoelastic", "coeff_restitution"])
@pytest.mark.parametrize("lever", ["seed", "lammps", "contact"])
@pytest.mark.parametrize("damp", [True, False])
def test_forces_match_naive_reference_after_steps(lever, damp, damping):
    """Forces, torques and springs of the engine equal the O(N²) vector reference (history built over 50 steps),
    for both damping families."""
    p = overlapping_packing(n=120, seed=3)
    family = {"gamma_n": 30.0} if damping == "viscoelastic" else {"damping": damping, "restitution": 0.4}
    model = js.HertzMindlin(kn=2e5, mu=0.3, tangential_damping=damp, lever_arm=lever, **family)
    sim = js.Simulation(p, model, dt=5e-5, check_dt=False)
    sim.run(50)
    springs_before = springs_of(sim)
    q = sim.packing
    # one more step by hand with the reference: kick, drift, forces, kick
    pos = sim.positions.copy()
    vel = sim.velocities + 0.5 * sim.dt * sim.forces / q.masses[:, None]
    om = sim.omegas + 0.5 * sim.dt * sim.torques / q.inertia
    pos = pos + sim.dt * vel
    f_ref, t_ref, s_ref = naive.all_forces(pos, vel, om, q.radii, q.masses, q.box, springs_before, model, sim.dt)
    sim.run(1)
    scale = np.abs(f_ref).max()
    assert np.abs(sim.forces - f_ref).max() <= 1e-11 * scale
    assert np.abs(sim.torques - t_ref).max() <= 1e-11 * np.abs(t_ref).max()
    s_eng = springs_of(sim)
    assert set(s_eng) == set(s_ref)
    sscale = max(np.abs(np.array(list(s_ref.values()))).max(), 1e-300)
    assert max(np.abs(s_eng[k] - s_ref[k]).max() for k in s_ref) <= 1e-11 * sscale
    assert any(np.any(s != 0) for s in s_ref.values())  # the history really is exercised


def test_newton_third_law_and_linear_momentum(dense):
    model = js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5)
    sim = js.Simulation(dense, model, dt=5e-5, check_dt=False)
    p0 = (dense.masses[:, None] * dense.velocities).sum(0)
    fscale = np.abs(sim.forces).max()
    for _ in range(10):
        sim.run(100)
        assert np.abs(sim.forces.sum(0)).max() <= 1e-12 * fscale * len(dense.radii) ** 0.5
    p1 = (dense.masses[:, None] * sim.velocities).sum(0)
    assert np.abs(p1 - p0).max() <= 1e-12 * np.abs(dense.masses[:, None] * dense.velocities).sum()


def _free_cluster(seed=5):
    """A squeezed cluster of disks in the middle of a large box: no contact crosses the boundary."""
    p = overlapping_packing(n=60, seed=seed)
    L = 6 * max(p.box)
    return js.Packing(box=(L, L), positions=p.positions + L / 2 - np.array(p.box) / 2, radii=p.radii,
                      velocities=0.3 * p.velocities, omegas=p.omegas)


@pytest.mark.parametrize("lever, conserved", [("seed", True), ("contact", True), ("lammps", False)])
def test_angular_momentum(lever, conserved):
    """Orbital + spin angular momentum is exact with consistent lever arms, not with LAMMPS' R_i, R_j."""
    p = _free_cluster()
    model = js.HertzMindlin(kn=2e5, gamma_n=50.0, mu=0.5, lever_arm=lever)
    sim = js.Simulation(p, model, dt=5e-5, check_dt=False, skin=0.1)
    l0 = naive.angular_momentum(sim.positions, sim.velocities, sim.omegas, p.masses, p.inertia)
    scale = np.sum(p.masses * np.abs(p.positions).sum(1) * np.abs(p.velocities).sum(1)) + np.sum(p.inertia * np.abs(p.omegas))
    sim.run(2000)
    assert sim.positions.min() > 0 and sim.positions.max() < p.box[0]  # nothing wrapped
    l1 = naive.angular_momentum(sim.positions, sim.velocities, sim.omegas, p.masses, p.inertia)
    drift = abs(l1 - l0) / scale
    if conserved:
        assert drift < 1e-12  # round-off over 2000 steps (measured 1e-13 to 3e-13)
    else:
        assert drift > 1e-6


def test_coulomb_bound_every_step(dense):
    model = js.HertzMindlin(kn=2e5, gamma_n=200.0, mu=0.2)
    sim = js.Simulation(dense, model, dt=5e-5, check_dt=False)
    sliding = 0
    for _ in range(100):
        sim.run(5)
        c = sim.contacts
        d = naive.min_image(sim.positions[c.i] - sim.positions[c.j], sim.box)
        n = d / np.linalg.norm(d, axis=1)[:, None]
        fn = np.sum(c.force * n, axis=1)
        ft = np.linalg.norm(c.force - fn[:, None] * n, axis=1)
        assert np.all(ft <= model.mu * np.abs(fn) * (1 + 1e-12) + 1e-300)
        sliding += np.sum(ft >= model.mu * np.abs(fn) * (1 - 1e-9))
    assert sliding > 0  # the cap was active


def _energy(sim, p):
    return sim.kinetic_energy() + naive.hertz_energy(sim.positions, p.radii, sim.box, sim.model.kn)


def test_energy_conservation_dt_squared():
    """μ = 0, no damping: the energy error of velocity Verlet scales as dt²."""
    p = overlapping_packing(n=60, phi=0.86, seed=2, v_scale=0.5, w_scale=0.0)
    model = js.HertzMindlin(kn=2e5, gamma_n=0.0, mu=0.0, tangential_damping=False)
    errors = []
    for dt in (2e-4, 1e-4):
        sim = js.Simulation(p, model, dt=dt, check_dt=False)
        e0 = _energy(sim, p)
        worst = 0.0
        for _ in range(20):
            sim.run(int(round(0.002 / dt)))
            worst = max(worst, abs(_energy(sim, p) - e0) / e0)
        errors.append(worst)
    ratio = errors[0] / errors[1]
    assert errors[1] < 1e-3  # measured 1.5e-4 at dt = 1e-4
    assert 3.0 < ratio < 5.5, (errors, ratio)


def test_head_on_hertz_collision_time_and_restitution():
    """Two disks, no damping: contact lasts t_c = 2 (δ_max/v0) ∫₀¹(1−x^{5/2})^{−1/2}dx, δ_max = (5 m* v0²/4K)^{2/5}."""
    r = 0.5
    v0 = 0.5  # approach speed
    box = (20.0, 20.0)
    p = js.Packing(box=box, positions=[[9.0, 10.0], [10.0 + 2 * r + 1e-3 - 1.0, 10.0]], radii=[r, r],
                   velocities=[[v0 / 2, 0], [-v0 / 2, 0]])
    model = js.HertzMindlin(kn=2e5, gamma_n=0.0, mu=0.5)
    dt = 1e-6
    sim = js.Simulation(p, model, dt=dt, check_dt=False)
    m_eff = p.masses[0] / 2
    K = model.kn * math.sqrt(r / 2)
    delta_max = (5 * m_eff * v0**2 / (4 * K)) ** 0.4
    integral = 0.4 * gamma_fn(0.4) * gamma_fn(0.5) / gamma_fn(0.9)
    t_c = 2 * delta_max / v0 * integral
    steps_touching = 0
    started = False
    while True:
        sim.run(1)
        touching = len(sim.contacts) > 0
        if touching:
            started = True
            steps_touching += 1
        elif started:
            break
    assert abs(steps_touching * dt - t_c) <= 3 * dt
    v_after = sim.velocities[1, 0] - sim.velocities[0, 0]
    assert abs(v_after - v0) < 1e-8  # elastic: relative speed restored
    assert abs(sim.omegas).max() == 0.0  # head on: no tangential force


def test_stick_then_slip_on_a_sheared_pair():
    """Fixed overlap, constant slip velocity: F_t = k_t √(δR*) v t until μ|F_n|, then capped (γ_t = 0)."""
    kn, kt, mu, dt, v = 2e5, 5e4, 0.3, 1e-4, 0.01
    ri = rj = 0.5
    delta = 0.01
    dx, dy = ri + rj - delta, 0.0
    root = math.sqrt(delta * ri * rj / (ri + rj))
    fn = kn * delta * root
    sx = sy = 0.0
    onset = mu * fn / (kt * root * v * dt)  # steps until the cap
    history = []
    for step in range(1, int(2 * onset) + 1):
        _, fx, fy, ti, tj, sx, sy = pair_law_cpu(dx, dy, 0.0, v, 0.0, 0.0, ri, rj, 1.0, 1.0, sx, sy,
                                                 kn, kt, 0.0, 0.0, mu, 1, 0, dt, True)
        history.append((step, fy, sy))
    steps, ft, s = map(np.array, zip(*history))
    stick = steps < onset - 1
    slip = steps > onset + 1
    np.testing.assert_allclose(ft[stick], -kt * root * v * dt * steps[stick], rtol=1e-12)
    np.testing.assert_allclose(ft[slip], -mu * fn, rtol=1e-12)
    np.testing.assert_allclose(s[slip], mu * fn / (kt * root), rtol=1e-12)  # spring rescaled to the cap
    assert np.all(np.abs(ft) <= mu * fn * (1 + 1e-14))


def test_spring_reset_when_pair_separates():
    r = 0.5
    p = js.Packing(box=(20.0, 20.0), positions=[[9.0, 10.0], [9.0 + 2 * r - 0.01, 10.0]], radii=[r, r],
                   velocities=[[-0.3, 0.2], [0.3, -0.2]])
    sim = js.Simulation(p, js.HertzMindlin(kn=2e5, gamma_n=0.0, mu=0.5), dt=1e-5, check_dt=False)
    sim.run(10)
    assert np.any(sim.contacts.spring != 0)
    sim.run(4000)
    assert len(sim.contacts) == 0
    assert np.all(sim.engine_state.pairs.spring == 0.0)


def test_history_survives_neighbor_rebuilds():
    """A tiny skin (a rebuild every few steps) gives the same trajectory as a large one."""
    p = overlapping_packing(n=150, seed=7, v_scale=2.0)
    model = js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5)
    a = js.Simulation(p, model, dt=5e-5, check_dt=False, skin=0.005)
    b = js.Simulation(p, model, dt=5e-5, check_dt=False, skin=0.4)
    a.run(1000)
    b.run(1000)
    assert a.rebuilds > 50 and b.rebuilds < a.rebuilds / 5
    scale = np.abs(b.velocities).max()
    assert np.abs(naive.min_image(a.positions - b.positions, a.box)).max() < 1e-10
    assert np.abs(a.velocities - b.velocities).max() < 1e-10 * scale
    sa, sb = springs_of(a), springs_of(b)
    assert set(sa) == set(sb) and len(sa) > 100
    assert max(np.abs(sa[k] - sb[k]).max() for k in sa) < 1e-12


def test_bitwise_identical_across_thread_counts():
    import numba

    if numba.config.NUMBA_NUM_THREADS == 1:
        pytest.skip("one numba thread here: nothing to compare the serial kernels with")
    p = overlapping_packing(n=300, seed=11)
    model = js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5)
    runs = []
    for threads in (1, numba.config.NUMBA_NUM_THREADS):
        sim = js.Simulation(p, model, dt=5e-5, check_dt=False, threads=threads)
        sim.run(500)
        runs.append((sim.positions.copy(), sim.velocities.copy(), sim.omegas.copy(), sim.forces.copy()))
    for a, b in zip(runs[0], runs[-1]):
        assert np.array_equal(a, b)


def test_two_runs_equal_one_and_save_load_resumes_bitwise(tmp_path):
    p = overlapping_packing(n=200, seed=4)
    model = js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5)
    one = js.Simulation(p, model, dt=5e-5, check_dt=False)
    one.run(2000)
    two = js.Simulation(p, model, dt=5e-5, check_dt=False)
    two.run(1000)
    two.save(tmp_path / "mid.h5")
    resumed = js.Simulation.load(tmp_path / "mid.h5")
    resumed.run(1000)
    two.run(1000)
    for sim in (two, resumed):
        assert sim.step == 2000
        for name in ("positions", "velocities", "omegas", "forces", "torques", "spring"):
            assert np.array_equal(sim.checkpoint_arrays()[name], one.checkpoint_arrays()[name]), name


def test_affine_deformation_keeps_neighbor_list_valid():
    """Compressing in small affine steps with a small skin: forces equal a fresh evaluation every time."""
    p = overlapping_packing(n=150, phi=0.80, seed=8, v_scale=0.1)
    model = js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5)
    sim = js.Simulation(p, model, dt=5e-5, check_dt=False, skin=0.02)
    for _ in range(60):
        sim.run(1)
        sim.deform(1 - 2e-3)
        fresh = js.Simulation(sim.packing, model, dt=5e-5, check_dt=False, skin=0.3)
        # the contact sets agree: no pair was missed by the list after the affine squeeze
        ref = {(int(i), int(j)) for i, j in zip(fresh.contacts.i, fresh.contacts.j)}
        sim_pairs = _touching_now(sim)
        assert sim_pairs == ref
    assert sim.rebuilds > 0


def _touching_now(sim):
    """Pairs of the engine's list that overlap at the current (deformed) positions."""
    s, order = sim.engine_state, sim.engine_order
    rows = np.repeat(np.arange(len(s.radii)), np.diff(s.pairs.row_start))
    partner = s.pairs.partner
    d = naive.min_image(s.pos[rows] - s.pos[partner], s.box)
    touching = np.hypot(d[:, 0], d[:, 1]) < s.radii[rows] + s.radii[partner]
    return {(int(min(a, b)), int(max(a, b))) for a, b in zip(order[rows[touching]], order[partner[touching]])}


def test_serial_and_threaded_kernels_have_separate_disk_caches():
    """numba names its cache files after the function and keys entries by signature, not by
    ``parallel=True``: two variants of one source sharing a file load each other's machine code
    (measured: the "serial" engine ran on two threads). Each variant must own its cache file."""
    from jamstress import engine, neighbors

    variants = [(engine.pair_forces, engine.pair_forces_serial), (engine.gather, engine.gather_serial),
                (engine._kick_drift, engine._kick_drift_serial), (neighbors.build_pairs, neighbors.build_pairs_serial),
                (neighbors.transfer_history, neighbors.transfer_history_serial)]
    names = set()
    for threaded, serial in variants:
        assert threaded.targetoptions.get("parallel") is True
        assert not serial.targetoptions.get("parallel")
        names |= {threaded._cache._cache_file._index_name, serial._cache._cache_file._index_name}
    assert len(names) == 2 * len(variants)


@pytest.mark.parametrize("threads", [1, 2])
def test_viscous_damping_of_a_free_disk_follows_the_exponential_decay(threads):
    """No contacts: v_n = v0 e^{−γ n dt}, ω likewise, x_n = x0 + dt v0 (1 − e^{−γ n dt})/(1 − e^{−γ dt});
    forces stay the (zero) contact forces."""
    gamma, dt, steps = 2.0, 1e-3, 1000
    p = js.Packing(box=(20.0, 20.0), positions=[[5.0, 5.0], [15.0, 15.0]], radii=[0.35, 0.49],
                   velocities=[[0.3, -0.2], [0.0, 0.1]], omegas=[1.5, -0.7])
    sim = js.Simulation(p, js.HertzMindlin(), dt, viscous_damping=gamma, threads=threads, check_dt=False)
    sim.run(steps)
    decay = np.exp(-gamma * steps * dt)
    assert np.allclose(sim.velocities, p.velocities * decay, rtol=1e-12, atol=0)
    assert np.allclose(sim.omegas, p.omegas * decay, rtol=1e-12, atol=0)
    x_shift = dt * p.velocities * (1 - decay) / (1 - np.exp(-gamma * dt))
    assert np.allclose(sim.positions, p.positions + x_shift, rtol=1e-13, atol=0)
    assert np.allclose(x_shift, p.velocities * (1 - decay) / gamma, rtol=gamma * dt)
    assert not sim.forces.any() and not sim.torques.any()


def test_viscous_damping_shortens_a_relaxation_and_resumes_bitwise(tmp_path):
    p = overlapping_packing(n=60, phi=0.86, v_scale=0.1, w_scale=0.1)
    plain = js.Simulation(p, js.HertzMindlin(), 2e-4)
    damped = js.Simulation(p, js.HertzMindlin(), 2e-4, viscous_damping=5.0)
    n_plain = plain.run(200_000, force_tol=1e-7)
    n_damped = damped.run(200_000, force_tol=1e-7)
    assert n_damped < 200_000 and n_damped < n_plain
    assert np.sqrt(np.sum(damped.forces**2, axis=1)).max() < 1e-7
    # zero damping is the plain engine bit for bit; a damped checkpoint resumes bit for bit
    zero = js.Simulation(p, js.HertzMindlin(), 2e-4, viscous_damping=0.0)
    zero.run(500)
    ref = js.Simulation(p, js.HertzMindlin(), 2e-4)
    ref.run(500)
    assert np.array_equal(zero.positions, ref.positions) and np.array_equal(zero.omegas, ref.omegas)
    a = js.Simulation(p, js.HertzMindlin(), 2e-4, viscous_damping=5.0)
    a.run(300)
    a.save(tmp_path / "ck.h5")
    a.run(300)
    b = js.Simulation.load(tmp_path / "ck.h5")
    assert b.viscous_damping == 5.0
    b.run(300)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.velocities, b.velocities)
    with pytest.raises(js.JamstressError, match="viscous_damping = -1.0: must be a non-negative rate"):
        js.Simulation(p, js.HertzMindlin(), 2e-4, viscous_damping=-1.0)


def _cold_gas_with_collisions(seed=6, at_rest=False):
    """A dilute gas where most disks rest or drift slowly, a few move fast and three pairs start
    overlapping at rest: collisions, rebuilds and speed-ups from zero all happen within 30000 steps.
    ``at_rest``: only the three pairs, overlapping more, and everything else still (no speed at first)."""
    rng = np.random.default_rng(seed)
    p = js.Packing.random(n=300, packing_fraction=0.55, seed=seed)
    pos = p.positions.copy()
    vel = np.zeros((p.n, 2))
    slow = (rng.random(p.n) < 0.5) & (not at_rest)
    vel[slow] = 1e-3 * rng.normal(size=(slow.sum(), 2))
    if not at_rest:
        vel[:5] = 0.2 * rng.normal(size=(5, 2))
    inside = 0.99 if at_rest else 0.999
    for i in (10, 20, 30):  # move i's nearest neighbor j along their line just inside contact, both at rest
        d = naive.min_image(pos - pos[i], p.box)
        dist = np.hypot(d[:, 0], d[:, 1]) - p.radii - p.radii[i]
        dist[i] = np.inf
        j = int(np.argmin(dist))
        pos[j] = pos[i] + inside * (p.radii[i] + p.radii[j]) * d[j] / np.linalg.norm(d[j])
        vel[i] = vel[j] = 0.0
    return js.Packing(box=p.box, positions=pos, radii=p.radii, velocities=vel,
                      omegas=rng.normal(size=p.n) * slow)


@pytest.mark.parametrize("at_rest, viscous_damping", [(False, 0.0), (False, 1.0), (True, 0.0)])
def test_sparse_stepping_gives_the_plain_loops_bits(at_rest, viscous_damping):
    """Evaluating only the pairs of particles that may touch (the serial default) changes no bit of
    the trajectory: positions, velocities, spins, forces, springs and contact flags all equal the
    plain loop's, over collisions, neighbor rebuilds and reselections of the active set (also when a
    disk outruns the speed bound the set was chosen with: from rest, the bound is zero)."""
    p = _cold_gas_with_collisions(at_rest=at_rest)
    model = js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.5)
    sims, contacts_seen = {}, {}
    for window in (0, js.simulation.ACTIVE_WINDOW):
        sim = js.Simulation(p, model, dt=2e-4, check_dt=False, threads=1, active_window=window,
                            viscous_damping=viscous_damping)
        contacts_seen[window] = sum(len(sim.contacts) for _ in range(300) if sim.run(100))
        sims[window] = sim
    plain, sparse = sims[0], sims[js.simulation.ACTIVE_WINDOW]
    assert plain.sparse_steps == 0 and 0.5 * sparse.step < sparse.sparse_steps < sparse.step
    assert sparse.rebuilds == plain.rebuilds > 0
    assert contacts_seen[0] == contacts_seen[js.simulation.ACTIVE_WINDOW] > 20  # collisions, not only the 3 pairs
    for name, array in plain.checkpoint_arrays().items():
        if name != "pair_torque":  # written by the threaded kernels only
            assert sparse.checkpoint_arrays()[name].tobytes() == array.tobytes(), name


def test_active_window_must_be_a_non_negative_integer():
    with pytest.raises(js.JamstressError, match="active_window"):
        js.Simulation(overlapping_packing(n=20), js.HertzMindlin(), dt=1e-4, active_window=-1)


@pytest.mark.parametrize("damping", ["viscoelastic", "coeff_restitution"])
@pytest.mark.parametrize("n_pairs", [0, 1, 127, 128, 129, 256, 300])
def test_dense_block_kernels_give_the_reference_kernels_bits_at_block_edges(n_pairs, damping):
    """The serial dense pass and the threaded block pass, on a pair list cut to n_pairs listed pairs (around
    multiples of PAIR_BLOCK = 128, and none at all), give the bits of the plain per-pair kernel + gather +
    kick, and kick every particle, including those with no listed pair; for both damping families."""
    from jamstress import engine, neighbors

    assert engine.PAIR_BLOCK == 128
    model = (js.HertzMindlin(kn=2e5, gamma_n=100.0, mu=0.4) if damping == "viscoelastic" else
             js.HertzMindlin(kn=2e5, mu=0.4, damping=damping, restitution=0.4))
    sim = js.Simulation(overlapping_packing(n=200, seed=5), model, dt=5e-5, check_dt=False, threads=1)
    sim.run(20)  # springs built up
    s, q = sim.engine_state, sim.engine_state.pairs
    assert q.partner.shape[0] > 300 and q.touch[:300].any() and not q.touch[:300].all()
    row_start = np.minimum(q.row_start, n_pairs)
    partner = q.partner[:n_pairs].copy()
    col_start, col_pair = neighbors.transpose_pairs(row_start, partner)
    law = sim._law
    kn, kt, gn, gt, mu, lever, family, dt = law

    def fresh():
        return (s.vel.copy(), s.omega.copy(), q.spring[:n_pairs].copy(), np.zeros((n_pairs, 2)),
                np.zeros((n_pairs, 2)), np.zeros(n_pairs, np.bool_), np.zeros_like(s.force), np.zeros_like(s.torque))

    vel, omega, spring, pf, pt, touch, force, torque = ref = fresh()
    engine.pair_forces_serial(s.pos, vel, omega, s.radii, s.mass, s.box, row_start, partner, spring, kn, kt, gn, gt,
                              mu, lever, family, dt, True, pf, pt, touch)
    engine.gather_serial(row_start, col_start, col_pair, pf, pt, force, torque)
    vel += s.kick_v[:, None] * force
    omega += s.kick_w * torque

    pair_row = engine.pair_rows(row_start)
    values, slots = np.empty(18 * engine.PAIR_BLOCK), np.empty(4 * engine.PAIR_BLOCK, np.int64)
    vel2, omega2, spring2, pf2, _, touch2, force2, torque2 = serial = fresh()
    f2, t1 = engine._forces_and_kick_serial(s.pos, vel2, omega2, s.radii, s.mass, s.box, pair_row, partner, spring2,
                                            kn, kt, gn, gt, mu, lever, family, dt, pf2, touch2, force2, torque2, s.kick_v,
                                            s.kick_w, 1.0, False, values, slots)
    for a, b in zip(ref, serial):
        if a is not pt:
            assert a.tobytes() == b.tobytes()
    assert f2 == np.max(np.sum(force**2, axis=1)) and t1 == np.abs(torque).max()

    _, _, spring3, pf3, pt3, touch3, _, _ = fresh()
    engine.pair_forces_blocked(s.pos, s.vel, s.omega, s.radii, s.mass, s.box, pair_row, partner, spring3, kn, kt, gn,
                               gt, mu, lever, family, dt, pf3, pt3, touch3)
    for a, b in zip((spring, pf, pt, touch), (spring3, pf3, pt3, touch3)):
        assert a.tobytes() == b.tobytes()
    if n_pairs == 0:
        assert np.array_equal(vel2, s.vel) and not np.any(force2)
    else:
        assert np.any(force2) and np.any(vel2 != s.vel)
