"""jamstress engine vs LAMMPS gran/hertz/history, side by side in one run on the same machine.

Dense jammed-like packing (N = 16000, φ ≈ 0.84, from bench_lammps.make_dense_packing) in the atom
order LAMMPS wrote it (not pre-sorted: the engine sorts it itself, as LAMMPS sorts its atoms),
Hertz parameters kn = 2e5, γn = 5000, μ = 0.5, dt = 2e-4, lever arm "lammps" (the same arithmetic
as LAMMPS), the same skin for both (jamstress' default, 0.3 × the small radius). Rows:

- 1 thread against LAMMPS' plain pair style on 1 rank;
- jamstress' defaults (``Simulation(p, model, dt)``: threads by N) against 1 rank;
- 2 threads against 2 MPI ranks × 1 thread;
- 1 thread with ``sort="off"`` (the input's order inside the engine) against 1 rank.

LAMMPS and every jamstress row run once per round, ``--repeats`` rounds, interleaved, so that a
slow phase of a noisy machine hits both sides. Rates are the best round's particle-steps per
second of wall-clock time; the single-core rows also give the median over rounds of the ratio of
process CPU time to the same round's LAMMPS run, which a busy machine disturbs less. Not a test.

    .venv/bin/python benchmarks/bench_engine.py [--n 16000] [--steps 300] [--repeats 5]
"""

import argparse
import inspect
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import jamstress as js  # noqa: E402
from bench_lammps import (DEFAULT_CONTACT, _pair_args, _system_commands, lammps_mpi_steps_per_second,  # noqa: E402
                          lr, make_dense_packing)


def jamstress_rates(packing: js.Packing, model: js.HertzMindlin, dt, n_steps, warmup=200, **options):
    """(wall particle-steps/s, CPU particle-steps/s, contacts per particle) of ``run(n_steps)`` after
    ``run(warmup)``; ``options`` go to ``Simulation``."""
    sim = js.Simulation(packing, model, dt=dt, check_dt=False, **options)
    sim.run(warmup)
    wall, cpu = time.perf_counter(), time.process_time()
    sim.run(n_steps)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return packing.n * n_steps / wall, packing.n * n_steps / cpu, 2 * len(sim.contacts) / packing.n


def lammps_rates(box, positions, radii, *, n_steps, skin, warmup=200, **contact):
    """(wall, CPU) particle-steps/s of LAMMPS' plain gran/hertz/history on one rank, in this process."""
    lmp = lr.open_lammps(list(lr.QUIET_ARGS))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            data = os.path.join(tmp, "bench.data")
            lr.write_data_file(data, box, positions, radii)
            lmp.commands_list(_system_commands(data, skin=skin, dt=contact["dt"]))
        args = _pair_args(contact["kn"], contact["kt"], contact["gamma_n"], contact["gamma_t"], contact["mu"],
                          contact["dampflag"])
        lmp.commands_list([f"pair_style gran/hertz/history {args}", "pair_coeff * *", f"run {int(warmup)}"])
        wall, cpu = time.perf_counter(), time.process_time()
        lmp.command(f"run {int(n_steps)} pre no post no")
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    finally:
        lmp.close()
    return len(radii) * n_steps / wall, len(radii) * n_steps / cpu


def source_commit() -> str:
    """The git commit of the imported jamstress source (+ "-dirty" with local changes), or "unknown"."""
    where = Path(js.__file__).parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=where, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "."], cwd=where, capture_output=True,
                               text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("-dirty" if dirty else "")


def interleaved(anchor, variants, repeats):
    """Call ``anchor`` and every ``variants`` entry once per round, ``repeats`` rounds, so that a slow
    phase of a noisy machine hits both sides alike. Returns (anchor's runs, {name: runs})."""
    anchor_runs, runs = [], {name: [] for name in variants}
    for _ in range(repeats):
        anchor_runs.append(anchor())
        for name, fn in variants.items():
            runs[name].append(fn())
    return anchor_runs, runs


