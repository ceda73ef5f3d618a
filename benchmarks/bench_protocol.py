"""The frictional compression protocol in LAMMPS and in jamstress, side by side: same start, same parameters.

A reduced case of issue 3's N = 2000 protocol that LAMMPS finishes in minutes (defaults: N = 500,
dilute start φ0 = 0.5, strain step 5e-4, |F|, |τ| < 1e-6, relaxations capped at 2e4 MD steps, target
P = 72, no settling; near jamming the pure-NVE relaxations otherwise take 1e5–2e6 steps). Both
codes run the cycle of protocols.py: one MD step at whose end both box lengths shrink by the
strain step (affine remap), then NVE until every |F_i| and |τ_i| is below the tolerance, checked
after every step (or the cap), until the pressure reaches the target. Lever arm "lammps" and dt, skin
equal on both sides: the same dynamics (tests/test_lammps_parity.py), but chaos makes the two
trajectories part after a few thousand steps, so they need different numbers of MD steps; the
ratio per particle-step is printed next to the wall-time ratio.

LAMMPS side (Python module): ``fix deform 1 x variable v_dlx v_zero y variable v_dly v_zero remap x``
with internal variables set between runs gives the strain step at the end of the one-step run
(the box stays put during relaxations); ``fix halt 1 v_relaxed > 0.5 error continue`` ends each
relaxation on the first step with max|F|, max|τ| below the tolerance; every run is ``pre no post no``
(one continuous trajectory, tests/lammps_runner.py). Pressure after each relaxation is computed by
jamstress from LAMMPS' positions and velocities (only normal forces enter the virial: no
tangential history needed); that time is reported apart from LAMMPS' own.

    .venv/bin/python benchmarks/bench_protocol.py [--n 500] [--force-tol 1e-6]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

import jamstress as js  # noqa: E402
import lammps_runner as lr  # noqa: E402
from bench_lammps import _gather, _system_commands  # noqa: E402
from jamstress.protocols import Compressor, settings_from  # noqa: E402


def run_jamstress(packing: js.Packing, model: js.HertzMindlin, settings, threads: int) -> dict:
    compressor = Compressor(packing, model, settings, threads=threads)
    t0 = time.perf_counter()
    result = compressor.run()
    wall = time.perf_counter() - t0
    s = result.summary
    return {"wall_s": wall, "md_wall_s": wall, "cycles": s["cycles"], "md_steps": s["md_steps"],
            "packing_fraction": s["packing_fraction"], "pressure": s["pressure"]}


def _lammps_state(lmp):
    """Box lengths and, in id order, positions from the box origin, velocities, ω of a LAMMPS run."""
    lo, hi = lmp.extract_box()[:2]
    x = _gather(lmp, "x", 2) - np.array(lo[:2])
    return (hi[0] - lo[0], hi[1] - lo[1]), x, _gather(lmp, "v", 2), _gather(lmp, "omega", None)[:, 2]


def lammps_pressure(box, x, v, w, radii, model, dt, skin) -> float:
    """Contact pressure W / (2A) of a LAMMPS state, by jamstress (normal forces: position and velocity only)."""
    state = js.Packing(box=box, positions=np.mod(x, box), radii=radii, velocities=v, omegas=w)
    return js.Simulation(state, model, dt, skin=skin, check_dt=False).contact_summary()["pressure"]


def run_lammps(packing: js.Packing, model: js.HertzMindlin, settings, threads: int) -> dict:
    s = settings
    skin = 0.3 * float(packing.radii.min())  # jamstress' default skin (simulation.py)
    args = list(lr.QUIET_ARGS)
    pair = model.lammps_pair_commands()
    if threads > 1:
        args += ["-pk", "omp", str(threads)]
        pair[0] = pair[0].replace("gran/hertz/history", "gran/hertz/history/omp")
    lmp = lr.open_lammps(args)
    tol = s.force_tol
    try:
        with tempfile.TemporaryDirectory() as tmp:
            data = os.path.join(tmp, "start.data")
            lr.write_data_file(data, packing.box, packing.positions, packing.radii)
            lmp.commands_list(_system_commands(data, skin=skin, dt=s.dt) + [
                *pair,
                "variable dlx internal 0.0", "variable dly internal 0.0", "variable zero equal 0.0",
                "fix deform all deform 1 x variable v_dlx v_zero y variable v_dly v_zero remap x",
                "variable f2 atom fx*fx+fy*fy", "compute tq all property/atom tqz", "variable t1 atom abs(c_tq)",
                "compute fmax all reduce max v_f2 v_t1",
                f"variable relaxed equal (c_fmax[1]<{tol * tol!r})&&(c_fmax[2]<{tol!r})",
                "fix halt all halt 1 v_relaxed > 0.5 error continue",
                "thermo 0", "run 0 post no",
            ])
        if not np.allclose(_gather(lmp, "rmass", None), np.pi * packing.radii**2, rtol=1e-14):
            raise RuntimeError("LAMMPS disk masses differ from pi r^2")
        l0 = np.array(packing.box, dtype=float)
        box = l0.copy()
        cycles = md_steps = 0
        md_wall = pressure_wall = 0.0
        t0 = time.perf_counter()
        while True:
            box *= 1.0 - s.strain_step
            lmp.set_internal_variable("dlx", box[0] - l0[0])
            lmp.set_internal_variable("dly", box[1] - l0[1])
            step0 = lmp.extract_global("ntimestep")
            t = time.perf_counter()
            lmp.command("run 1 pre no post no")
            lmp.command(f"run {s.max_relax_steps} pre no post no")
            md_wall += time.perf_counter() - t
            md_steps += lmp.extract_global("ntimestep") - step0
            cycles += 1
            t = time.perf_counter()
            lbox, x, v, w = _lammps_state(lmp)
            pressure = lammps_pressure(lbox, x, v, w, packing.radii, model, s.dt, skin)
            pressure_wall += time.perf_counter() - t
            if pressure >= s.target_pressure or cycles >= s.max_cycles:
                break
        wall = time.perf_counter() - t0
    finally:
        lmp.close()
    phi = float(np.pi * np.sum(packing.radii**2) / (lbox[0] * lbox[1]))
    return {"wall_s": wall, "md_wall_s": md_wall, "pressure_wall_s": pressure_wall, "cycles": cycles,
            "md_steps": int(md_steps), "packing_fraction": phi, "pressure": float(pressure)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--phi0", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--strain-step", type=float, default=5e-4)
    ap.add_argument("--force-tol", type=float, default=1e-6)
    ap.add_argument("--target-pressure", type=float, default=72.0)
    ap.add_argument("--max-relax-steps", type=int, default=20_000)
    ap.add_argument("--threads", type=int, default=1, help="jamstress threads = LAMMPS OpenMP threads")
    a = ap.parse_args(argv)
    model = js.HertzMindlin(lever_arm="lammps")
    settings = settings_from(protocol="frictional", target_pressure=a.target_pressure, strain_step=a.strain_step,
                             force_tol=a.force_tol, max_relax_steps=a.max_relax_steps, settle=False)
    packing = js.Packing.random(n=a.n, packing_fraction=a.phi0, seed=a.seed)
    print(f"frictional protocol: N = {a.n}, φ0 = {a.phi0}, seed {a.seed}, strain step {a.strain_step:g}, "
          f"|F|, |τ| < {a.force_tol:g} (≤ {a.max_relax_steps} steps), P → {a.target_pressure:g}, dt {settings.dt:g}, "
          f"{a.threads} thread(s), "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}", flush=True)
    ours = run_jamstress(packing, model, settings, a.threads)
    print(f"jamstress done in {ours['wall_s']:.1f} s", flush=True)
    theirs = run_lammps(packing, model, settings, a.threads)
    print(f"LAMMPS done in {theirs['wall_s']:.1f} s (of which pressure by jamstress {theirs['pressure_wall_s']:.1f} s)")
    print("\n| code | cycles | MD steps | φ final | P final | wall s | MD s | particle-steps/s |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in (("jamstress", ours), ("LAMMPS", theirs)):
        rate = a.n * r["md_steps"] / r["md_wall_s"]
        print(f"| {name} | {r['cycles']} | {r['md_steps']} | {r['packing_fraction']:.4f} | {r['pressure']:.2f} | "
              f"{r['wall_s']:.1f} | {r['md_wall_s']:.1f} | {rate:.3g} |")
    print("(jamstress MD s includes its per-cycle contact statistics; LAMMPS MD s is its run commands)")
    step_ratio = (theirs["md_wall_s"] / theirs["md_steps"]) / (ours["md_wall_s"] / ours["md_steps"])
    print(f"\nwall time LAMMPS / jamstress: {theirs['wall_s'] / ours['wall_s']:.2f} "
          f"(LAMMPS MD only: {theirs['md_wall_s'] / ours['wall_s']:.2f}); "
          f"time per particle-step LAMMPS / jamstress: {step_ratio:.2f}")


if __name__ == "__main__":
    main()
