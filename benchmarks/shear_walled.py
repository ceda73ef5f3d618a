"""The biaxial apparatus in the engine (issue 34 item 4): compress a frame inside four walls, then shear it by its
walls, and record what the experiment would see.

A dilute random frame of N disks (``Packing.random(walled=True)`` at φ 0.5: padded by R_max, no disk on a wall)
is compressed inside its walls to P = 72 with the campaign's calibrated model and quick rung (``scaling.MODEL``,
``scaling.RUNGS["r3e-4"]``), then sheared at constant area with the N = 1600 campaign's settings
(``shear_campaign.SHEAR``: ε 1e-4, every |F|, |τ| < 1e-6, at most 2e5 MD steps per relaxation) to ``--max-strain``.
Both packings are walled (``periodic=False``, wall contacts included) and go through ``jamstress analyze`` and
``benchmarks/shear_photoelastic.py`` as an experiment's frame does. Writes one row per run to
``docs/shear_walled.jsonl``: the compression's summary and the shear's stress–strain log (a rerun of the same
n, seed, protocol and strain replaces its row). Both stages checkpoint and resume.

    python benchmarks/shear_walled.py [--n 500] [--seed 1] [--protocol frictional] [--max-strain 0.05]
    python benchmarks/shear_photoelastic.py runs/shear_walled/n500-frictional-s1.sheared.h5
"""

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np

import jamstress as js
from jamstress import scaling
from jamstress.provenance import git_commit

sys.path.insert(0, str(Path(__file__).parent))
from shear_campaign import LOG_FIELDS, SHEAR, replace_row  # noqa: E402

RUNS = Path("runs/shear_walled")
RECORDS = Path("docs/shear_walled.jsonl")


def compressed_frame(stem: Path, n: int, seed: int, protocol: str, model: js.HertzMindlin):
    """The frame compressed inside its walls (``Packing.random(walled=True)``: the periodic start padded by R_max,
    none on a wall), resumed from its checkpoint or read back when done; returns (packing, summary)."""
    done, ckpt = Path(f"{stem}.h5"), Path(f"{stem}.ckpt.h5")
    settings = {**scaling.RUNGS[scaling.Q2_RUNG], "dt": scaling.DT, "target_pressure": 72.0}
    if done.exists():
        packing = js.Packing.load(done)
        made = packing.metadata["settings"]
        springless = model.mu > 0 and not np.any(packing.wall_contacts.spring)
        if springless or any(made[k] != v for k, v in settings.items()):
            sys.exit(f"{done}: made with other settings or without wall springs (an older jamstress); remove it")
        return packing, packing.metadata["compression"]
    if ckpt.exists():
        result = js.resume_compress(ckpt)
    else:
        start = js.Packing.random(n=n, packing_fraction=scaling.START_PACKING_FRACTION, seed=seed, walled=True)
        result = js.compress(start, model, protocol, checkpoint=ckpt, **settings)
    result.save(done)
    ckpt.unlink(missing_ok=True)
    return result.packing, result.summary


def sheared_frame(stem: Path, start: js.Packing, model: js.HertzMindlin, max_strain: float):
    """The frame sheared by its walls at constant area, resumed from its checkpoint; returns the ShearResult."""
    ckpt = Path(f"{stem}.sheared.ckpt.h5")
    if ckpt.exists():
        with h5py.File(ckpt, "r") as f:
            planned = json.loads(f["protocol"].attrs["settings"])["max_strain"]
        if planned != max_strain:
            sys.exit(f"{ckpt}: a shear to γ = {planned:g}, not {max_strain:g}; remove it")
        result = js.resume_shear(ckpt)
    else:
        result = js.shear(start, model, checkpoint=ckpt, dt=scaling.DT, max_strain=max_strain,
                          **{k: v for k, v in SHEAR.items() if k != "max_strain"})
    result.save(f"{stem}.sheared.h5")
    ckpt.unlink(missing_ok=True)
    return result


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
    compressed, c = compressed_frame(stem, a.n, a.seed, a.protocol, model)
    sheared = sheared_frame(stem, compressed, model, a.max_strain)
    s, log = sheared.summary, sheared.log
    row = {"n": a.n, "seed": a.seed, "protocol": a.protocol, "model": scaling.MODEL,
           "compress": {**scaling.RUNGS[scaling.Q2_RUNG], "dt": scaling.DT, "target_pressure": 72.0},
           "shear": {**SHEAR, "max_strain": a.max_strain}, "git_commit": git_commit(),
           "compression": {k: c[k] for k in ("packing_fraction", "pressure", "z", "z_mechanical", "md_steps")},
           "compression_wall_contacts": len(compressed.wall_contacts),
           "jamming_packing_fraction": c["jamming"]["packing_fraction"], "compress_wall_s": c["wall_time_s"],
           "shear_wall_s": s["wall_time_s"], "sheared_wall_contacts": len(sheared.packing.wall_contacts),
           "unconverged_cycles": s["unconverged_cycles"],
           "shear_log": {k: [bool(x) if k == "converged" else float(f"{x:.9g}") for x in log[k]] for k in LOG_FIELDS}}
    replace_row(RECORDS, row, key=lambda r: (r["n"], r["seed"], r["protocol"], r["shear"]["max_strain"]))
    p, dev = np.asarray(log["pressure"]), np.asarray(log["deviatoric_stress"])
    print(f"{stem}: compressed in {c['wall_time_s']:.0f} s to φ {c['packing_fraction']:.4f} "
          f"(φ_J {row['jamming_packing_fraction']:.4f}), Z {c['z']:.2f}, {row['compression_wall_contacts']} wall "
          f"contacts; sheared in {s['wall_time_s']:.0f} s to γ {log['strain'][-1]:.3f}: P {p[0]:.1f} → {p[-1]:.1f}, "
          f"(σxx − σyy)/2 {dev[0]:.2f} → {dev[-1]:.2f}, {s['unconverged_cycles']} capped cycles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
