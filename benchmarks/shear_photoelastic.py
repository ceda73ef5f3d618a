"""A sheared frame through the experiment's commands (issue 34 item 4): image, solve, analyze, by direction.

Cuts a walled frame out of a sheared periodic packing (``stress.synthetic.walled_crop``: the disks whose centres
lie in the frame and the contacts between them; then only the disks wholly inside it), or takes a frame sheared
inside its walls as it is (``benchmarks/shear_walled.py``: its wall contacts are solved too), renders its
dark-field image with a 1 px PSF and 2 % noise at
100 px per small diameter (``jamstress photoelastic render``), solves the image for the contact forces from the
known geometry (``jamstress photoelastic solve --packing``), and runs ``jamstress analyze`` on the solved frame and
on the true one. Prints, and writes to ``docs/shear_photoelastic.jsonl`` (a rerun of the same input replaces its
row), one row: the force errors of the solve and each sector's S_P(k, θ) and S_τ(k, θ), solved against true, in
the lowest k-bins.

    python benchmarks/shear_photoelastic.py runs/shear/n1600/frictional/sample_000.sheared.h5 [--frame 0.6]
    python benchmarks/shear_photoelastic.py runs/shear_walled/n500-frictional-s1.sheared.h5   # sheared in walls
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

import jamstress as js
from jamstress import stress as st

sys.path.insert(0, str(Path(__file__).parent))
from photo_roundtrip import centre_delta_sigma  # noqa: E402
from shear_campaign import replace_row  # noqa: E402

JAMSTRESS = str(Path(sys.executable).parent / "jamstress")
RECORDS = Path("docs/shear_photoelastic.jsonl")


def cli(*args) -> float:
    """Run one jamstress command; returns its wall time (s)."""
    t = time.perf_counter()
    done = subprocess.run([JAMSTRESS, *map(str, args)], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"jamstress {' '.join(map(str, args[:2]))} failed: {(done.stderr or done.stdout).strip()}")
    return time.perf_counter() - t


def sectors(analysis: Path) -> dict:
    with h5py.File(analysis) as f:
        return {q: {name: f[f"{q}_sectors/{name}"][()].tolist() for name in ("k", "S", "stderr", "counts")}
                for q in ("pressure", "torque")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sheared", type=Path)
    ap.add_argument("--frame", type=float, default=0.6, help="frame side / box side")
    ap.add_argument("--fringes", type=float, default=1.5, help="fringes at the most loaded disk's centre")
    ap.add_argument("--workers", type=int, default=1)
    a = ap.parse_args(argv)
    sheared = js.Packing.load(a.sheared)
    if sheared.periodic:
        frame = st.synthetic.walled_crop(sheared, size=tuple(a.frame * np.asarray(sheared.box)), whole_disks=True)
    else:  # sheared inside its walls: the whole frame, wall contacts included
        frame, a.frame = sheared, 1.0
    frame = frame.replace(metadata={**frame.metadata, "from": str(a.sheared)})
    w = frame.wall_contacts
    ppu = round(frame.box[0] * 100.0 / (2 * frame.radii.min())) / frame.box[0]
    f_sigma = float(centre_delta_sigma(frame).max() / a.fringes)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        truth, geometry = frame.save(d / "true.h5"), d / "geometry.h5"
        frame.replace(contacts=js.Contacts(i=frame.contacts.i, j=frame.contacts.j),
                      wall_contacts=js.WallContacts(i=w.i, point=w.point, force=np.zeros_like(w.force))).save(geometry)
        wall = {"render": cli("photoelastic", "render", truth, "-o", d / "frame.png", "--ppu", ppu, "--f-sigma",
                              f_sigma, "--psf", 1.0, "--noise", 0.02, "--seed", 1),
                "solve": cli("photoelastic", "solve", d / "frame.png", "--packing", geometry, "--ppu", ppu,
                             "--f-sigma", f_sigma, "--psf", 1.0, "--workers", a.workers, "-o", d / "solved.h5"),
                "analyze": cli("analyze", d / "solved.h5", "-o", d / "solved_analysis.h5")}
        cli("analyze", truth, "-o", d / "true_analysis.h5")
        solved = js.Packing.load(d / "solved.h5")
        got, want = sectors(d / "solved_analysis.h5"), sectors(d / "true_analysis.h5")
    f, g = frame.contacts.force, solved.contacts.force
    mag, err = np.hypot(*f.T), np.hypot(*(g - f).T)
    big = mag > mag.mean()
    wall_err = np.hypot(*(solved.wall_contacts.force - w.force).T) / np.hypot(*w.force.T) if len(w) else np.zeros(0)
    row = {"sheared": os.path.relpath(a.sheared), "frame": a.frame, "n_disks": frame.n, "contacts": len(f), "ppu": ppu,
           "wall_contacts": len(w), "median_rel_err_walls": float(np.median(wall_err)) if len(w) else None,
           "f_sigma": f_sigma, "fringes": a.fringes, "wall_s": wall,
           "median_rel_err_above_mean": float(np.median(err[big] / mag[big])),
           "ok_fraction": float(np.mean(err <= 0.05 * (mag + 0.4 * mag.mean()))),
           "solved": got, "true": want}
    replace_row(RECORDS, row, key=lambda r: (r["sheared"], r["frame"]))
    print(f"{frame.n} disks, {len(f)} contacts, {len(w)} wall contacts "
          f"(median |ΔF|/|F| {row['median_rel_err_walls']}): median |ΔF|/|F| (|F| > mean) {row['median_rel_err_above_mean']:.4f}, "
          f"{100 * row['ok_fraction']:.1f} % within 0.05(|F| + 0.4<|F|>); wall {wall}")
    for q in ("pressure", "torque"):
        for b in range(3):
            cells = ", ".join(f"{s:.3g} vs {t:.3g}" for s, t in zip(got[q]["S"][b], want[q]["S"][b]))
            print(f"S_{q[0]}(k = {want[q]['k'][b]:.3g}) by sector (x, π/4, y, 3π/4), solved vs true: {cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
