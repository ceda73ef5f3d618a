"""Walled frames in the engine (``Packing(periodic=False)``): flat walls as LAMMPS ``fix wall/gran hertz/history``
(the live parity is in test_lammps_parity.py), their bits, checkpoints, compression and shear inside walls."""

import functools
import math

import h5py
import numba
import numpy as np
import pytest

import jamstress as js
from jamstress.contact_law import LEVER_LAMMPS, LEVER_SEED, hertz_mindlin_wall
from jamstress.errors import JamstressError
from jamstress.stress import box_stress, wall_stress

MODEL = js.HertzMindlin(mu=0.5)


def _gas_frame(n=40, seed=4, speed=0.2) -> js.Packing:
    """A dilute walled frame: every disk at least 1.2 from the walls, slow random velocities and spins."""
    rng = np.random.default_rng(seed)
    p = js.Packing.random(n=n, packing_fraction=0.3, seed=seed)
    frame = (p.box[0] + 2.4, p.box[1] + 2.4)
    return js.Packing(box=frame, positions=p.positions + 1.2, radii=p.radii, periodic=False,
                      velocities=speed * rng.normal(size=(n, 2)), omegas=speed * rng.normal(size=n))


def _engine_positions(sim) -> np.ndarray:
    out = np.empty_like(sim.engine_state.pos)
    out[sim.engine_order] = sim.engine_state.pos
    return out


def test_walls_that_nobody_touches_leave_the_periodic_engines_bits():
    """The walled step (pair pass, wall pass, kick: unfused) gives the fused periodic kernels' bits when no disk
    meets a wall: the same disks in the same padded box, periodic, step for step; and threads change nothing."""
    frame = _gas_frame()
    walled = js.Simulation(frame, MODEL, 1e-4)
    periodic = js.Simulation(js.Packing(box=tuple(walled.engine_state.box), positions=_engine_positions(walled),
                                        radii=frame.radii, velocities=frame.velocities, omegas=frame.omegas),
                             MODEL, 1e-4)
    for _ in range(5):
        walled.run(400)
        periodic.run(400)
        assert len(walled.wall_contacts) == 0
        assert np.array_equal(_engine_positions(walled), _engine_positions(periodic))
        assert np.array_equal(walled.velocities, periodic.velocities)
        assert np.array_equal(walled.omegas, periodic.omegas)
    assert len(walled.contacts) > 0 or walled.rebuilds > 0  # the gas collided or moved past its skin
    if numba.config.NUMBA_NUM_THREADS >= 2:
        threaded = js.Simulation(frame, MODEL, 1e-4, threads=2)
        threaded.run(2000)
        assert np.array_equal(_engine_positions(threaded), _engine_positions(walled))


def test_a_disk_thrown_at_a_wall_bounces_and_slides_within_the_coulomb_bound():
    """One disk, spinning, thrown obliquely at the y = 0 wall: it bounces back (the wall's normal force), its
    spin changes (the tangential force), every step obeys |F_t| ≤ μ |F_n|, and some steps slide."""
    r = 0.5
    disk = js.Packing(box=(10.0, 10.0), positions=[[5.0, r + 0.05]], radii=[r], velocities=[[0.5, -1.0]],
                      omegas=[3.0], periodic=False)
    sim = js.Simulation(disk, MODEL, 1e-4)
    sliding = touching = 0
    omega0 = sim.omegas[0]
    for _ in range(3000):
        sim.run(1)
        w = sim.wall_contacts
        if len(w):
            touching += 1
            fn, ft = w.force[0, 1], w.force[0, 0]
            # |F_n|: the damping makes it attractive as the disk leaves (gran/hertz/history has no limit_damping)
            assert abs(ft) <= MODEL.mu * abs(fn) * (1 + 1e-12)
            sliding += abs(ft) >= MODEL.mu * abs(fn) * (1 - 1e-9)
    assert touching > 10 and sliding > 0
    assert sim.velocities[0, 1] > 0.0  # bounced
    assert sim.omegas[0] != omega0


