"""jamstress engine vs LAMMPS gran/hertz/history, side by side in one run on the same machine.

Dense jammed-like packing (N = 16000, φ ≈ 0.84, from bench_lammps.make_dense_packing), Hertz
parameters kn = 2e5, γn = 5000, μ = 0.5, dt = 2e-4, skin 0.1, lever arm "lammps" (the same
arithmetic as LAMMPS). Prints particle-steps/s for both, 1 and 2 threads/ranks, and the ratios.
Each measurement is repeated and the best of the repeats is kept (these machines are noisy).

    LD_LIBRARY_PATH=.venv/lib .venv/bin/python benchmarks/bench_engine.py [--steps 2000] [--repeats 3]
"""

import argparse
import os
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).parent))

import jamstress as js  # noqa: E402
from bench_lammps import (DEFAULT_CONTACT, lammps_mpi_steps_per_second, lammps_steps_per_second,  # noqa: E402
                          make_dense_packing)


def jamstress_steps_per_second(packing: js.Packing, model: js.HertzMindlin, dt, n_steps, skin, threads, warmup=100,
                               **options):
    """(particle-steps/s of ``run(n_steps)`` after ``run(warmup)``, contacts per particle at the end);
    ``options`` go to ``Simulation``."""
    sim = js.Simulation(packing, model, dt=dt, skin=skin, threads=threads, check_dt=False, **options)
    sim.run(warmup)
    t = time.perf_counter()
    sim.run(n_steps)
    elapsed = time.perf_counter() - t
    contacts = 2 * len(sim.contacts) / packing.n
    return packing.n * n_steps / elapsed, contacts


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skin", type=float, default=0.1)
    a = ap.parse_args(argv)
    c = DEFAULT_CONTACT
    dense = make_dense_packing(n=a.n, phi=0.84, seed=0)
    # the same disks for both codes; jamstress numbers them along cells (as its own packings are),
    # LAMMPS sorts atoms spatially itself (atom_modify sort, on by default)
    packing = js.Packing(box=tuple(dense["box"]), positions=dense["positions"], radii=dense["radii"]).spatially_sorted()
    model = js.HertzMindlin(kn=c["kn"], kt=c["kt"], gamma_n=c["gamma_n"], gamma_t=c["gamma_t"], mu=c["mu"],
                            tangential_damping=bool(c["dampflag"]), lever_arm="lammps")
    common = dict(kn=c["kn"], kt=c["kt"], gamma_n=c["gamma_n"], gamma_t=c["gamma_t"], mu=c["mu"],
                  dampflag=c["dampflag"], dt=c["dt"], n_steps=a.steps, skin=a.skin)
    print(f"N = {a.n}, φ = {packing.packing_fraction:.3f}, {a.steps} steps, best of {a.repeats}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    rows = []
    for threads in (1, 2):
        ours, z = max(jamstress_steps_per_second(packing, model, c["dt"], a.steps, a.skin, threads) for _ in range(a.repeats))
        theirs = max(lammps_steps_per_second(dense["box"], dense["positions"], dense["radii"], threads=threads, **common)
                     for _ in range(a.repeats))
        rows.append((f"{threads} thread{'s' if threads > 1 else ''} (LAMMPS {'plain' if threads == 1 else 'omp'})",
                     ours, theirs, z))
    try:
        mpi = max(lammps_mpi_steps_per_second(dense["box"], dense["positions"], dense["radii"], ranks=2, **common)
                  for _ in range(a.repeats))
        rows.append(("2 cores (LAMMPS 2 MPI ranks)", rows[1][1], mpi, rows[1][3]))
    except Exception as exc:  # MPI launch can fail on some machines; the thread rows still stand
        print(f"LAMMPS with 2 MPI ranks: not measured ({exc})")
    print(f"{'cores':34s} {'jamstress p-steps/s':>20s} {'LAMMPS p-steps/s':>18s} {'ratio':>7s}  contacts/particle")
    for name, ours, theirs, z in rows:
        print(f"{name:34s} {ours:20.3e} {theirs:18.3e} {ours / theirs:7.2f}  {z:.2f}")


if __name__ == "__main__":
    main()
