"""Hold a run's checkpoint at a fixed box and relax it long past the protocol's cap: is the state jammed?

A compression cycle whose relaxation stops at the cap (2e6 MD steps on the paper's rung) leaves a state with
|F| above the tolerance, and its pressure may be a load the network carries or a transient stress that it sheds
as it creeps. Held at the same box, with the same dynamics (the checkpoint's model, dt and viscous damping, unless
``--viscous-damping`` changes it), a jammed state keeps its pressure as the forces relax, and a floppy one loses it.
One line per chunk: MD steps, wall time, P, Z, Z of the non-rattlers, rattler and sliding fractions, max |F|,
max |τ|, kinetic energy; it stops early once every |F|, |τ| < the tolerance (issue 30: the vd10 cells).

    python benchmarks/hold_at_fixed_box.py runs/fidelity/<cell>/frictional/sample_000.ckpt.h5 --steps 5e7
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator

from jamstress.simulation import Simulation


def hold(sim: Simulation, steps: int, chunk: int, force_tol: float) -> Iterator[dict]:
    """Run ``sim`` at its box in chunks of ``chunk`` MD steps, up to ``steps`` or until every |F|, |τ| <
    ``force_tol``; yields the state after each chunk (``converged`` True on the last one if it relaxed)."""
    done, start = 0, time.perf_counter()
    while done < steps:
        ran = sim.run(min(chunk, steps - done), force_tol=force_tol)
        done += ran
        c = sim.contact_summary()
        converged = sim.max_force < force_tol and sim.max_torque < force_tol
        yield {"md_steps": done, "wall_s": time.perf_counter() - start, "pressure": c["pressure"], "z": c["z"],
               "z_mechanical": c["z_mechanical"], "rattler_fraction": c["rattler_fraction"],
               "sliding_fraction": c["sliding_fraction"], "max_force": sim.max_force, "max_torque": sim.max_torque,
               "kinetic_energy": sim.kinetic_energy(), "converged": converged}
        if converged:
            return


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a compress checkpoint (.ckpt.h5)")
    ap.add_argument("--steps", type=float, default=5e7, help="MD steps at most (default 5e7, 25× the paper rung's cap)")
    ap.add_argument("--chunk", type=float, default=1e6, help="MD steps per line (default 1e6)")
    ap.add_argument("--force-tol", type=float, default=1e-7, help="the paper's tolerance on |F| and |τ| (default)")
    ap.add_argument("--viscous-damping", type=float, help="replace the checkpoint's global damping rate (1/time)")
    a = ap.parse_args(argv)
    sim = Simulation.load(a.checkpoint, threads=1)
    if a.viscous_damping is not None:
        sim.set_viscous_damping(a.viscous_damping)
    print(f"{a.checkpoint}: N {len(sim.radii)}, φ {sim.packing_fraction:.5f}, dt {sim.dt:g}, "
          f"viscous damping {sim.viscous_damping:g}")
    print("md_steps  wall_s  P  Z  Z_nr  rattlers  sliding  max|F|  max|τ|  KE")
    for row in hold(sim, int(a.steps), int(a.chunk), a.force_tol):
        print(f"{row['md_steps']:.3g}  {row['wall_s']:.0f}  {row['pressure']:.3g}  {row['z']:.3f}  "
              f"{row['z_mechanical']:.3f}  {row['rattler_fraction']:.3f}  {row['sliding_fraction']:.3f}  "
              f"{row['max_force']:.2g}  {row['max_torque']:.2g}  {row['kinetic_energy']:.2g}", flush=True)
        if row["converged"]:
            print("relaxed: every |F|, |τ| below the tolerance")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