def best_of(runs, index):
    return max(r[index] for r in runs)


def median_ratio(ours, theirs, index):
    """Median over rounds of ours[r][index] / theirs[r][index] (the same round's anchor)."""
    return statistics.median(o[index] / t[index] for o, t in zip(ours, theirs))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    c = DEFAULT_CONTACT
    dense = make_dense_packing(n=a.n, phi=0.84, seed=0)
    packing = js.Packing(box=tuple(dense["box"]), positions=dense["positions"], radii=dense["radii"])
    skin = 0.3 * float(packing.radii.min())
    model = js.HertzMindlin(kn=c["kn"], kt=c["kt"], gamma_n=c["gamma_n"], gamma_t=c["gamma_t"], mu=c["mu"],
                            tangential_damping=bool(c["dampflag"]), lever_arm="lammps")
    contact = dict(kn=c["kn"], kt=c["kt"], gamma_n=c["gamma_n"], gamma_t=c["gamma_t"], mu=c["mu"],
                   dampflag=c["dampflag"], dt=c["dt"])
    default_threads = js.Simulation(packing, model, dt=c["dt"], check_dt=False).threads
    print(f"N = {a.n}, φ = {packing.packing_fraction:.3f}, input in LAMMPS' atom order, {a.steps} steps, "
          f"{a.repeats} interleaved rounds, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}, defaults: {default_threads} "
          f"thread(s), jamstress {js.__version__} at {source_commit()}")
    variants = {"1 thread": dict(threads=1), "defaults": {}}
    if "sort" in inspect.signature(js.Simulation).parameters:  # older engines kept the input order
        variants["1 thread, sort='off'"] = dict(threads=1, sort="off")
    lammps_runs, runs = interleaved(
        lambda: lammps_rates(dense["box"], dense["positions"], dense["radii"], n_steps=a.steps, skin=skin, **contact),
        {name: (lambda o=options: jamstress_rates(packing, model, c["dt"], a.steps, skin=skin, **o))
         for name, options in variants.items()}, a.repeats)
    rows = []
    for name, options in variants.items():
        single = options.get("threads", default_threads) == 1
        rows.append((f"{name} vs LAMMPS 1 rank", best_of(runs[name], 0), best_of(lammps_runs, 0),
                     median_ratio(runs[name], lammps_runs, 1) if single else None, runs[name][0][2]))
    if os.cpu_count() >= 2:
        try:
            mpi_runs, two = interleaved(
                lambda: (lammps_mpi_steps_per_second(dense["box"], dense["positions"], dense["radii"], ranks=2,
                                                     n_steps=a.steps, skin=skin, warmup=200, **contact),),
                {"2 threads": lambda: jamstress_rates(packing, model, c["dt"], a.steps, skin=skin, threads=2)},
                a.repeats)
            rows.append(("2 threads vs LAMMPS 2 MPI ranks", best_of(two["2 threads"], 0), best_of(mpi_runs, 0), None,
                         two["2 threads"][0][2]))
        except Exception as exc:  # an MPI launch can fail on some machines; the other rows still stand
            print(f"LAMMPS with 2 MPI ranks: not measured ({exc})")
    print(f"{'row':38s} {'jamstress p-steps/s':>20s} {'LAMMPS p-steps/s':>17s} {'wall ratio':>11s} {'CPU ratio':>10s}"
          "  contacts/particle")
    print(f"{'':38s} {'(best of rounds)':>20s} {'(best of rounds)':>17s} {'(of bests)':>11s} {'(median)':>10s}")
    for name, ours, theirs, cpu_ratio, z in rows:
        cpu_text = f"{cpu_ratio:10.2f}" if cpu_ratio is not None else f"{'–':>10s}"
        print(f"{name:38s} {ours:20.3e} {theirs:17.3e} {ours / theirs:11.2f} {cpu_text}  {z:.2f}")


if __name__ == "__main__":
    main()
