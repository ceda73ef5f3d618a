"""The biaxial apparatus in the engine (issue 34 item 4): compress a frame inside four walls, then shear it by its
walls, and record what the experiment would see.

A dilute random frame of N disks (``Packing.random`` at φ 0.5, padded by R_max so that no disk starts on a wall)
is compressed inside its walls to P = 72 with the campaign's calibrated model and quick rung (``scaling.MODEL``,
``scaling.RUNGS["r3e-4"]``), then sheared at constant area with the N = 1600 campaign's settings
(``shear_campaign.SHEAR``: ε 1e-4, every |F|, |τ| < 1e-6, at most 2e5 MD steps per relaxation) to ``--max-strain``.
Both packings are walled (``periodic=False``, wall contacts included) and go through ``jamstress analyze`` and
``benchmarks/shear_photoelastic.py`` as an experiment's frame does. Appends one row per run to
``docs/shear_walled.json``: the compression's summary and the shear's stress–strain log.

    python benchmarks/shear_walled.py [--n 500] [--seed 1] [--protocol frictional] [--max-strain 0.05]
    python benchmarks/shear_photoelastic.py runs/shear_walled/n500-frictional-s1.sheared.h5
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

import jamstress as js
from jamstress import scaling
from jamstress.provenance import git_commit

sys.path.insert(0, str(Path(__file__).parent))
from shear_campaign import LOG_FIELDS, SHEAR  # noqa: E402

RUNS = Path("runs/shear_walled")
RECORDS = Path("docs/shear_walled.json")


def walled_start(n: int, seed: int) -> js.Packing:
    """A dilute frame: the periodic random packing's disks, padded by R_max on every side (none on a wall)."""
    p = js.Packing.random(n=n, packing_fraction=scaling.START_PACKING_FRACTION, seed=seed)
    pad = float(p.radii.max())
    return js.Packing(box=(p.box[0] + 2 * pad, p.box[1] + 2 * pad), positions=p.positions + pad, radii=p.radii,
                      periodic=False)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--protocol", default="frictional", choices=scaling.PROTOCOL_NAMES)
    ap.add_argument("--max-strain", type=float, default=0.05)
    a = ap.parse_args(argv)
    model = js.HertzMindlin(**scaling.MODEL)
    stem = RUNS / f"n{a.n}-{a.protocol}-s{a.seed}"
    RUNS.mkdir(parents=True, exist_ok=True)
    t = time.time()
    compressed = js.compress(walled_start(a.n, a.seed), model, a.protocol, checkpoint=f"{stem}.ckpt.h5",
                             dt=scaling.DT, target_pressure=72.0, **scaling.RUNGS[scaling.Q2_RUNG])
    compressed.save(f"{stem}.h5")
    compress_s = time.time() - t
    t = time.time()
    sheared = js.shear(compressed.packing, model, checkpoint=f"{stem}.sheared.ckpt.h5", dt=scaling.DT,
                       max_strain=a.max_strain, **{k: v for k, v in SHEAR.items() if k != "max_strain"})
    sheared.save(f"{stem}.sheared.h5")
    shear_s = time.time() - t
    c, s, log = compressed.summary, sheared.summary, sheared.log
    row = {"n": a.n, "seed": a.seed, "protocol": a.protocol, "model": scaling.MODEL,
           "compress": {**scaling.RUNGS[scaling.Q2_RUNG], "dt": scaling.DT, "target_pressure": 72.0},
           "shear": {**SHEAR, "max_strain": a.max_strain}, "git_commit": git_commit(),
           "compression": {k: c[k] for k in ("packing_fraction", "pressure", "z", "z_mechanical", "md_steps")},
           "compression_wall_contacts": len(compressed.packing.wall_contacts),
           "jamming_packing_fraction": c["jamming"]["packing_fraction"], "compress_wall_s": compress_s,
           "shear_wall_s": shear_s, "sheared_wall_contacts": len(sheared.packing.wall_contacts),
           "unconverged_cycles": s["unconverged_cycles"],
           "shear_log": {k: [bool(x) if k == "converged" else float(f"{x:.9g}") for x in log[k]] for k in LOG_FIELDS}}
    with open(RECORDS, "a") as out:
        out.write(json.dumps(row) + "\n")
    p, dev = np.asarray(log["pressure"]), np.asarray(log["deviatoric_stress"])
    print(f"{stem}: compressed in {compress_s:.0f} s to φ {c['packing_fraction']:.4f} (φ_J {row['jamming_packing_fraction']:.4f}), "
          f"Z {c['z']:.2f}, {row['compression_wall_contacts']} wall contacts; sheared in {shear_s:.0f} s to γ "
          f"{log['strain'][-1]:.3f}: P {p[0]:.1f} → {p[-1]:.1f}, (σxx − σyy)/2 {dev[0]:.2f} → {dev[-1]:.2f}, "
          f"{s['unconverged_cycles']} capped cycles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
