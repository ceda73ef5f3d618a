"""The cold dense gas before jamming: jamstress sparse stepping vs its plain loop vs LAMMPS, one run.

In the paper's protocol the frictional gas between φ ≈ 0.75 and jamming creeps at speeds of order
1e-5–1e-4 while each relaxation waits for every force to vanish; most disks are then far from
any contact at every step (the N = 2000 run of issue 3 at φ 0.83: 9 touching pairs, median speed
2.6e-5, 2-4e5 MD steps per cycle). This benchmark builds such a state: the dense packing of
bench_lammps dilated to φ = 0.80 (no contacts), Gaussian velocities of rms ``--speed``, no spin,
and times the same steps three ways on one core: jamstress with its default active-set stepping
(exact), jamstress with ``active_window=0`` (every pair every step, the same bits), and LAMMPS
gran/hertz/history. Prints the best round's particle-steps/s (wall clock; LAMMPS and both jamstress runs interleaved, round by
round) and the ratios. Not a test.

    .venv/bin/python benchmarks/bench_gas.py [--n 2000] [--steps 20000]
"""

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

import jamstress as js  # noqa: E402
from bench_engine import best_of, interleaved, jamstress_rates, source_commit  # noqa: E402
from bench_lammps import DEFAULT_CONTACT, lammps_steps_per_second, make_dense_packing  # noqa: E402


def cold_gas(n, phi, speed, seed=0):
    dense = make_dense_packing(n=n, phi=0.84, seed=seed)
    f = np.sqrt(0.84 / phi)
    velocities = speed / np.sqrt(2.0) * np.random.default_rng(seed).normal(size=(n, 2))
    return js.Packing(box=tuple(f * np.asarray(dense["box"])), positions=f * dense["positions"],
                      radii=dense["radii"], velocities=velocities)  # LAMMPS' atom order: the engine sorts


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--phi", type=float, default=0.80)
    ap.add_argument("--speed", type=float, default=5e-5, help="rms speed of the gas")
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skin", type=float, default=0.105, help="0.3 × the small radius, jamstress' default")
    a = ap.parse_args(argv)
    c = DEFAULT_CONTACT
    gas = cold_gas(a.n, a.phi, a.speed)
    model = js.HertzMindlin(kn=c["kn"], kt=c["kt"], gamma_n=c["gamma_n"], gamma_t=c["gamma_t"], mu=c["mu"],
                            tangential_damping=bool(c["dampflag"]), lever_arm="lammps")
    print(f"N = {a.n}, φ = {gas.packing_fraction:.3f}, rms speed {a.speed:g}, {a.steps} steps, {a.repeats} "
          f"interleaved rounds, 1 core, load average {os.getloadavg()[0]:.2f}, jamstress at {source_commit()}")
    common = dict(kn=c["kn"], kt=c["kt"], gamma_n=c["gamma_n"], gamma_t=c["gamma_t"], mu=c["mu"],
                  dampflag=c["dampflag"], dt=c["dt"], n_steps=a.steps, skin=a.skin, threads=None)
    lammps, runs = interleaved(
        lambda: (lammps_steps_per_second(gas.box, gas.positions, gas.radii, velocities=gas.velocities, **common),),
        {"sparse": lambda: jamstress_rates(gas, model, c["dt"], a.steps, skin=a.skin, threads=1),
         "plain": lambda: jamstress_rates(gas, model, c["dt"], a.steps, skin=a.skin, threads=1, active_window=0)},
        a.repeats)
    best = {name: best_of(rates, 0) for name, rates in runs.items()}
    anchor = best_of(lammps, 0)
    print(f"{'code':44s} {'particle-steps/s':>17s} {'vs LAMMPS':>10s}")
    for name, rate in ((f"jamstress, active-set stepping (window {js.simulation.ACTIVE_WINDOW})", best["sparse"]),
                       ("jamstress, every pair every step", best["plain"]), ("LAMMPS gran/hertz/history", anchor)):
        print(f"{name:44s} {rate:17.3e} {rate / anchor:10.2f}")
    sparse, plain = best["sparse"], best["plain"]
    print(f"active-set stepping / plain loop: {sparse / plain:.2f}")


if __name__ == "__main__":
    main()
