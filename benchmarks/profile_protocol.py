"""Where the time of a compression goes: the protocol's regimes, one cycle at a time. Not a test.

Runs one frictional compression cycle by cycle (default: the quick preset's settings at N = 1600 with the
calibrated model, as the scaling campaign runs it; ``--paper``: the paper's rung, strain step 2e-5, every
|F|, |τ| < 1e-7, at most 2e6 MD steps per relaxation, jamming read from relaxed states), or ``--cycles K`` cycles
of a compression checkpoint (``--checkpoint``, e.g. a campaign sample's just below jamming), and sorts every cycle
into a regime:

- ``dilute``: no contact after the relaxation (the cycle is one step plus a check);
- ``hot gas``: contacts, the relaxation hit its cap (collisions keep the gas moving);
- ``cold gas``: before jamming, the relaxation converged, most steps sparse (active-set stepping);
- ``near jamming``: before jamming, converged, mostly dense steps;
- ``jammed``: after the jamming cycle, up to the target pressure (and settling).

For each regime it prints cycles, MD steps per cycle, the share of the wall time, particle-steps/s, the fraction
of disks that moved during a cycle (non-affine displacement above 1e-6 of the mean diameter), the share of sparse
steps, neighbor rebuilds per 1000 steps and the share of cycles whose relaxation hit its cap: the numbers that
say which kernel to speed up, or which part of the protocol costs.

    .venv/bin/python benchmarks/profile_protocol.py [--n 1600] [--strain-step 3e-4] [--cap 20000] [--paper]
    .venv/bin/python benchmarks/profile_protocol.py --checkpoint sample_000.ckpt.h5 --cycles 20
"""

import argparse
import os
import shutil
import tempfile
import time
from collections import defaultdict

import numpy as np

import jamstress as js
from jamstress.geometry import minimum_image
from jamstress.protocols import Compressor, settings_from

REGIMES = ("dilute", "hot gas", "cold gas", "near jamming", "jammed")
MOVED = 1e-6  # a disk moved in a cycle: non-affine displacement > MOVED × the mean diameter


def moved_fraction(before: np.ndarray, after: np.ndarray, box_before, box_after, mean_diameter: float) -> float:
    """The fraction of disks whose displacement less the cycle's affine deformation exceeds MOVED d̄."""
    affine = before * (np.asarray(box_after) / np.asarray(box_before))
    d = minimum_image(after - affine, np.asarray(box_after))
    return float(np.mean(np.hypot(d[:, 0], d[:, 1]) > MOVED * mean_diameter))


def profile(c: Compressor, max_cycles: int | None):
    stats = defaultdict(lambda: defaultdict(float))
    t_total = time.perf_counter()
    done = 0
    while max_cycles is None or done < max_cycles:
        sim = c.sim
        before = (sim.step, sim.sparse_steps, sim.rebuilds, c.jammed)
        x0, box0 = sim.positions.copy(), tuple(sim.box)
        t = time.perf_counter()
        result = c.run(stop_after_cycles=1)
        wall = time.perf_counter() - t
        done += 1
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
        s["moved"] += moved_fraction(x0, sim.positions, box0, sim.box, 2.0 * float(np.mean(sim.radii)))
        s["capped"] += not row["converged"]
        if result is not None:
            break
    return stats, result, time.perf_counter() - t_total


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1600)
    ap.add_argument("--strain-step", type=float, default=3e-4)
    ap.add_argument("--cap", type=int, default=20_000, help="relaxation cap (MD steps)")
    ap.add_argument("--force-tol", type=float, default=1e-6)
    ap.add_argument("--paper", action="store_true", help="the paper's rung (overrides the three options above)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mu", type=float, default=1.0)
    ap.add_argument("--gamma-n", type=float, default=5e4)
    ap.add_argument("--checkpoint", help="profile cycles of this compression checkpoint (a copy; the file is untouched)")
    ap.add_argument("--cycles", type=int, default=None, help="stop after this many cycles")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if a.checkpoint:
            copy = shutil.copy(a.checkpoint, os.path.join(tmp, "profiled.ckpt.h5"))
            c = Compressor.resume(copy, checkpoint_interval=1e12)
            c.checkpoint = None  # the copy is read once; nothing is written
            what = f"checkpoint {a.checkpoint} at cycle {c.cycle}, φ {c.log['packing_fraction'][-1]:.4f}"
        else:
            strain_step, cap, tol = (2e-5, 2_000_000, 1e-7) if a.paper else (a.strain_step, a.cap, a.force_tol)
            settings = settings_from(protocol="frictional", dt=1e-4, strain_step=strain_step, force_tol=tol,
                                     target_pressure=72.0, max_relax_steps=cap, final_relax_steps=2_000_000,
                                     jamming_requires_relaxed=a.paper, seed=a.seed)
            model = js.HertzMindlin(mu=a.mu, gamma_n=a.gamma_n)
            c = Compressor(js.Packing.random(n=a.n, packing_fraction=0.5, seed=a.seed), model, settings, threads=1)
            what = f"N = {a.n} from φ 0.5, seed {a.seed}"
        s = c.settings
        print(f"{what}: {s.protocol}, strain step {s.strain_step:g}, cap {s.max_relax_steps}, force_tol "
              f"{s.force_tol:g}, {c.model}, dt {s.dt:g}, 1 thread, load average {os.getloadavg()[0]:.2f}, "
              f"jamstress {js.__version__}")
        stats, result, total = profile(c, a.cycles)
    n = c.engine.n
    print(f"{'regime':14s} {'cycles':>7s} {'MD steps/cycle':>15s} {'wall s':>8s} {'share':>6s} {'p-steps/s':>10s} "
          f"{'moved':>6s} {'sparse':>7s} {'rebuilds/1000':>14s} {'capped':>7s}")
    for regime in REGIMES:
        s = stats.get(regime)
        if not s:
            continue
        cycles = s["cycles"]
        rate = n * s["steps"] / s["wall"] if s["wall"] > 0 else float("nan")
        print(f"{regime:14s} {int(cycles):7d} {s['steps'] / cycles:15.4g} {s['wall']:8.1f} {s['wall'] / total:6.1%} "
              f"{rate:10.3e} {s['moved'] / cycles:6.1%} {s['sparse'] / max(s['steps'], 1):7.1%} "
              f"{1000 * s['rebuilds'] / max(s['steps'], 1):14.2f} {s['capped'] / cycles:7.1%}")
    if result is not None:
        summary = result.summary
        print(f"total {total:.1f} s, φ {summary['packing_fraction']:.4f}, P {summary['pressure']:.2f}, "
              f"{summary['md_steps']} MD steps")
    else:
        print(f"total {total:.1f} s for {sum(int(s['cycles']) for s in stats.values())} cycles (stopped)")


if __name__ == "__main__":
    main()
