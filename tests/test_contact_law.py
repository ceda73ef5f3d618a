"""The spring inversion (contact_law.spring_from_force) against the forward pair law, for every lever arm and
both damping families."""

import numpy as np
import pytest

from jamstress import HertzMindlin
from jamstress.contact_law import LEVER_CONTACT, LEVER_LAMMPS, LEVER_SEED, pair_law_cpu, spring_from_force

KN, KT, DT = 2e5, 2e5 * 2 / 7, 1e-4
DAMPINGS = {  # (damp_n, damp_t, family) as the law takes them
    "viscoelastic": HertzMindlin(kn=KN, gamma_n=40.0, gamma_t=20.0).kernel_damping(),
    "restitution": HertzMindlin(kn=KN, damping="coeff_restitution", restitution=0.3, x_gamma_t=0.7).kernel_damping(),
}


def _contacts(rng, m, mu):
    """m overlapping pairs with random velocities, spins and tangential springs; the forward law's force and spring."""
    ri, rj = rng.uniform(0.35, 0.5, m), rng.uniform(0.35, 0.5, m)
    mi, mj = np.pi * ri**2, np.pi * rj**2
    angle = rng.uniform(0, 2 * np.pi, m)
    dist = (ri + rj) * rng.uniform(0.95, 0.999, m)
    d = dist[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    dv, wi, wj = rng.normal(size=(m, 2)), rng.normal(size=m), rng.normal(size=m)
    tangent = np.stack([-np.sin(angle), np.cos(angle)], axis=1)
    spring0 = rng.normal(scale=3e-3, size=m)[:, None] * tangent
    return ri, rj, mi, mj, d, dv, wi, wj, spring0


@pytest.mark.parametrize("damping", list(DAMPINGS))
@pytest.mark.parametrize("lever", [LEVER_SEED, LEVER_LAMMPS, LEVER_CONTACT])
@pytest.mark.parametrize("mu", [0.5, 0.05])
def test_inverting_the_forward_law_gives_back_its_spring(lever, mu, damping):
    """With μ = 0.05 most contacts slide (Coulomb cap: spring and force rescaled together); the
    inversion of the force the law returns is the spring it returns, to round-off, for each lever arm."""
    rng = np.random.default_rng(lever * 10 + int(mu * 100))
    damp_n, damp_t, family = DAMPINGS[damping]
    m = 400
    ri, rj, mi, mj, d, dv, wi, wj, spring0 = _contacts(rng, m, mu)
    force = np.zeros((m, 2))
    spring = np.zeros((m, 2))
    sliding = 0
    for k in range(m):
        touch, fx, fy, _, _, sx, sy = pair_law_cpu(d[k, 0], d[k, 1], dv[k, 0], dv[k, 1], wi[k], wj[k], ri[k], rj[k],
                                                   mi[k], mj[k], spring0[k, 0], spring0[k, 1], KN, KT, damp_n,
                                                   damp_t, mu, lever, family, DT, True)
        assert touch
        force[k], spring[k] = (fx, fy), (sx, sy)
        sliding += not np.allclose((sx, sy), spring0[k], rtol=1e-6, atol=0) and np.hypot(sx, sy) < np.hypot(*spring0[k])
    inverted = spring_from_force(d, dv, wi, wj, ri, rj, mi, mj, force, KN, KT, damp_n, damp_t, lever, family)
    scale = np.abs(spring).max()
    assert np.abs(inverted - spring).max() <= 1e-10 * scale
    if mu == 0.05:
        assert sliding > m // 4
    # another lever arm's inversion is wrong by far more than round-off (the spins matter)
    other = spring_from_force(d, dv, wi, wj, ri, rj, mi, mj, force, KN, KT, damp_n, damp_t, (lever + 1) % 3, family)
    assert np.abs(other - spring).max() > 1e-4 * scale


def _head_on_restitution(model, speed, dt=1e-4, radius=0.35):
    """−v_n(after)/v_n(before) of two equal disks colliding head-on without spin."""
    import jamstress as js

    gap = 0.25 * speed * dt
    x = np.array([[10.0 - radius - gap, 10.0], [10.0 + radius + gap, 10.0]])
    p = js.Packing(box=(20.0, 20.0), positions=x, radii=np.full(2, radius),
                   velocities=np.array([[0.5 * speed, 0.0], [-0.5 * speed, 0.0]]))
    sim = js.Simulation(p, model, dt=dt, check_dt=False, sort="off")
    chunk = 10
    while not (sim.positions[1, 0] - sim.positions[0, 0] > 2 * radius and sim.velocities[1, 0] > sim.velocities[0, 0]):
        sim.run(chunk)
        chunk = min(10 * chunk, 100_000)
    return (sim.velocities[1, 0] - sim.velocities[0, 0]) / speed


@pytest.mark.parametrize("e", [0.1, 0.3, 0.7])
def test_restitution_family_rebounds_with_e_at_every_impact_speed(e):
    """The restitution family's point (DESIGN §2.2b): a head-on collision's restitution is e from v = 1e-1 to
    1e-5 (to the time step's resolution), while the viscoelastic family's rises toward 1 as the impact slows."""
    model = HertzMindlin(damping="coeff_restitution", restitution=e, mu=0.0)
    measured = [_head_on_restitution(model, v) for v in (1e-1, 1e-3, 1e-5)]
    assert np.allclose(measured, e, atol=3e-3), measured
    viscoelastic = [_head_on_restitution(HertzMindlin(gamma_n=5e4, mu=0.0), v) for v in (1e-3, 1e-5)]
    assert viscoelastic[1] > viscoelastic[0] + 0.2  # 0.07 → 0.38 (docs/restitution.md)
