"""Live agreement with LAMMPS ``gran/hertz/history`` (the viscoelastic family) and ``pair_style granular``
(``hertz``, ``damping coeff_restitution``, ``tangential mindlin``: the restitution family), each with
``nve/sphere disc`` + ``enforce2d``, step by step."""

import numpy as np
import pytest
from conftest import overlapping_packing

import jamstress as js
import naive

lammps_runner = pytest.importorskip("lammps_runner")
pytestmark = pytest.mark.lammps
if not lammps_runner.lammps_available():
    pytest.skip("LAMMPS (pip install lammps mpich) is not available", allow_module_level=True)

CASES = {
    "friction-damped": dict(mu=0.5, gamma_n=40.0),
    "dampflag0": dict(mu=0.3, tangential_damping=False, gamma_n=40.0, kt=6e4),
    "frictionless": dict(mu=0.0, gamma_n=40.0),
    "explicit-gamma-t": dict(mu=0.2, gamma_n=20.0, gamma_t=35.0),
    # pair granular hertz 2e5 e damping coeff_restitution tangential mindlin kt x_gamma_t mu
    "restitution-frictional": dict(mu=0.5, damping="coeff_restitution", restitution=0.3),
    "restitution-x-gamma-t": dict(mu=0.2, damping="coeff_restitution", restitution=0.6, kt=6e4, x_gamma_t=1.3),
    "restitution-undamped-tangent": dict(mu=0.3, damping="coeff_restitution", restitution=0.1,
                                         tangential_damping=False),
    "restitution-frictionless": dict(mu=0.0, damping="coeff_restitution", restitution=0.8),
}
N_STEPS = 2000
DT = 5e-5
FIRST_STEPS = 10  # before chaos amplifies the summation-order round-off: every field to 1e-12
# Beyond them the positions stay within 1e-9 of the box for every case, while velocities, forces and torques
# are held to 1e-7 of their trajectory's scale: a strongly damped restitution packing (e 0.3) amplifies a
# 1e-15 change of one velocity to 7e-10 over 2000 steps on its own (measured, jamstress against itself), and
# LAMMPS sums each particle's pair forces in another order. A wrong formula shows at 1e-3 in the first step.


def _relative(a, b, scale):
    """max|a − b| / scale, with ``scale`` the largest |b| of the whole trajectory (absolute when b is identically
    zero, e.g. torques without friction): a damped system's velocities decay, and round-off relative to them
    would grow only because they do."""
    return np.abs(a - b).max() / (scale if scale > 0 else 1.0)


@pytest.mark.parametrize("case", list(CASES))
def test_trajectory_matches_lammps_step_by_step(case):
    model = js.HertzMindlin(kn=2e5, lever_arm="lammps", **CASES[case])
    mu = model.mu
    p0 = overlapping_packing(n=300, phi=0.86, seed=21, v_scale=1.5, w_scale=3.0)
    ref = lammps_runner.run_lammps(p0.box, p0.positions, p0.radii, p0.velocities, p0.omegas,
                                   pair_commands=model.lammps_pair_commands(), dt=DT, n_steps=N_STEPS, every=1,
                                   skin=0.1)
    # LAMMPS' density/disc masses differ from π r² by an ulp: use its masses so that both integrate the same system
    p = p0.replace(masses=ref["masses"], inertia=None)
    sim = js.Simulation(p, model, dt=DT, skin=0.1, check_dt=False)
    worst = {k: 0.0 for k in ("positions", "velocities", "omegas", "forces", "torques")}
    early = dict(worst)
    scale = {name: np.abs(ref[name]).max() for name in worst}  # of the whole trajectory, once
    contact_sets = set()
    sliding_steps = 0
    for s in range(N_STEPS + 1):
        if s:
            sim.run(1)
        got = {"positions": sim.positions, "velocities": sim.velocities, "omegas": sim.omegas,
               "forces": sim.forces, "torques": sim.torques}
        for name, value in got.items():
            want = ref[name][s]
            if name == "positions":
                err = np.abs(naive.min_image(value - want, sim.box)).max() / max(sim.box)
            else:
                err = _relative(value, want, scale[name])
            worst[name] = max(worst[name], err)
            if s <= FIRST_STEPS:
                early[name] = max(early[name], err)
        if s % 50 == 0:
            c = sim.contacts
            contact_sets.add(frozenset(zip(c.i.tolist(), c.j.tolist())))
            if mu > 0:
                d = naive.min_image(sim.positions[c.i] - sim.positions[c.j], sim.box)
                nrm = d / np.linalg.norm(d, axis=1)[:, None]
                fn = np.sum(c.force * nrm, axis=1)
                ft = np.linalg.norm(c.force - fn[:, None] * nrm, axis=1)
                sliding_steps += int(np.any(ft >= mu * np.abs(fn) * (1 - 1e-9)))
    print(case, {k: f"{v:.2e}" for k, v in worst.items()}, "rebuilds", sim.rebuilds)
    for name, err in early.items():
        assert err <= 1e-12, (name, err, "in the first steps")
    for name, err in worst.items():
        assert err <= (1e-9 if name == "positions" else 1e-7), (name, err)
    assert sim.rebuilds >= 3  # neighbor rebuilds happened
    assert len(contact_sets) > 10  # contacts opened and closed
    if mu > 0:
        assert sliding_steps > 10  # the Coulomb cap was active
    # the virial pressure of LAMMPS equals (1/2A) Σ F_ij·r_ij of the engine's contacts
    c = sim.contacts
    d = naive.min_image(sim.positions[c.i] - sim.positions[c.j], sim.box)
    pressure = np.sum(c.force * d) / (2 * sim.box[0] * sim.box[1])
    assert abs(pressure - ref["pressure_virial"][-1]) <= 1e-9 * abs(pressure)



