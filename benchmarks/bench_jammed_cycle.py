"""One paper cycle in a jammed packing at P = 72: the strain step, then the relaxation to 1e-7. Not a test.

The regime where the paper's protocol spends most of its MD steps once jammed: the box of a
packing relaxed at P = 72 shrinks by one strain step (2e-5, affine remap as ``fix deform … remap
x``), then NVE runs until every |F_i| and |τ_i| is below 1e-7, checked after every step (the
protocol's relaxation, ``Simulation.run(force_tol=…)``). The packing file holds the springs, so the
relaxation starts from the packing's own contact history; the model is the one the file records.
Prints MD steps, process CPU time, particle-steps per CPU second and neighbor rebuilds of
``--cycles`` consecutive cycles on one thread. Run it with each engine (``PYTHONPATH=<src>``) to
compare them; the trajectory is the same bits whenever the engines are.

    .venv/bin/python benchmarks/bench_jammed_cycle.py PACKING.h5 [--cycles 2] [--strain-step 2e-5]
"""

import argparse
import json
import os
import sys
import time
from pathlib import Path

import h5py

sys.path.insert(0, str(Path(__file__).parent))

import jamstress as js  # noqa: E402
from bench_engine import source_commit  # noqa: E402


def pressure(sim: js.Simulation) -> float:
    return sim.contact_summary()["pressure"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("packing", help="a jamstress packing file relaxed at the target pressure (with springs)")
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--strain-step", type=float, default=2e-5)
    ap.add_argument("--force-tol", type=float, default=1e-7)
    ap.add_argument("--dt", type=float, default=2e-4)
    ap.add_argument("--max-steps", type=int, default=2_000_000)
    a = ap.parse_args(argv)
    packing = js.Packing.load(a.packing)
    with h5py.File(a.packing) as f:
        model = js.HertzMindlin(**json.loads(f.attrs["model"]))
    sim = js.Simulation(packing, model, dt=a.dt, threads=1)
    print(f"N = {packing.n}, φ = {packing.packing_fraction:.4f}, P = {pressure(sim):.2f}, {len(packing.contacts)} "
          f"contacts, strain step {a.strain_step:g}, |F|, |τ| < {a.force_tol:g}, dt {a.dt:g}, 1 thread, load average "
          f"{os.getloadavg()[0]:.2f}, jamstress at {source_commit()}", flush=True)
    print("| cycle | MD steps | CPU s | particle-steps/CPU s | rebuilds | P after |")
    print("|---|---|---|---|---|---|")
    for cycle in range(a.cycles):
        sim.deform(1.0 - a.strain_step)
        rebuilds, cpu = sim.rebuilds, time.process_time()
        steps = sim.run(a.max_steps, force_tol=a.force_tol)
        cpu = time.process_time() - cpu
        print(f"| {cycle + 1} | {steps} | {cpu:.1f} | {packing.n * steps / cpu:.3g} | {sim.rebuilds - rebuilds} | "
              f"{pressure(sim):.2f} |", flush=True)


if __name__ == "__main__":
    main()