@pytest.mark.parametrize("lever", [LEVER_LAMMPS, LEVER_SEED])
def test_the_wall_law_keeps_a_sliding_spring_on_the_coulomb_cap(lever):
    """After a capped step the stored spring reproduces the capped force: −√(δR)(k_t ξ + m γ_t v_tr) has
    magnitude μ F_n (the pair law's rescale; LAMMPS 2025.7.22's wall leaves ξ short by √(δR)). The torque is
    −arm × F_t with arm R (LAMMPS) or the centre–wall distance r (the contact point on the wall)."""
    kn, kt, gn, gt, mu, dt, radius, mass = 2e5, 2e5 * 2 / 7, 50.0, 25.0, 0.5, 1e-4, 0.4, 0.5
    dy = 0.39  # centre above its foot on a y = lo wall: δ = 0.01
    vx, vy, w = 0.3, -0.2, 1.5
    touching, fx, fy, torque, sx, sy = hertz_mindlin_wall(0.0, dy, vx, vy, w, radius, mass, 0.05, 0.0,
                                                          kn, kt, gn, gt, mu, lever, dt, True)
    assert touching
    assert math.isclose(abs(fx), mu * fy, rel_tol=1e-12)  # it slid
    arm = radius if lever == LEVER_LAMMPS else dy
    poly = math.sqrt((radius - dy) * radius)
    slip = vx + dy * (arm * w / dy)  # v_t + ω arm: the slip velocity along x at the contact point
    trial = -poly * (kt * sx + mass * gt * slip)
    assert math.isclose(trial, fx, rel_tol=1e-12) and abs(sy) < 1e-15 * abs(sx)
    assert math.isclose(torque, -arm * (-fx), rel_tol=1e-12)  # τ_z = (foot − centre) × F = (−arm ŷ) × F_x x̂


@functools.lru_cache(maxsize=None)
def _compressed_in_walls(n=64, seed=2):
    """Biaxial compression: a dilute walled frame compressed inside its walls to P = 10 (about 10 s)."""
    p = js.Packing.random(n=n, packing_fraction=0.6, seed=seed)
    frame = js.Packing(box=p.box, positions=p.positions, radii=p.radii, periodic=False)
    return js.compress(frame, MODEL, strain_step=2e-3, target_pressure=10.0)


def test_compressing_inside_walls_balances_every_disk_against_pairs_and_walls(tmp_path):
    result = _compressed_in_walls()
    q = result.packing
    assert not q.periodic and len(q.wall_contacts) > 5
    assert result.summary["relaxed"] and abs(result.summary["pressure"] - 10.0) < 0.2
    # each disk's net force (pairs + walls) vanishes to the tolerance; the walls' forces sum to ≈ 0 (no body force)
    net = js.stress.net_forces(q)
    np.add.at(net, q.wall_contacts.i, q.wall_contacts.force)
    assert np.abs(net).max() < 1e-6
    assert np.abs(q.wall_contacts.force.sum(axis=0)).max() < 1e-5 * np.abs(q.wall_contacts.force).sum()
    # the reported pressure is −½ tr of the frame's stress, pairs and walls
    sigma = box_stress(q) + wall_stress(q)
    assert math.isclose(-0.5 * np.trace(sigma), result.summary["pressure"], rel_tol=1e-9)
    # and the frame goes back into a Simulation as it came out, its wall springs included: the same forces
    again = js.Simulation(q, MODEL, 1e-4)
    assert np.array_equal(again.positions, q.positions) and len(again.wall_contacts) == len(q.wall_contacts)
    assert np.any(q.wall_contacts.spring != 0.0)
    assert np.allclose(again.wall_contacts.force, q.wall_contacts.force, rtol=0, atol=1e-8)  # as the pairs: 2e-10
    assert np.abs(again.forces).max() < 1e-6
    # so does a saved and loaded one; switching friction on afresh zeroes the wall springs with the pair springs
    q.save(tmp_path / "frame.h5")
    loaded = js.Simulation(js.Packing.load(tmp_path / "frame.h5"), MODEL, 1e-4)
    assert np.array_equal(loaded.wall_contacts.spring, again.wall_contacts.spring)
    loaded.set_model(MODEL, reset_springs=True)
    assert not np.any(loaded.engine_state.walls.spring) and not np.any(loaded.engine_state.pairs.spring)
    # a file written before wall springs were kept reads them as zeros; two springs for one disk's wall are refused
    with h5py.File(tmp_path / "frame.h5", "a") as f:
        del f["packing/wall_contacts/spring"]
    assert not np.any(js.Packing.load(tmp_path / "frame.h5").wall_contacts.spring)
    w = q.wall_contacts
    twice = q.replace(wall_contacts=js.WallContacts(i=np.r_[w.i, w.i[:1]], point=np.r_[w.point, w.point[:1]],
                                                    force=np.r_[w.force, w.force[:1]],
                                                    spring=np.r_[w.spring, w.spring[:1] + 1e-6]))
    with pytest.raises(JamstressError, match=r"^wall_contacts.spring\[\d+\] = .*has two springs"):
        js.Simulation(twice, MODEL, 1e-4)


