"""The quick preset's packings, isotropic against sheared (docs/shear.md): window-torque law, pressure window sums,
sector spectra. Not a test.

Shears every sample of a ``jamstress reproduce --preset quick`` directory at constant area (ε = 2e-4 per cycle to
γ = 0.05, every relaxation to 1e-6 with at most 2e5 MD steps, the packing's own model and dt), runs
``jamstress analyze`` on each protocol's compressed and sheared packings, and prints the table of docs/shear.md:
⟨P⟩, η_P, a_P,sum, a_τ,sum (jackknife over samples) and S_P/⟨P⟩² at the lowest k by sector.

    .venv/bin/jamstress reproduce --preset quick -o runs/quick
    .venv/bin/python benchmarks/shear_quick_preset.py runs/quick      # sheared files and analyses in runs/quick/shear
"""

import argparse
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np

import jamstress as js
from jamstress.h5 import load_metadata, load_model

SHEAR = {"strain_step": 2e-4, "max_strain": 0.05, "force_tol": 1e-6, "max_relax_steps": 200_000}
JAMSTRESS = str(Path(sys.executable).parent / "jamstress")


def sheared(compressed: Path, out: Path) -> Path:
    target = out / f"{compressed.parent.name}_{compressed.name}"
    if not target.exists():
        model = js.HertzMindlin.from_dict(load_model(compressed))
        dt = load_metadata(compressed)["settings"]["dt"]
        js.shear(js.Packing.load(compressed), model, dt=dt, **SHEAR).save(target)
    return target


def row(analysis: Path, protocol: str, state: str) -> str:
    with h5py.File(analysis) as f:
        ex = dict(f["exponents"].attrs)
        P = float(np.mean(f["inputs/box_pressure"][()]))
        S, E = f["pressure_sectors/S"][0] / P**2, f["pressure_sectors/stderr"][0] / P**2
    cells = ", ".join(f"{s:.3g} ± {e:.2g}" for s, e in zip(S, E))
    return (f"| {protocol} | {state} | {P:.1f} | {ex['eta']:.2f} ± {ex['eta_err']:.2f} | "
            f"{ex['pressure_sum_growth']:.2f} ± {ex['pressure_sum_growth_err']:.2f} | "
            f"{ex['torque_sum_growth']:.3f} ± {ex['torque_sum_growth_err']:.3f} | {cells} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("quick", type=Path, help="a reproduce --preset quick output directory")
    a = ap.parse_args(argv)
    out = a.quick / "shear"
    out.mkdir(exist_ok=True)
    print("| protocol | state | ⟨P⟩ | η_P | a_P,sum | a_τ,sum | S_P/⟨P⟩² at the lowest k by sector: x, π/4, y, 3π/4 |")
    print("|---|---|---|---|---|---|---|")
    for protocol_dir in sorted(p for p in (a.quick / "runs").iterdir() if p.is_dir()):
        compressed = sorted(p for p in protocol_dir.glob("sample_*.h5") if not p.name.endswith(".ckpt.h5"))
        states = {"isotropic": compressed, "sheared": [sheared(p, out) for p in compressed]}
        for state, files in states.items():
            analysis = out / f"{protocol_dir.name}_{state}_analysis.h5"
            subprocess.run([JAMSTRESS, "analyze", *map(str, files), "-o", str(analysis)], check=True,
                           capture_output=True)
            print(row(analysis, protocol_dir.name, state), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
