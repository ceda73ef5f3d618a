"""Round trip render -> solve on a packing relaxed at P = 72: accuracy, error vs fringe count, time per disk.

    python benchmarks/photo_roundtrip.py PACKING.h5 [--fringes 0.5,1,1.5,2,3,4,5] [--workers 2] [--stride 1]

For each densest-disk fringe count n (Δσ at the most loaded disk's centre = n f_σ): render at 100 px
per small diameter (ppu rounded so that Lx·ppu is an integer: exact wrap) with a 1 px Gaussian PSF
and 2 % noise, solve with the PSF modelled, and compare with the packing's own forces:
 - the fraction of contacts with |ΔF| <= 0.05 (|F| + 0.4 <|F|>)      (issue 17: >= 95 %)
 - the median |ΔF|/|F| over contacts with |F| above the mean          (issue 17: <= 1 %)
 - CPU seconds per disk of the fits (each fit's process time in its worker, Solution.cpu_seconds),
   and the wall time with --workers processes (the machine is shared: wall time is load-dependent).
Packings: benchmarks/photo_packings.py. Prints one JSON line per fringe count;
``python benchmarks/photo_roundtrip.py --plot rows.jsonl figure.png [before.jsonl]`` draws the error-vs-fringes
curve (and an earlier solver's rows as open markers).
"""

import argparse
import json
import time

import numpy as np

from jamstress import Contacts, Packing
from jamstress.photoelastic import _kernels as K
from jamstress.photoelastic import render, rim_loads, solve


def centre_delta_sigma(p):
    loads = rim_loads(p)
    return np.array([K.stress_difference_at(0.0, 0.0, loads.offsets, loads.forces, loads.start[i], loads.start[i + 1])
                     for i in range(p.n)])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("packing")
    ap.add_argument("--fringes", default="0.5,1,1.5,2,3,4,5")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stride", type=int, default=1)
    ap.add_argument("--px-per-diameter", type=float, default=100.0)
    ap.add_argument("--refine-passes", type=int, default=None, help="solve's refine_passes (default: its own)")
    args = ap.parse_args()
    p = Packing.load(args.packing)
    ppu = round(p.box[0] * args.px_per_diameter / (2 * p.radii.min())) / p.box[0]
    blind = p.replace(contacts=Contacts(i=p.contacts.i, j=p.contacts.j))
    ds0 = centre_delta_sigma(p)
    f = p.contacts.force
    mag = np.hypot(f[:, 0], f[:, 1])
    for n in (float(v) for v in args.fringes.split(",")):
        f_sigma = ds0.max() / n
        image = render(p, ppu, f_sigma, psf_sigma=1.0, noise=0.02, seed=1)
        t0 = time.perf_counter()
        sol = solve(image, blind, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=1.0, workers=args.workers,
                    pixel_stride=args.stride,
                    **({} if args.refine_passes is None else {"refine_passes": args.refine_passes}))
        wall = time.perf_counter() - t0
        err = np.hypot(*(sol.packing.contacts.force - f).T)
        big = mag > mag.mean()
        row = {"n": p.n, "contacts": len(f), "fringes_max": n, "fringes_median_disk": float(np.median(ds0) / f_sigma),
               "ppu": ppu, "stride": args.stride,
               "ok_fraction": float(np.mean(err <= 0.05 * (mag + 0.4 * mag.mean()))),
               "median_rel_err_above_mean": float(np.median(err[big] / mag[big])),
               "p95_rel_err_above_mean": float(np.quantile(err[big] / mag[big], 0.95)),
               "median_rel_err_all": float(np.median(err / np.maximum(mag, 1e-300))),
               "flagged_disks": int(np.count_nonzero(sol.flags & ~8)), "median_residual": float(np.nanmedian(sol.residual)),
               "wall_s": wall, "workers": args.workers, "wall_s_per_disk": wall / p.n,
               "cpu_s_per_disk_mean": float(sol.cpu_seconds.mean()),
               "cpu_s_per_disk_median_fitted": float(np.median(sol.cpu_seconds[sol.evaluations > 0])),
               "median_evaluations": float(np.median(sol.evaluations[sol.evaluations > 0])),
               "refine": sol.info.get("refine"), "bad_rms_disks": int(np.sum(sol.residual > 0.03))}
        print(json.dumps(row), flush=True)


def plot(rows_path, figure, before_path=None):
    """The error-vs-fringes curve of ``rows_path``; ``before_path`` (rows of an earlier solver) as open markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def read(path):
        return [json.loads(line) for line in open(path) if line.strip()]

    rows = read(rows_path)
    before = read(before_path) if before_path else []
    n = [r["fringes_max"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.4))
    ax[0].plot(n, [100 * r["median_rel_err_above_mean"] for r in rows], "o-", color="C0", label="median, |F| > <|F|>")
    ax[0].plot(n, [100 * r["p95_rel_err_above_mean"] for r in rows], "s--", color="C1",
               label="95th percentile, |F| > <|F|>")
    ax[1].plot(n, [100 * r["ok_fraction"] for r in rows], "o-", color="C0", label="fine scan + neighbour refinement")
    if before:
        nb = [r["fringes_max"] for r in before]
        ax[0].plot(nb, [100 * r["median_rel_err_above_mean"] for r in before], "o:", color="C0", mfc="none", alpha=0.6,
                   label="before: coarse scan only (fcc824c)")
        ax[0].plot(nb, [100 * r["p95_rel_err_above_mean"] for r in before], "s:", color="C1", mfc="none", alpha=0.6)
        ax[1].plot(nb, [100 * r["ok_fraction"] for r in before], "o:", color="C0", mfc="none", alpha=0.6,
                   label="before: coarse scan only (fcc824c)")
        ax[1].legend(fontsize=7)
    ax[0].axhline(1.0, color="k", lw=0.6, ls=":")
    ax[0].set(xlabel="fringes at the densest disk's centre", ylabel="|ΔF| / |F| (%)", yscale="log")
    ax[0].legend(fontsize=7)
    ax[1].axhline(95, color="k", lw=0.6, ls=":")
    ax[1].set(xlabel="fringes at the densest disk's centre", ylabel="contacts within 0.05(|F| + 0.4<|F|>) (%)")
    fig.suptitle(f"round trip, N = {rows[0]['n']} relaxed at P = 72, 1 px PSF, 2 % noise", fontsize=9)
    fig.tight_layout()
    fig.savefig(figure, dpi=130)


if __name__ == "__main__":
    import sys

    if len(sys.argv) > 1 and sys.argv[1] == "--plot":
        plot(sys.argv[2], sys.argv[3], sys.argv[4] if len(sys.argv) > 4 else None)
    else:
        main()