def test_shearing_inside_walls_keeps_the_area_and_loads_the_compressed_axis(tmp_path):
    start = _compressed_in_walls().packing
    result = js.shear(start, MODEL, strain_step=1e-3, max_strain=0.01, force_tol=1e-5)
    log = result.log
    assert not result.packing.periodic and len(result.packing.wall_contacts) > 5
    assert math.isclose(result.packing.area, start.area, rel_tol=1e-12)
    assert result.packing.box[0] > start.box[0] and result.packing.box[1] < start.box[1]
    assert log["deviatoric_stress"][-1] > log["deviatoric_stress"][0] + 1.0
    assert np.all(np.asarray(log["energy_drop"]) >= -1e-9)
    # a kill and resume of a walled shear: the checkpoint keeps the walls' springs and planes
    ckpt = tmp_path / "walled.ckpt.h5"
    settings = js.ShearSettings(strain_step=1e-3, max_strain=0.01, force_tol=1e-5)
    assert js.Shearer(start, MODEL, settings, checkpoint=ckpt).run(stop_after_cycles=4) is None
    resumed = js.resume_shear(ckpt)
    assert np.array_equal(resumed.packing.positions, result.packing.positions)
    assert np.array_equal(resumed.log["pressure"], log["pressure"])


def test_a_disk_in_a_corner_held_by_two_walls_is_no_rattler():
    r = 0.5
    cornered = js.Packing(box=(6.0, 6.0), positions=[[r - 0.005, r - 0.005]], radii=[r], periodic=False)
    summary = js.Simulation(cornered, MODEL, 1e-4).contact_summary()
    assert summary["wall_contacts"] == 2 and summary["contacts"] == 0
    assert summary["rattler_fraction"] == 0.0 and summary["z_mechanical"] == 2.0
    assert summary["pressure"] > 0


def test_walled_frames_refuse_what_the_walls_do_not_have():
    frame = _gas_frame()
    restitution = js.HertzMindlin(damping="coeff_restitution", restitution=0.3)
    with pytest.raises(JamstressError, match="model.damping"):
        js.Simulation(frame, restitution, 1e-4)
    with pytest.raises(JamstressError, match="model.damping"):
        js.Simulation(frame, MODEL, 1e-4).set_model(restitution)
    with pytest.raises(JamstressError, match="hold_pressure"):
        js.shear(frame, MODEL, hold_pressure=10.0)
    with pytest.raises(JamstressError, match="hold_pressure"):
        js.Shearer(frame, MODEL, js.ShearSettings(hold_pressure=10.0))
    with pytest.raises(JamstressError, match="^frame = "):
        js.Simulation(frame, MODEL, 1e-4).deform(1.0, 2 * frame.radii.max() / frame.box[1])
    far = frame.replace(wall_contacts=js.WallContacts(i=[0], point=[[0.0, frame.positions[0, 1]]], force=[[1.0, 0.0]],
                                                      spring=[[0.0, 1e-3]]))
    with pytest.raises(JamstressError, match=r"^wall_contacts.spring\[0\] = .*does not touch the nearer wall"):
        js.Simulation(far, MODEL, 1e-4)
    with pytest.raises(JamstressError, match=r"^packing.box = .*wider than the largest diameter"):
        js.Simulation(frame.replace(box=(frame.box[0], 1.5 * frame.radii.max()), positions=[[1.0, 0.5]] * frame.n),
                      MODEL, 1e-4)
    for backend in ("lammps", "cuda"):  # refused before anything starts, without LAMMPS or a GPU here
        with pytest.raises(JamstressError, match=f"^packing.periodic = False: needs walls, which the {backend}"):
            js.compress(frame, MODEL, backend=backend)


