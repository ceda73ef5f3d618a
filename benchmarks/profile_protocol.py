"""Where the time of a compression goes: the protocol's regimes, one cycle at a time. Not a test.

Runs one frictional compression (default: the quick preset's settings at N = 1600 with the calibrated
model, as the scaling campaign runs it) cycle by cycle and sorts every cycle into a regime:

- ``dilute``: no contact after the relaxation (the cycle is one step plus a check);
- ``hot gas``: contacts, the relaxation hit its cap (collisions keep the gas moving);
- ``cold gas``: before jamming, the relaxation converged, most steps sparse (active-set stepping);
- ``near jamming``: before jamming, converged, mostly dense steps;
- ``jammed``: after the jamming cycle, up to the target pressure (and settling).

For each regime it prints cycles, MD steps, wall time, particle-steps/s, the share of sparse steps
and neighbor rebuilds per 1000 steps: the numbers that say which kernel to speed up.

    .venv/bin/python benchmarks/profile_protocol.py [--n 1600] [--strain-step 3e-4] [--cap 20000]
"""

import argparse
import os
import time
from collections import defaultdict

import jamstress as js
from jamstress.protocols import Compressor, settings_from

REGIMES = ("dilute", "hot gas", "cold gas", "near jamming", "jammed")


def profile(n, strain_step, cap, force_tol, seed, model):
    packing = js.Packing.random(n=n, packing_fraction=0.5, seed=seed)
    settings = settings_from(protocol="frictional", dt=1e-4, strain_step=strain_step, force_tol=force_tol,
                             target_pressure=72.0, max_relax_steps=cap, final_relax_steps=2_000_000,
                             jamming_requires_relaxed=False, seed=seed)
    c = Compressor(packing, model, settings, threads=1)
    stats = defaultdict(lambda: defaultdict(float))
    t_total = time.perf_counter()
    while True:
        sim = c.sim
        before = (sim.step, sim.sparse_steps, sim.rebuilds, c.jammed)
        t = time.perf_counter()
        result = c.run(stop_after_cycles=1)
        wall = time.perf_counter() - t
        steps, sparse, rebuilds = (sim.step - before[0], sim.sparse_steps - before[1], sim.rebuilds - before[2])
        row = {name: c.log[name][-1] for name in ("md_steps", "z", "converged")}
        if before[3]:
            regime = "jammed"
        elif row["z"] == 0.0:
            regime = "dilute"
        elif not row["converged"]:
            regime = "hot gas"
        elif sparse > steps / 2:
            regime = "cold gas"
        else:
            regime = "near jamming"
        s = stats[regime]
        s["cycles"] += 1
        s["steps"] += steps
        s["sparse"] += sparse
        s["rebuilds"] += rebuilds
        s["wall"] += wall
        if result is not None:
            break
    return stats, result, time.perf_counter() - t_total


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1600)
    ap.add_argument("--strain-step", type=float, default=3e-4)
    ap.add_argument("--cap", type=int, default=20_000, help="relaxation cap (MD steps)")
    ap.add_argument("--force-tol", type=float, default=1e-6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mu", type=float, default=1.0)
    ap.add_argument("--gamma-n", type=float, default=5e4)
    a = ap.parse_args(argv)
    model = js.HertzMindlin(mu=a.mu, gamma_n=a.gamma_n)
    print(f"N = {a.n}, frictional, strain step {a.strain_step:g}, cap {a.cap}, force_tol {a.force_tol:g}, "
          f"mu {a.mu}, gamma_n {a.gamma_n:g}, dt 1e-4, 1 thread, load average {os.getloadavg()[0]:.2f}, "
          f"jamstress {js.__version__}")
    stats, result, total = profile(a.n, a.strain_step, a.cap, a.force_tol, a.seed, model)
    print(f"{'regime':14s} {'cycles':>7s} {'MD steps':>10s} {'wall s':>8s} {'share':>6s} {'p-steps/s':>10s} "
          f"{'sparse':>7s} {'rebuilds/1000 steps':>20s}")
    for regime in REGIMES:
        s = stats.get(regime)
        if not s:
            continue
        rate = a.n * s["steps"] / s["wall"] if s["wall"] > 0 else float("nan")
        print(f"{regime:14s} {int(s['cycles']):7d} {int(s['steps']):10d} {s['wall']:8.1f} {s['wall'] / total:6.1%} "
              f"{rate:10.3e} {s['sparse'] / max(s['steps'], 1):7.1%} {1000 * s['rebuilds'] / max(s['steps'], 1):20.2f}")
    summary = result.summary
    print(f"total {total:.1f} s, φ {summary['packing_fraction']:.4f}, P {summary['pressure']:.2f}, "
          f"{summary['md_steps']} MD steps")


if __name__ == "__main__":
    main()
