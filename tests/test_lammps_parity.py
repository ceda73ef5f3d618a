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
                err = _relative(value, want, np.abs(ref[name]).max())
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