def _walled_run(mu: float, n_steps: int):
    """A walled frame of 300 disks pressed into all four walls, sliding and spinning on them, run by jamstress and
    by LAMMPS ``fix wall/gran hertz/history`` xplane + yplane (``boundary f f p``, in the engine's padded box)."""
    model = js.HertzMindlin(kn=2e5, mu=mu, gamma_n=40.0, lever_arm="lammps")
    p0 = overlapping_packing(n=300, phi=0.86, seed=22, v_scale=1.5, w_scale=3.0)
    frame = (p0.box[0] + 0.6, p0.box[1] + 0.6)  # every centre at least 0.3 from a wall: overlaps up to 0.19
    walled = js.Packing(box=frame, positions=p0.positions + 0.3, radii=p0.radii, velocities=p0.velocities,
                        omegas=p0.omegas, periodic=False)
    probe = js.Simulation(walled, model, dt=DT, skin=0.1, check_dt=False)
    box, planes = probe.engine_state.box, probe.engine_state.walls.planes
    engine_positions = np.empty_like(walled.positions)
    engine_positions[probe.engine_order] = probe.engine_state.pos  # the frame + the margin, as the engine rounds it
    ref = lammps_runner.run_lammps(box, engine_positions, walled.radii, walled.velocities, walled.omegas,
                                   pair_commands=model.lammps_pair_commands(), dt=DT, n_steps=n_steps, every=1,
                                   skin=0.1, boundary="f f p", extra_commands=model.lammps_wall_commands(planes))
    sim = js.Simulation(walled.replace(masses=ref["masses"], inertia=None), model, dt=DT, skin=0.1, check_dt=False)
    scale = {name: np.abs(ref[name]).max() for name in ("forces", "torques")}  # of the whole trajectory, once
    for s in range(n_steps + 1):
        if s:
            sim.run(1)
        got = np.empty_like(engine_positions)
        got[sim.engine_order] = sim.engine_state.pos
        errors = {"positions": np.abs(got - ref["positions"][s]).max() / max(box),
                  "forces": _relative(sim.forces, ref["forces"][s], scale["forces"]),
                  "torques": _relative(sim.torques, ref["torques"][s], scale["torques"])}
        yield s, sim, errors


def test_walled_frame_matches_fix_wall_gran():
    """Frictionless disks and walls: the walls' Hertz force and damping, and the wall pass after the pair sums,
    as LAMMPS computes them, over 2000 steps with disks meeting and leaving all four walls."""
    worst, early, met = {}, 0.0, set()
    for s, sim, errors in _walled_run(0.0, N_STEPS):
        for name, err in errors.items():
            worst[name] = max(worst.get(name, 0.0), err)
        if s <= FIRST_STEPS:
            early = max(early, *errors.values())
        if s % 100 == 0:
            met.update(sim.wall_contacts.i.tolist())
    print({k: f"{v:.2e}" for k, v in worst.items()}, "first steps", f"{early:.1e}", "disks that met a wall", len(met))
    assert early <= 1e-12
    assert worst["positions"] <= 1e-9
    assert worst["forces"] <= 1e-7 and worst["torques"] <= 1e-7
    assert len(met) > 30


def test_frictional_walls_match_lammps_until_a_wall_contact_slides():
    """Frictional walls: round-off agreement, rotation and tangential springs included, up to the first step on
    which a wall contact slides; there LAMMPS 2025.7.22 rescales the spring without the contact radius
    (contact_law.hertz_mindlin_wall), and the trajectories part. If a LAMMPS release fixes that, this fails:
    then the frictional case joins the frictionless one above."""
    mu = 0.5
    slid_at = None
    for s, sim, errors in _walled_run(mu, 40):
        if slid_at is None:
            assert max(errors.values()) <= 1e-12, (s, errors)
            w = sim.wall_contacts
            normal_axis = np.where(np.abs(w.point[:, 0] - sim.positions[w.i, 0]) > 0, 0, 1)
            fn = w.force[np.arange(len(w)), normal_axis]
            ft = w.force[np.arange(len(w)), 1 - normal_axis]
            if np.any(np.abs(ft) >= mu * np.abs(fn) * (1 - 1e-9)):
                slid_at = s
        elif s == slid_at + 1:
            assert errors["forces"] > 1e-6, errors  # LAMMPS' spring is short by √(δR_i) from here on
    assert slid_at is not None and slid_at < 40  # the step after the slide was compared