def test_a_walled_random_start_is_the_periodic_one_padded_by_the_largest_radius():
    periodic = js.Packing.random(n=60, packing_fraction=0.4, seed=3)
    walled = js.Packing.random(n=60, packing_fraction=0.4, seed=3, walled=True)
    pad = periodic.radii.max()
    assert not walled.periodic and np.array_equal(walled.radii, periodic.radii)
    assert np.array_equal(walled.positions, periodic.positions + pad)
    assert walled.box == (periodic.box[0] + 2 * pad, periodic.box[1] + 2 * pad)
    gap = np.minimum(walled.positions, np.asarray(walled.box) - walled.positions) - walled.radii[:, None]
    assert gap.min() > 0  # no disk touches a wall


def test_the_command_line_compresses_inside_walls_and_shears_by_them(tmp_path):
    from typer.testing import CliRunner

    from jamstress.cli import app
    from jamstress.h5 import load_model

    runner = CliRunner()
    packed, sheared = tmp_path / "frame.h5", tmp_path / "sheared.h5"
    done = runner.invoke(app, ["compress", "--walls", "--n", "48", "--phi0", "0.5", "--strain-step", "2e-3",
                               "--target-pressure", "2", "--mu", "0.5", "--force-tol", "1e-5", "--out", str(packed), "--quiet"])
    assert done.exit_code == 0, done.output
    frame = js.Packing.load(packed)
    assert not frame.periodic and len(frame.wall_contacts) > 0
    assert abs(frame.metadata["compression"]["pressure"] - 2.0) <= 0.02
    done = runner.invoke(app, ["shear", str(packed), "--max-strain", "0.0039", "--strain-step", "1e-3",
                               "--force-tol", "1e-5", "--out", str(sheared), "--quiet"])
    assert done.exit_code == 0, done.output
    after = js.Packing.load(sheared)
    assert not after.periodic and math.isclose(after.area, frame.area, rel_tol=1e-12)
    assert math.isclose(math.log(after.box[0] / frame.box[0]), 4 * math.log(1.001), rel_tol=1e-9)  # 4 cycles
    # an imported frame holds no model: --model gives it one, as a run file's [model] table
    bare, toml = tmp_path / "bare.h5", tmp_path / "model.toml"
    frame.save(bare)
    toml.write_text("[model]\nmu = 0.5\n")
    done = runner.invoke(app, ["shear", str(bare), "--max-strain", "0.0019", "--strain-step", "1e-3", "--quiet",
                               "--out", str(tmp_path / "bare_sheared.h5")])
    assert done.exit_code != 0 and "holds no model: give one with --model" in done.output
    no_table = tmp_path / "no_model.toml"
    no_table.write_text('out = "x.h5"\n')
    done = runner.invoke(app, ["shear", str(bare), "--quiet", "--model", str(no_table),
                               "--out", str(tmp_path / "bare_sheared.h5")])
    assert done.exit_code != 0 and "has no [model] table" in done.output
    done = runner.invoke(app, ["shear", str(bare), "--max-strain", "0.0019", "--strain-step", "1e-3", "--quiet",
                               "--force-tol", "1e-5", "--model", str(toml), "--out", str(tmp_path / "bare_sheared.h5")])
    assert done.exit_code == 0, done.output
    assert js.HertzMindlin.from_dict(load_model(tmp_path / "bare_sheared.h5")).mu == 0.5
    refused = runner.invoke(app, ["compress", "--walls", "--n", "48", "--backend", "lammps", "--quiet",
                                  "--out", str(tmp_path / "x.h5")])
    assert refused.exit_code != 0 and "packing.periodic = False" in refused.output
    assert len(refused.output.strip().splitlines()) == 1 and not (tmp_path / "x.h5").exists()
