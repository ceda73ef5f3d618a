"""The shear campaign (issue 34): quasi-static pure shear of jammed packings of both compression protocols.

Each sample is one compression with the ensemble machinery (the scaling campaign's calibrated model and its
quick rung, N = 1600 by default: ``runs/shear/n1600/<protocol>/sample_XXX.h5``, resumable), then one
quasi-static shear of its result at constant area (``js.shear``: strain step 1e-4 to γ = 0.1, every
|F|, |τ| < 1e-6 as the quick rung's compression, at most 2e5 MD steps per relaxation;
``sample_XXX.sheared.h5``, checkpointed and resumed bit for bit). Samples run in index order, both protocols
of an index before the next index, so that partial results compare like with like.

``record`` writes each finished sample into ``docs/shear.json``: the compression's summary, the whole shear log
(the stress–strain curve with its plastic drops) and the per-sample analysis of the compressed and of the sheared
packing (sector spectra, V_P, V_τ,sum: ``jamstress.stress.directional_record``), so that every number of
``report`` (docs/shear_results.md and its figures) is recomputable from git alone.

    python benchmarks/shear_campaign.py run --samples 4 [--n 1600] [--commit]   # resumable; records as it goes
    python benchmarks/shear_campaign.py record                                 # every finished sample
    python benchmarks/shear_campaign.py report                                 # docs/shear_results.md + figures

Run it below interactive work, as README's scaling section says (setsid + autogroup + nice).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import jamstress as js
from jamstress import scaling
from jamstress.ensemble import ensemble_spec, run_ensembles, sample_paths
from jamstress.h5 import load_metadata, load_model

RUNS = Path("runs/shear")
RECORDS = Path("docs/shear.json")
# the shear: the quick rung's tolerance (a paper-rung relaxation of a P = 72 packing takes ~1e6 MD steps per cycle)
SHEAR = {"strain_step": 1e-4, "max_strain": 0.1, "force_tol": 1e-6, "max_relax_steps": 200_000}


def specs(n: int, samples: int) -> list:
    compress = {**scaling.RUNGS[scaling.Q2_RUNG], "dt": scaling.DT, "target_pressure": 72.0}
    return [ensemble_spec(samples=samples, master_seed=scaling.MASTER_SEED, threads=1, checkpoint_interval=300.0,
                          packing={"n": n, "packing_fraction": scaling.START_PACKING_FRACTION},
                          model=scaling.MODEL, compress={**compress, "protocol": p}) for p in scaling.PROTOCOL_NAMES]


def sheared_path(compressed: Path) -> Path:
    return compressed.with_name(compressed.stem + ".sheared.h5")


def shear_sample(compressed: Path) -> Path:
    """Shear one compressed sample (resuming its checkpoint if there is one); returns the sheared file."""
    out = sheared_path(compressed)
    if out.exists():
        return out
    ckpt = Path(f"{out}.ckpt.h5")
    if ckpt.exists():
        result = js.resume_shear(ckpt)
    else:
        model = js.HertzMindlin.from_dict(load_model(compressed))
        dt = load_metadata(compressed)["settings"]["dt"]
        result = js.shear(js.Packing.load(compressed), model, checkpoint=ckpt, dt=dt, **SHEAR)
    result.save(out)
    ckpt.unlink(missing_ok=True)
    return out


def run(n: int, samples: int, commit: bool) -> None:
    outdir = RUNS / f"n{n}"
    for index in range(samples):
        run_ensembles(specs(n, index + 1), outdir, workers=1, first=index)
        for protocol in scaling.PROTOCOL_NAMES:
            t = time.time()
            out = shear_sample(sample_paths(outdir, protocol, index)["file"])
            print(f"sheared {out} ({time.time() - t:.0f} s)", flush=True)
        if commit:
            record()
            commit_records(f"docs/shear.json: record n{n} sample {index} of both protocols")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("run")
    r.add_argument("--n", type=int, default=1600)
    r.add_argument("--samples", type=int, default=4)
    r.add_argument("--commit", action="store_true", help="record and git-commit after every sample index")
    sub.add_parser("record")
    sub.add_parser("report")
    a = ap.parse_args(argv)
    if a.what == "run":
        run(a.n, a.samples, a.commit)
    elif a.what == "record":
        record()
    else:
        print(report())
    return 0


if __name__ == "__main__":
    sys.exit(main())
