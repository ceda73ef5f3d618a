"""Branch a compress checkpoint onto another global damping rate, and (with ``--resume``) run the branch to its end.

The branch is a copy of the checkpoint, the same state, cycle, RNG and log, with ``viscous_damping`` replaced in the
protocol settings and in the engine; the source is left as it is. ``jamstress.resume_compress(branch)`` continues it
as any checkpoint, so a later session resumes it the same way. Issue 30: a dilute phase cooled at γ 10 builds a
frictional network that creeps too slowly to relax within the cap, and at γ 1 a gas stays hot; this runs the γ 10
network on at γ 1 (docs/calibration.md).

    python benchmarks/switch_damping.py runs/fidelity/n200-paper-mu1-visco-vd10/frictional/sample_000.ckpt.h5 \
        runs/switch/mu1-vd10-then-vd1.ckpt.h5 --viscous-damping 1 --resume
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def branch(source, target, viscous_damping: float) -> Path:
    """``target``: the checkpoint ``source`` with its global damping rate (1/time) set to ``viscous_damping``."""
    from jamstress.protocols import branch_checkpoint

    return branch_checkpoint(source, target, viscous_damping=viscous_damping)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("source", help="a compress checkpoint (.ckpt.h5)")
    ap.add_argument("target", help="the branch's checkpoint (.ckpt.h5); the result goes beside it as .h5")
    ap.add_argument("--viscous-damping", type=float, required=True, help="the branch's global damping rate (1/time)")
    ap.add_argument("--resume", action="store_true", help="run the branch (or, if it exists, go on with it)")
    a = ap.parse_args(argv)
    target = Path(a.target)
    if not target.exists():
        branch(a.source, target, a.viscous_damping)
        print(f"{target}: branched from {a.source} at viscous damping {a.viscous_damping:g}", flush=True)
    if a.resume:
        import jamstress as js

        last = {"t": 0.0}

        def every_ten_minutes(row):
            if time.time() - last["t"] >= 600:
                last["t"] = time.time()
                print(f"cycle {row.get('cycle')}: φ {row.get('packing_fraction', float('nan')):.4f}, "
                      f"P {row.get('pressure', float('nan')):.3g}", flush=True)

        result = js.resume_compress(target, progress=every_ten_minutes)
        out = result.save(target.with_name(target.name.replace(".ckpt.h5", ".h5")))
        print(f"{out}: φ {result.summary['packing_fraction']:.4f}, jamming {result.summary['jamming']}", flush=True)
    return 0


if __name__ == "__main__":
    from jamstress.errors import JamstressError
    from jamstress.interrupts import Interrupted

    try:
        raise SystemExit(main())
    except JamstressError as error:
        raise SystemExit(f"error: {error}")
    except Interrupted as stop:  # SIGINT / SIGTERM: the branch checkpointed; rerun with --resume to go on
        print(f"interrupted by {stop.name}: {stop.detail}; rerun with --resume to go on", flush=True)
        raise SystemExit(stop.exit_status)
